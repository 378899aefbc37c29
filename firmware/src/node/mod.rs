//! The CAN node: the firmware's control loop on a bus, generic over the `embedded-can`
//! driver and a monotonic clock, so the same code runs on the board, in `fw-sim` on
//! SocketCAN and against the in-process test bus.
//!
//! # What it does (the rule a caller relies on)
//!
//! Call [`Node::poll`] often (from the main loop or a CAN interrupt's task). Each call reads
//! every pending frame, then runs the timers. A sensor frame runs one control step and is
//! answered at once by an actuator frame with the same sequence number; the same sensor
//! frame again (a resend after a lost answer) gets the same answer without a second step, so
//! a retransmission never advances the controller's state. Telemetry (status, counters,
//! model info) and the heartbeat go out at their fixed periods. Nothing here allocates,
//! blocks or panics, whatever arrives:
//!
//! - **Modes.** `Idle` and `Armed` send zero torque; `Running` runs the selected law;
//!   `Stopped` (stop command) and `Fault` (watchdog, bus-off) send zero torque and stay until
//!   an arm command. Every mode command is acknowledged by an immediate status frame.
//! - **Watchdog.** Armed or running, once the first sensor frame after the arm command has
//!   arrived, a gap of more than `watchdog_periods` control periods without a sensor frame
//!   trips it: mode `Fault`, fault flag set, and a zero-torque actuator frame with the
//!   watchdog flag is sent at once. (Before the plant's first frame there is nothing to
//!   watch: an armed node may wait for its plant as long as it takes.)
//! - **Files.** Two slots per role ([`ModelRole`]): the NCTC nets `n_u` and `n_CR`, the
//!   identified model a predictor runs (`Mlp<5, 40, 2>`), and the controller file. An upload (begin, ISO-TP data) goes to the inactive slot of its role
//!   and is checked completely (length, file CRC, decode, kind fits the role, net shape
//!   `Mlp<5, 20, 1>` or the controller's configuration) before it is staged. Commit makes
//!   every staged file active in one step between two control steps, and only if every net
//!   CRC the resulting controller names is the resulting net of its role; otherwise it is
//!   refused ([`TransferResult::NetMismatch`]) and nothing changes. A commit that would
//!   change the law of the running controller is refused too ([`TransferResult::Busy`]).
//!   A failed or aborted upload leaves the active files and the running controller
//!   untouched.
//! - **Laws.** Until a controller file is committed the node offers its factory laws
//!   ([`NodeConfig::pd`], [`NodeConfig::lqr`], [`NodeConfig::nctc`] once both nets are
//!   there); after that it runs the committed controller's law and refuses to run any other
//!   (fault flag `CONTROLLER_UNAVAILABLE`).
//! - **Sensor.** The arm angle arrives wrapped to (−π, π]; [`sensor::SensorDecoder`] counts
//!   its turns (reset by the arm command).
//! - **Excitation** (closed-loop identification, issue 22). An [`ExcitationCommand`] start
//!   while running makes the node add the excitation's samples ([`Generator`]) to its
//!   controller's output from the next control step: the input applied is
//!   `sat(u_ctrl + e_k)` at the running law's torque limit, the actuator frame carries it
//!   with `Excited` set (and `Saturated` saying whether the sum was clipped), and `e_k` is
//!   sample `k` of [`Generator::new`] on the spec as the frame carried it, so the host
//!   regenerates it bit for bit. A resent sensor frame gets the same answer and does not
//!   advance the excitation. It ends, and is not added in that step, when the pendulum
//!   angle leaves [`BETA_GUARD`], a sensor value or the controller's output is not
//!   finite, or the controller falls back to its safe law or flags an envelope violation;
//!   it ends after its last sample, and on a stop command, any mode command, a watchdog
//!   trip, bus-off and a commit. A start while not running is refused. Every command and
//!   every end is answered by an [`ExcitationStatus`] at once (the state says why it
//!   ended), and one goes out with each telemetry period.
//! - **Bad input.** Frames with unknown ids, wrong DLCs or invalid fields, "not available"
//!   sensor values, receive and transmit errors, error-passive and bus-off are counted and
//!   reported in telemetry; bus-off also faults the loop.

pub mod sensor;

use core::fmt;

use embedded_can::{nb::Can, Frame, Id};
use neurocan_shared::can::isotp::{self, RxEvent};
use neurocan_shared::can::{
    split_id, ActuatorCommand, ActuatorFlags, ControllerId, Counters, ExcitationCommand,
    ExcitationState, ExcitationStatus, FaultFlags, Heartbeat, IsoTpBytes, Message, ModeCommand,
    ModelInfo, ModelRole, NodeId, NodeMode, ReferenceSetpoint, SensorState, Status,
    TransferControl, TransferOp, TransferResult, TransferStatus,
};
use neurocan_shared::excitation::BETA_GUARD;
use neurocan_shared::model::controller::{decode_controller, NetCrcs};
use neurocan_shared::model::{self, DecodeError};

use crate::control::excitation::Generator;
use crate::control::lqr::LqrConfig;
use crate::control::nctc::{InverseNet, NctcConfig};
use crate::control::pd::PdConfig;
use crate::control::predictor::ModelNet;
use crate::control::{
    saturate, AnyController, ConfigError, Controller, LawConfig, NctcNets, Predictor, Reference,
    StepOutput,
};
use crate::twin;
use sensor::SensorDecoder;

/// Hidden units of the NCTC nets the node accepts.
pub const NCTC_HIDDEN: usize = 20;

/// Frames read per [`Node::poll`] at most, so timers run even on a flooded bus.
pub const MAX_FRAMES_PER_POLL: usize = 64;

/// A monotonic clock in microseconds.
pub trait Clock {
    /// Microseconds since an arbitrary start; never goes backwards.
    fn now_us(&self) -> u64;
}

/// The error state of the CAN controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BusState {
    /// Normal.
    ErrorActive,
    /// Error counters above 127: the controller only sends passive error flags.
    ErrorPassive,
    /// Error counter above 255: the controller is off the bus.
    BusOff,
}

/// What a driver error says about the controller's state: implemented by the error type
/// of the CAN driver the node runs on.
pub trait CanFault: embedded_can::Error {
    /// The controller state this error reports, if it reports one.
    fn bus_state(&self) -> Option<BusState>;
}

/// The node's settings: tunables in one place.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeConfig {
    /// The node's address.
    pub node: NodeId,
    /// The control period (µs) the controllers are designed for.
    pub period_us: u32,
    /// Periods without a sensor frame before the watchdog trips.
    pub watchdog_periods: u32,
    /// Period of status, counters and model info (µs).
    pub telemetry_period_us: u32,
    /// Period of the heartbeat (µs).
    pub heartbeat_period_us: u32,
    /// ISO-TP receiver settings of the model transfer.
    pub isotp: isotp::Config,
    /// Factory PD law (until a controller file is committed).
    pub pd: PdConfig,
    /// Factory LQR law (until a controller file is committed).
    pub lqr: LqrConfig,
    /// Factory NCTC law (until a controller file is committed; runs once both nets are).
    pub nctc: NctcConfig,
}

impl NodeConfig {
    /// The twin's factory controllers (for `twin::PLANT`) at 100 Hz, watchdog after 5
    /// periods, telemetry at 10 Hz, heartbeat at 1 Hz, ISO-TP blocks of 8 frames with no
    /// separation time.
    pub const fn new(node: NodeId) -> Self {
        Self {
            node,
            period_us: 10_000,
            watchdog_periods: 5,
            telemetry_period_us: 100_000,
            heartbeat_period_us: 1_000_000,
            isotp: isotp::Config {
                block_size: 8,
                st_min: 0,
                timeout_us: 1_000_000,
            },
            pd: twin::PD,
            lqr: twin::LQR,
            nctc: twin::NCTC,
        }
    }

    /// The watchdog bound: the longest gap between sensor frames tolerated (µs).
    pub const fn watchdog_us(&self) -> u64 {
        self.period_us as u64 * self.watchdog_periods as u64
    }
}

/// Why a node cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum NodeError {
    /// A controller configuration is invalid.
    Controller(ConfigError),
    /// The control period is zero.
    Period,
}

impl fmt::Display for NodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Controller(e) => write!(f, "controller configuration: {e}"),
            Self::Period => write!(f, "control period must be positive"),
        }
    }
}

impl core::error::Error for NodeError {}

/// Two slots for one role: the active one and the one uploads go to.
#[derive(Clone, Debug)]
struct SlotPair<T> {
    slots: [Option<T>; 2],
    active: u8,
    staged: bool,
}

impl<T> SlotPair<T> {
    const fn new() -> Self {
        Self {
            slots: [None, None],
            active: 0,
            staged: false,
        }
    }

    fn active(&self) -> Option<&T> {
        self.slots
            .get(usize::from(self.active & 1))
            .and_then(Option::as_ref)
    }

    fn inactive(&self) -> Option<&T> {
        self.slots
            .get(usize::from((self.active & 1) ^ 1))
            .and_then(Option::as_ref)
    }

    fn inactive_mut(&mut self) -> &mut Option<T> {
        let index = usize::from((self.active & 1) ^ 1);
        let [first, second] = &mut self.slots;
        if index == 0 {
            first
        } else {
            second
        }
    }

    /// What would be active after a commit: the staged one if there is one.
    fn after_commit(&self) -> Option<&T> {
        if self.staged {
            self.inactive()
        } else {
            self.active()
        }
    }

    fn commit(&mut self) {
        if self.staged {
            self.active ^= 1;
            self.staged = false;
        }
    }
}

/// A committed or staged controller file: its law and configuration, its predictor, the
/// nets it names, and its file CRC.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ControllerRecord {
    law: LawConfig,
    predictor: Option<Predictor>,
    nets: NetCrcs,
    crc: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Transfer {
    Idle,
    Receiving {
        role: ModelRole,
        length: u16,
        file_crc: u32,
    },
}

fn bump(counter: &mut u16) {
    *counter = counter.saturating_add(1);
}

/// Map a model decode error to the code the host shows.
pub fn transfer_result(error: DecodeError) -> TransferResult {
    match error {
        DecodeError::NotANetwork | DecodeError::NotAController { .. } => TransferResult::WrongRole,
        DecodeError::BadController(_) => TransferResult::BadController,
        DecodeError::Truncated { .. } => TransferResult::Truncated,
        DecodeError::BadMagic
        | DecodeError::UnsupportedVersion { .. }
        | DecodeError::BadLength { .. } => TransferResult::BadHeader,
        DecodeError::BadCrc { .. } => TransferResult::BadCrc,
        DecodeError::WrongKind { .. }
        | DecodeError::ShapeMismatch { .. }
        | DecodeError::UnsupportedActivation { .. } => TransferResult::WrongShape,
        _ => TransferResult::Malformed,
    }
}

fn isotp_result(error: isotp::IsoTpError) -> (TransferResult, u8) {
    match error {
        isotp::IsoTpError::Sequence { expected, found } => {
            (TransferResult::Sequence, (expected << 4) | (found & 0x0F))
        }
        isotp::IsoTpError::Timeout => (TransferResult::Timeout, 0),
        isotp::IsoTpError::TooLong { .. } => (TransferResult::TooLong, 0),
        _ => (TransferResult::Protocol, 0),
    }
}

/// The firmware node on driver `C` with clock `K` and a model buffer of `BUF` bytes.
pub struct Node<C, K, const BUF: usize = 2048>
where
    C: Can,
{
    can: C,
    clock: K,
    config: NodeConfig,
    mode: NodeMode,
    controller: ControllerId,
    faults: FaultFlags,
    /// The selected law, built; `None` until a run command.
    running: Option<AnyController>,
    n_u: SlotPair<InverseNet<NCTC_HIDDEN>>,
    n_cr: SlotPair<InverseNet<NCTC_HIDDEN>>,
    model: SlotPair<ModelNet>,
    controller_file: SlotPair<ControllerRecord>,
    decoder: SensorDecoder,
    /// The last sensor frame answered and the answer, for resends.
    last_answer: Option<(SensorState, ActuatorCommand)>,
    duplicate_sensor_frames: u32,
    transfer: Transfer,
    rx: isotp::Receiver<BUF>,
    reference: Reference,
    status: Status,
    counters: Counters,
    last_sensor_us: u64,
    last_seq: u8,
    watchdog_live: bool,
    next_telemetry_us: u64,
    next_heartbeat_us: u64,
    heartbeat_counter: u8,
    started_us: u64,
    last_output: StepOutput,
    bus_state: BusState,
    /// The excitation being added, if one runs.
    excitation: Option<Generator>,
    excitation_status: ExcitationStatus,
}

impl<C, K, const BUF: usize> Node<C, K, BUF>
where
    C: Can,
    C::Error: CanFault,
    K: Clock,
{
    /// A node in mode `Idle` running nothing, with PD selected.
    pub fn new(can: C, clock: K, config: NodeConfig) -> Result<Self, NodeError> {
        if config.period_us == 0 {
            return Err(NodeError::Period);
        }
        config.pd.validate().map_err(NodeError::Controller)?;
        config.lqr.validate().map_err(NodeError::Controller)?;
        config.nctc.validate().map_err(NodeError::Controller)?;
        let now = clock.now_us();
        Ok(Self {
            can,
            clock,
            config,
            mode: NodeMode::Idle,
            controller: ControllerId::Pd,
            faults: FaultFlags::default(),
            running: None,
            n_u: SlotPair::new(),
            n_cr: SlotPair::new(),
            model: SlotPair::new(),
            controller_file: SlotPair::new(),
            decoder: SensorDecoder::new(),
            last_answer: None,
            duplicate_sensor_frames: 0,
            transfer: Transfer::Idle,
            rx: isotp::Receiver::new(config.isotp),
            reference: Reference::default(),
            status: Status::default(),
            counters: Counters::default(),
            last_sensor_us: now,
            last_seq: 0,
            watchdog_live: false,
            next_telemetry_us: now,
            next_heartbeat_us: now,
            heartbeat_counter: 0,
            started_us: now,
            last_output: StepOutput::default(),
            bus_state: BusState::ErrorActive,
            excitation: None,
            excitation_status: ExcitationStatus::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &NodeConfig {
        &self.config
    }

    /// The current mode.
    pub fn mode(&self) -> NodeMode {
        self.mode
    }

    /// The selected controller.
    pub fn controller(&self) -> ControllerId {
        self.controller
    }

    /// The status telemetry as it would be sent now.
    pub fn status(&self) -> Status {
        Status {
            mode: self.mode,
            controller: self.controller,
            faults: self.faults,
            ..self.status
        }
    }

    /// The error counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The last control step's output: the input applied (with the excitation, if one
    /// was added).
    pub fn last_output(&self) -> StepOutput {
        self.last_output
    }

    /// The excitation's state as the next [`ExcitationStatus`] frame reports it.
    pub fn excitation_status(&self) -> ExcitationStatus {
        self.excitation_status
    }

    /// The file CRC of the active file of `role` (a net or the controller file), if any.
    pub fn active_crc(&self, role: ModelRole) -> Option<u32> {
        match role {
            ModelRole::InverseDynamics => self.n_u.active().map(InverseNet::model_crc),
            ModelRole::ComputedReference => self.n_cr.active().map(InverseNet::model_crc),
            ModelRole::Controller => self.controller_file.active().map(|c| c.crc),
            ModelRole::PlantModel => self.model.active().map(ModelNet::model_crc),
        }
    }

    /// Whether a file is staged for `role`.
    pub fn staged(&self, role: ModelRole) -> bool {
        match role {
            ModelRole::InverseDynamics => self.n_u.staged,
            ModelRole::ComputedReference => self.n_cr.staged,
            ModelRole::Controller => self.controller_file.staged,
            ModelRole::PlantModel => self.model.staged,
        }
    }

    /// The law of the committed controller file (`None`: the factory laws are offered).
    pub fn active_law(&self) -> Option<ControllerId> {
        self.controller_file.active().map(|c| c.law.id())
    }

    /// Sensor frames answered again without a control step (resends of the last frame).
    pub fn duplicate_sensor_frames(&self) -> u32 {
        self.duplicate_sensor_frames
    }

    /// The driver, e.g. to inspect a test bus.
    pub fn can_mut(&mut self) -> &mut C {
        &mut self.can
    }

    fn slot_info(&self, role: ModelRole) -> (bool, u8) {
        match role {
            ModelRole::InverseDynamics => (self.n_u.staged, self.n_u.active),
            ModelRole::ComputedReference => (self.n_cr.staged, self.n_cr.active),
            ModelRole::Controller => (self.controller_file.staged, self.controller_file.active),
            ModelRole::PlantModel => (self.model.staged, self.model.active),
        }
    }

    fn role_mask(&self, staged: bool) -> u8 {
        ModelRole::ALL
            .into_iter()
            .filter(|r| {
                if staged {
                    self.staged(*r)
                } else {
                    self.active_crc(*r).is_some()
                }
            })
            .fold(0, |mask, r| mask | r.bit())
    }

    /// The configuration of law `id` this node would run now and its predictor: the
    /// committed controller file's if there is one (and it is of that law), else the
    /// factory law, which has none.
    fn law_config(&self, id: ControllerId) -> Option<(LawConfig, Option<Predictor>)> {
        match self.controller_file.active() {
            Some(record) => (record.law.id() == id).then_some((record.law, record.predictor)),
            None => match id {
                ControllerId::Pd => Some((LawConfig::Pd(self.config.pd), None)),
                ControllerId::Lqr => Some((LawConfig::Lqr(self.config.lqr), None)),
                ControllerId::Nctc => Some((LawConfig::Nctc(self.config.nctc), None)),
                ControllerId::NctcIntegral | ControllerId::NctcArm => None,
            },
        }
    }

    /// Law `id` built with the active nets (and model), or `None` if the node cannot run it.
    fn build(&self, id: ControllerId) -> Option<AnyController> {
        let (law, predictor) = self.law_config(id)?;
        let nets = match (self.n_cr.active(), self.n_u.active()) {
            (Some(n_cr), Some(n_u)) if id.needs_nets() => Some(NctcNets {
                n_cr: n_cr.clone(),
                n_u: n_u.clone(),
            }),
            _ => None,
        };
        let built = AnyController::new(&law, nets).ok()?;
        match predictor {
            None => Some(built),
            Some(p) => built
                .with_predictor(p, self.model.active()?.clone(), law.period())
                .ok(),
        }
    }

    /// Read every pending frame (up to [`MAX_FRAMES_PER_POLL`]), then run the timers.
    pub fn poll(&mut self) {
        for _ in 0..MAX_FRAMES_PER_POLL {
            match self.can.receive() {
                Ok(frame) => self.on_frame(&frame),
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(e)) => self.on_bus_error(&e),
            }
        }
        self.run_timers();
    }

    fn on_bus_error(&mut self, error: &C::Error) {
        bump(&mut self.counters.bus_errors);
        match error.bus_state() {
            Some(BusState::BusOff) => {
                self.bus_state = BusState::BusOff;
                self.faults.0 |= FaultFlags::BUS_OFF;
                if matches!(self.mode, NodeMode::Armed | NodeMode::Running) {
                    self.mode = NodeMode::Fault;
                }
                // Not reported from here (a send could fail again): telemetry says it.
                self.end_excitation(ExcitationState::ModeChange);
            }
            Some(BusState::ErrorPassive) => {
                self.bus_state = BusState::ErrorPassive;
                self.faults.0 |= FaultFlags::ERROR_PASSIVE;
            }
            Some(BusState::ErrorActive) => self.bus_state = BusState::ErrorActive,
            None => {}
        }
    }

    /// The controller state last reported by the driver.
    pub fn bus_state(&self) -> BusState {
        self.bus_state
    }

    fn send(&mut self, message: Message) {
        let Ok(frame) = message.encode::<C::Frame>(self.config.node) else {
            self.faults.0 |= FaultFlags::TX_FAILED;
            return;
        };
        match self.can.transmit(&frame) {
            Ok(_) => {}
            Err(nb::Error::WouldBlock) => self.faults.0 |= FaultFlags::TX_FAILED,
            Err(nb::Error::Other(e)) => {
                self.faults.0 |= FaultFlags::TX_FAILED;
                self.on_bus_error(&e);
            }
        }
    }

    fn on_frame(&mut self, frame: &C::Frame) {
        let Id::Standard(id) = frame.id() else {
            bump(&mut self.counters.unknown_ids);
            return;
        };
        if frame.is_remote_frame() {
            bump(&mut self.counters.unknown_ids);
            return;
        }
        let Ok((_, node)) = split_id(id) else {
            bump(&mut self.counters.unknown_ids);
            return;
        };
        if node != self.config.node {
            return;
        }
        let message = match Message::decode_frame(frame) {
            Ok((_, message)) => message,
            Err(_) => {
                bump(&mut self.counters.bad_frames);
                return;
            }
        };
        match message {
            Message::Sensor(sensor) => self.on_sensor(sensor),
            Message::Mode(command) => self.on_mode(command),
            Message::Reference(r) => self.on_reference(r),
            Message::TransferControl(t) => self.on_transfer_control(t),
            Message::IsoTpData(bytes) => self.on_isotp(bytes),
            Message::Excitation(command) => self.on_excitation(command),
            // Frames this node sends itself (another board with our id, or an echo).
            _ => {}
        }
    }

    fn on_reference(&mut self, r: ReferenceSetpoint) {
        self.reference = Reference {
            beta: r.beta,
            beta_rate: r.beta_rate,
            beta_accel: r.beta_accel,
        };
    }

    fn reset_controllers(&mut self) {
        if let Some(running) = self.running.as_mut() {
            running.reset();
        }
        self.decoder.reset();
        self.last_answer = None;
    }

    /// End the running excitation, if any, for `why`; whether one was running.
    fn end_excitation(&mut self, why: ExcitationState) -> bool {
        match self.excitation.take() {
            Some(generator) => {
                self.excitation_status.state = why;
                self.excitation_status.samples = generator.samples();
                true
            }
            None => false,
        }
    }

    fn send_excitation_status(&mut self) {
        self.send(Message::ExcitationStatus(self.excitation_status));
    }

    fn on_excitation(&mut self, command: ExcitationCommand) {
        match command {
            ExcitationCommand::Start(spec) => {
                let generator = match (self.mode, &self.running) {
                    (NodeMode::Running, Some(_)) => Generator::new(&spec).ok(),
                    _ => None,
                };
                match generator {
                    Some(generator) => {
                        self.excitation = Some(generator);
                        self.excitation_status = ExcitationStatus {
                            state: ExcitationState::Running,
                            kind: Some(spec.signal.kind()),
                            seed: spec.seed,
                            samples: 0,
                        };
                    }
                    // Not running (a decoded spec is valid): nothing to add it to.
                    None => self.excitation_status.state = ExcitationState::Refused,
                }
            }
            ExcitationCommand::Stop => {
                self.end_excitation(ExcitationState::Stopped);
            }
        }
        self.send_excitation_status();
    }

    /// Add the excitation's next sample to `out` (the controller's output for `state`),
    /// or end it (see the module doc); whether it ended in this step.
    fn excite(&mut self, state_finite: bool, beta: f32, out: &mut StepOutput) -> (bool, bool) {
        let limit = self
            .law_config(self.controller)
            .map_or(0.0, |(law, _)| law.torque_limit());
        let Some(generator) = self.excitation.as_mut() else {
            return (false, false);
        };
        let why = if !state_finite || out.flags.non_finite_input {
            Some(ExcitationState::NonFinite)
        } else if libm::fabsf(beta) > BETA_GUARD {
            Some(ExcitationState::Guard)
        } else if out.flags.fallback {
            Some(ExcitationState::Fallback)
        } else if out.flags.envelope_violation {
            Some(ExcitationState::Envelope)
        } else {
            None
        };
        if let Some(why) = why {
            return (false, self.end_excitation(why));
        }
        let Some(e) = generator.next_sample() else {
            return (false, self.end_excitation(ExcitationState::Finished));
        };
        let (applied, clipped) = saturate(out.torque + e, limit);
        out.torque = applied;
        out.flags.saturated = clipped;
        let finished = generator.finished();
        self.excitation_status.samples = generator.samples();
        let ended = finished && self.end_excitation(ExcitationState::Finished);
        (true, ended)
    }

    fn on_mode(&mut self, command: ModeCommand) {
        let now = self.clock.now_us();
        let excitation_ended = self.end_excitation(ExcitationState::ModeChange);
        match command {
            ModeCommand::Idle => {
                if !matches!(self.mode, NodeMode::Stopped | NodeMode::Fault) {
                    self.mode = NodeMode::Idle;
                }
            }
            ModeCommand::Arm => {
                self.mode = NodeMode::Armed;
                self.faults = FaultFlags::default();
                self.last_sensor_us = now;
                self.watchdog_live = false;
                self.reset_controllers();
            }
            ModeCommand::Run(controller) => {
                if matches!(self.mode, NodeMode::Armed | NodeMode::Running) {
                    match self.build(controller) {
                        None => self.faults.0 |= FaultFlags::CONTROLLER_UNAVAILABLE,
                        Some(built) => {
                            if self.mode == NodeMode::Armed {
                                self.last_sensor_us = now;
                            }
                            self.running = Some(built);
                            self.controller = controller;
                            self.mode = NodeMode::Running;
                            self.reset_controllers();
                        }
                    }
                }
            }
            ModeCommand::Stop => {
                self.mode = NodeMode::Stopped;
                self.send_zero_torque(self.last_seq, false);
            }
        }
        self.send_status();
        if excitation_ended {
            self.send_excitation_status();
        }
    }

    /// A zero-torque actuator frame outside a step; `seq` is the last sensor frame's.
    fn send_zero_torque(&mut self, seq: u8, watchdog: bool) {
        self.last_output = StepOutput::default();
        self.send(Message::Actuator(ActuatorCommand {
            torque: 0.0,
            seq,
            flags: ActuatorFlags {
                watchdog,
                fault: true,
                ..Default::default()
            },
            controller: self.controller,
            mode: self.mode,
        }));
    }

    fn on_sensor(&mut self, sensor: SensorState) {
        let started = self.clock.now_us();
        self.last_sensor_us = started;
        self.last_seq = sensor.seq;
        self.watchdog_live = matches!(self.mode, NodeMode::Armed | NodeMode::Running);
        if let Some((last, answer)) = self.last_answer {
            if same_sensor_frame(&last, &sensor) {
                self.duplicate_sensor_frames = self.duplicate_sensor_frames.saturating_add(1);
                self.send(Message::Actuator(answer));
                return;
            }
        }
        let state = self.decoder.state(&sensor);
        let finite = state.is_finite();
        if !finite {
            bump(&mut self.counters.non_finite_inputs);
            self.faults.0 |= FaultFlags::NON_FINITE;
        }
        let mut out = StepOutput::default();
        let (mut excited, mut excitation_ended) = (false, false);
        if self.mode == NodeMode::Running {
            if let Some(running) = self.running.as_mut() {
                out = running.step(&state, &self.reference);
            }
            if !out.torque.is_finite() {
                out.torque = 0.0;
                out.flags.non_finite_input = true;
            }
            if out.flags.envelope_violation {
                bump(&mut self.status.envelope_violations);
            }
            (excited, excitation_ended) = self.excite(finite, state.beta, &mut out);
        }
        out.flags.non_finite_input |= !finite;
        self.last_output = out;
        let stopped = matches!(self.mode, NodeMode::Stopped | NodeMode::Fault);
        let answer = ActuatorCommand {
            torque: out.torque,
            seq: sensor.seq,
            flags: ActuatorFlags {
                saturated: out.flags.saturated,
                envelope_violation: out.flags.envelope_violation,
                fallback: out.flags.fallback,
                non_finite_input: out.flags.non_finite_input,
                watchdog: self.faults.has(FaultFlags::WATCHDOG),
                fault: stopped,
                excited,
            },
            controller: self.controller,
            mode: self.mode,
        };
        self.last_answer = Some((sensor, answer));
        self.send(Message::Actuator(answer));
        if excitation_ended {
            self.send_excitation_status();
        }
        let elapsed = self.clock.now_us().saturating_sub(started);
        if elapsed > u64::from(self.config.period_us) {
            bump(&mut self.status.overruns);
            self.faults.0 |= FaultFlags::OVERRUN;
        }
    }

    fn transfer_status(&mut self, op: TransferOp, role: u8, result: TransferResult, detail: u8) {
        let status = TransferStatus {
            op,
            role,
            result,
            detail,
            received: self.rx.received().min(usize::from(u16::MAX)) as u16,
            staged_roles: self.role_mask(true),
            active_roles: self.role_mask(false),
        };
        self.send(Message::TransferStatus(status));
    }

    fn on_transfer_control(&mut self, command: TransferControl) {
        match command {
            TransferControl::Begin {
                role,
                length,
                file_crc,
            } => {
                self.rx.reset();
                if usize::from(length) > BUF {
                    self.transfer = Transfer::Idle;
                    self.transfer_status(TransferOp::Begin, role as u8, TransferResult::TooLong, 0);
                    return;
                }
                self.transfer = Transfer::Receiving {
                    role,
                    length,
                    file_crc,
                };
                self.transfer_status(TransferOp::Begin, role as u8, TransferResult::Ok, 0);
            }
            TransferControl::Commit => {
                let staged = self.role_mask(true);
                let result = self.commit();
                self.transfer_status(TransferOp::Commit, staged, result, 0);
            }
            TransferControl::Abort => {
                self.rx.reset();
                self.transfer = Transfer::Idle;
                self.n_u.staged = false;
                self.n_cr.staged = false;
                self.model.staged = false;
                self.controller_file.staged = false;
                self.transfer_status(TransferOp::Abort, 0, TransferResult::Ok, 0);
            }
        }
    }

    /// Make every staged file active, if the result is a consistent set (see the module
    /// doc), and rebuild the running law from it.
    fn commit(&mut self) -> TransferResult {
        if self.role_mask(true) == 0 {
            return TransferResult::NoTransfer;
        }
        let controller = self.controller_file.after_commit().copied();
        if let Some(record) = &controller {
            let nets = [
                (
                    record.nets.n_u,
                    self.n_u.after_commit().map(InverseNet::model_crc),
                ),
                (
                    record.nets.n_cr,
                    self.n_cr.after_commit().map(InverseNet::model_crc),
                ),
                (
                    record.nets.model,
                    self.model.after_commit().map(ModelNet::model_crc),
                ),
            ];
            for (named, crc) in nets {
                if named.is_some() && crc != named {
                    return TransferResult::NetMismatch;
                }
            }
            if self.mode == NodeMode::Running && record.law.id() != self.controller {
                return TransferResult::Busy;
            }
        }
        self.n_u.commit();
        self.n_cr.commit();
        self.model.commit();
        self.controller_file.commit();
        if self.end_excitation(ExcitationState::ModeChange) {
            self.send_excitation_status();
        }
        if self.mode == NodeMode::Running {
            // The law is unchanged (checked above) and its files are consistent, so it
            // builds; a running node that could not rebuild would stop rather than run on.
            match self.build(self.controller) {
                Some(mut built) => {
                    built.reset();
                    self.running = Some(built);
                }
                None => {
                    self.running = None;
                    self.mode = NodeMode::Stopped;
                    self.faults.0 |= FaultFlags::CONTROLLER_UNAVAILABLE;
                }
            }
        }
        TransferResult::Ok
    }

    fn on_isotp(&mut self, bytes: IsoTpBytes) {
        let Transfer::Receiving {
            role,
            length,
            file_crc,
        } = self.transfer
        else {
            self.transfer_status(TransferOp::Data, 0, TransferResult::NoTransfer, 0);
            return;
        };
        let now = self.clock.now_us();
        let out = self.rx.on_frame(bytes.as_slice(), now);
        if let Some(expected) = self.rx.expected() {
            if expected != usize::from(length) {
                self.rx.reset();
                self.transfer = Transfer::Idle;
                self.transfer_status(
                    TransferOp::Data,
                    role as u8,
                    TransferResult::LengthMismatch,
                    0,
                );
                return;
            }
        }
        if let Some(flow) = out.flow {
            self.send(Message::IsoTpFlow(IsoTpBytes {
                len: isotp::FRAME_LEN as u8,
                data: flow,
            }));
        }
        match out.event {
            RxEvent::Pending => {}
            RxEvent::Failed(e) => {
                self.transfer = Transfer::Idle;
                let (result, detail) = isotp_result(e);
                self.transfer_status(TransferOp::Data, role as u8, result, detail);
            }
            RxEvent::Complete { len } => {
                self.transfer = Transfer::Idle;
                let result = if len != usize::from(length) {
                    TransferResult::LengthMismatch
                } else {
                    self.stage(role, file_crc)
                };
                self.transfer_status(TransferOp::Data, role as u8, result, 0);
            }
        }
    }

    /// Check the received file completely and put it in the inactive slot of `role`.
    fn stage(&mut self, role: ModelRole, file_crc: u32) -> TransferResult {
        let Some(bytes) = self.rx.message() else {
            return TransferResult::NoTransfer;
        };
        if role == ModelRole::Controller {
            let view = match decode_controller(bytes) {
                Ok(view) => view,
                Err(e) => return transfer_result(e),
            };
            if view.crc != file_crc {
                return TransferResult::CrcMismatch;
            }
            let record = ControllerRecord {
                law: view.header.law,
                predictor: view.header.predictor,
                nets: view.header.nets,
                crc: view.crc,
            };
            *self.controller_file.inactive_mut() = Some(record);
            self.controller_file.staged = true;
            return TransferResult::Ok;
        }
        let view = match model::decode(bytes) {
            Ok(view) => view,
            Err(e) => return transfer_result(e),
        };
        if view.crc != file_crc {
            return TransferResult::CrcMismatch;
        }
        if role == ModelRole::PlantModel {
            let model = match ModelNet::from_model(&view) {
                Ok(model) => model,
                Err(e) => return transfer_result(e.0),
            };
            *self.model.inactive_mut() = Some(model);
            self.model.staged = true;
            return TransferResult::Ok;
        }
        let net = match InverseNet::<NCTC_HIDDEN>::from_model(&view) {
            Ok(net) => net,
            Err(e) => return transfer_result(e.0),
        };
        let pair = if role == ModelRole::InverseDynamics {
            &mut self.n_u
        } else {
            &mut self.n_cr
        };
        *pair.inactive_mut() = Some(net);
        pair.staged = true;
        TransferResult::Ok
    }

    fn send_status(&mut self) {
        let status = self.status();
        self.send(Message::Status(status));
        self.status.seq = self.status.seq.wrapping_add(1);
    }

    fn run_timers(&mut self) {
        let now = self.clock.now_us();
        if self.watchdog_live
            && matches!(self.mode, NodeMode::Armed | NodeMode::Running)
            && now.saturating_sub(self.last_sensor_us) > self.config.watchdog_us()
        {
            self.mode = NodeMode::Fault;
            self.watchdog_live = false;
            self.faults.0 |= FaultFlags::WATCHDOG;
            self.status.watchdog_trips = self.status.watchdog_trips.saturating_add(1);
            self.send_zero_torque(self.last_seq, true);
            self.send_status();
            if self.end_excitation(ExcitationState::ModeChange) {
                self.send_excitation_status();
            }
        }
        if let Some(e) = self.rx.poll(now) {
            if let Transfer::Receiving { role, .. } = self.transfer {
                self.transfer = Transfer::Idle;
                let (result, detail) = isotp_result(e);
                self.transfer_status(TransferOp::Data, role as u8, result, detail);
            }
        }
        if now >= self.next_telemetry_us {
            self.next_telemetry_us = now.saturating_add(u64::from(self.config.telemetry_period_us));
            self.send_status();
            self.send(Message::Counters(self.counters));
            self.send_excitation_status();
            for role in ModelRole::ALL {
                let (staged, slot) = self.slot_info(role);
                let info = ModelInfo {
                    role,
                    active_crc: self.active_crc(role),
                    staged,
                    active_slot: slot & 1,
                    law: match role {
                        ModelRole::Controller => self.active_law(),
                        _ => None,
                    },
                };
                self.send(Message::ModelInfo(info));
            }
        }
        if now >= self.next_heartbeat_us {
            self.next_heartbeat_us = now.saturating_add(u64::from(self.config.heartbeat_period_us));
            let uptime = now.saturating_sub(self.started_us) / 1_000_000;
            let heartbeat = Heartbeat {
                counter: self.heartbeat_counter,
                mode: self.mode,
                uptime_s: uptime.min(u64::from(u16::MAX)) as u16,
            };
            self.heartbeat_counter = self.heartbeat_counter.wrapping_add(1);
            self.send(Message::Heartbeat(heartbeat));
        }
    }
}

/// Whether `b` is the very sensor frame `a` (same sequence number and the same bits).
fn same_sensor_frame(a: &SensorState, b: &SensorState) -> bool {
    a.seq == b.seq
        && a.alpha.to_bits() == b.alpha.to_bits()
        && a.beta.to_bits() == b.beta.to_bits()
        && a.alpha_rate.to_bits() == b.alpha_rate.to_bits()
        && a.beta_rate.to_bits() == b.beta_rate.to_bits()
}

#[cfg(test)]
mod tests;
