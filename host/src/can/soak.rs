//! The soak: the firmware node and a real-time plant on the simulated-clock wire of
//! [`super::lockstep`], for as many control steps as asked, with faults on every frame,
//! uploads and commits while the loop runs, plant pauses that must trip the watchdog, and
//! invariants checked at every tick.
//!
//! # What runs
//!
//! The node (`NodeConfig::new`, 100 Hz, watchdog after 5 periods) and the factory plant
//! (`twin::PLANT`, RK4 with 10 substeps) in phases of [`SoakOptions::phase_steps`] steps,
//! one law per phase in turn: LQR, and NCTC with arm feedback on the linearisation nets of
//! [`super::nets`] (designed as `neurocan train` designs it, LQR as its safe law). PD is
//! not soaked: it does not hold the arm, which drifts past the sensor frame's arm-angle
//! range within seconds (issue 14), so "the pendulum stays up" is no invariant for it. A
//! phase starts over a clean wire: stop, upload the law's controller
//! file (and the nets), commit, arm, run, the plant at a 0.05 rad tilt. Then the faults of
//! [`SoakOptions::rates`] act on every frame in both directions, and the plant runs in real
//! time: one sensor frame per period, resent after [`RESEND_US`] and twice that while no
//! answer came, the last torque held when none came at all. Every
//! [`SoakOptions::upload_every`] steps an upload starts while the loop runs: a variant of
//! the running law's controller file (it must become active), or every third time a
//! controller of another law (its commit must be refused, the running file kept). Every
//! [`SoakOptions::pause_every`] steps the plant goes silent for longer than the watchdog
//! bound, then re-arms the node.
//!
//! # Invariants (checked at every tick of [`TICK_US`])
//!
//! - Every actuator frame the node sends decodes, carries a finite torque with
//!   `|torque| ≤` the torque limit, and zero torque unless the node is running.
//! - The active controller file and nets are always files the soak uploaded whole (their
//!   CRC is one of the intended files'): never a corrupted or partial upload.
//! - The watchdog trips exactly when the last sensor frame the node received is more than
//!   `watchdog_us` old, at the first tick after that (the clock is simulated, so the bound
//!   is exact), and never otherwise.
//! - Counters only grow; no frame has an unknown id (faults flip data bits only); bad
//!   frames never outnumber the corrupted frames the node was sent; the node's watchdog
//!   trip count equals the soak's.
//! - A refused or failed upload leaves the active files as they were.
//! - For each law, the pendulum stays within [`SoakOptions::beta_limit`] of upright.

use std::collections::HashSet;

use embedded_can::{Frame, Id};
use neurocan_firmware::node::{Node, NodeConfig};
use neurocan_firmware::twin;
use neurocan_shared::can::isotp::{self, Sender};
use neurocan_shared::can::{
    split_id, ControllerId, FaultFlags, IsoTpBytes, Message, MessageKind, ModeCommand, ModelRole,
    NodeId, NodeMode, RawFrame, SensorState, TransferControl, TransferOp, TransferResult,
};
use neurocan_shared::control::LawConfig;
use neurocan_shared::model::controller::{ControllerFile, NetCrcs};
use neurocan_shared::plant::{FurutaPendulum, Integrator};

use super::lockstep::{FaultRates, FaultStats, Port, SimClock, Wire};

/// The simulated time between two polls of the node (µs).
pub const TICK_US: u64 = 500;
/// The plant resends an unanswered sensor frame after this long, and once more after twice
/// this (µs).
pub const RESEND_US: u64 = 3_000;
/// How long an upload step waits for the node's answer before it starts over (µs).
const REPLY_US: u64 = 20_000;
/// Attempts of one upload before it counts as failed.
pub const UPLOAD_TRIES: u32 = 10;
/// Most ticks a clean-wire setup exchange may take.
const SETUP_TICKS: u32 = 2_000;

/// What to soak.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoakOptions {
    /// Control steps in all.
    pub steps: u64,
    /// Faults on every frame after a phase's setup.
    pub rates: FaultRates,
    /// Seed of the faults.
    pub seed: u64,
    /// Steps of one law before the next.
    pub phase_steps: u64,
    /// Steps between uploads while the loop runs (0: none).
    pub upload_every: u64,
    /// Steps between plant pauses that trip the watchdog (0: none).
    pub pause_every: u64,
    /// Largest |β| (rad from upright) a holding law may let the pendulum reach.
    pub beta_limit: f64,
}

impl SoakOptions {
    /// `steps` steps with every fault at `rate` (delays of 3 ms), phases of 20,000 steps,
    /// an upload every 2,000 steps and a pause every 25,000.
    pub fn new(steps: u64, rate: f64, seed: u64) -> Self {
        Self {
            steps,
            rates: FaultRates::all(rate, 3_000),
            seed,
            phase_steps: 20_000,
            upload_every: 2_000,
            pause_every: 25_000,
            beta_limit: 0.5,
        }
    }
}

/// What a soak did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SoakReport {
    /// Control steps run.
    pub steps: u64,
    /// Steps per law.
    pub law_steps: Vec<(ControllerId, u64)>,
    /// Faults the wire applied.
    pub faults: FaultStats,
    /// Steps answered by the first sensor frame.
    pub answered_first: u64,
    /// Steps answered after a resend.
    pub answered_resent: u64,
    /// Steps with no answer (the plant held the last torque).
    pub held: u64,
    /// Uploads started while the loop ran.
    pub uploads: u64,
    /// Of those, committed and active.
    pub committed: u64,
    /// Of those, another law's controller refused at commit as it must be.
    pub refused_as_expected: u64,
    /// Of those, given up after [`UPLOAD_TRIES`] attempts (the active files unchanged).
    pub failed: u64,
    /// Upload attempts started over (lost or corrupted frames, refusals by the node).
    pub upload_restarts: u64,
    /// Watchdog trips (each checked against the exact bound).
    pub watchdog_trips: u64,
    /// Of those, caused by a plant pause.
    pub pauses: u64,
    /// Actuator frames checked.
    pub actuator_frames: u64,
    /// Times the host found the node not running (a delayed or corrupted mode command)
    /// and set it running again.
    pub recoveries: u64,
    /// Largest |β| from upright seen after each phase's first second (rad).
    pub max_abs_beta: f64,
}

/// An invariant that failed, with the step and tick where.
#[derive(Debug, thiserror::Error)]
#[error("soak step {step} (t = {time_us} µs): {what}")]
pub struct SoakError {
    /// Control step.
    pub step: u64,
    /// Simulated time.
    pub time_us: u64,
    /// What broke.
    pub what: String,
}

/// The files of one law: the controller and the nets it runs.
#[derive(Clone, Debug)]
struct LawFiles {
    law: ControllerId,
    controller: Vec<u8>,
    variants: Vec<Vec<u8>>,
}

/// NCTC with arm feedback for the linearisation nets: an LQR on the feedback-linearised
/// model from `n_cr`'s Jacobian at rest, as `neurocan train` designs it, LQR fallback.
fn nctc_arm(n_cr: &[u8]) -> Result<LawConfig, String> {
    let net = twin::inverse_net(n_cr).map_err(|e| format!("soak n_cr: {e}"))?;
    let jac = net
        .jacobian(&nalgebra::SVector::<f32, 5>::zeros())
        .map(f64::from);
    let model =
        crate::control::design::feedback_linearised(jac[0], [jac[1], jac[2], jac[3], jac[4]]);
    let q = nalgebra::SMatrix::<f64, 4, 4>::from_diagonal(&nalgebra::SVector::<f64, 4>::new(
        0.01, 100.0, 1.0, 1.0,
    ));
    let limits = crate::control::design::NctcLimits {
        pendulum_accel: f64::from(twin::NCTC.pendulum_accel_limit),
        arm_accel: f64::from(twin::NCTC.arm_accel_limit),
        integral: 1.0,
    };
    let (config, _) = crate::control::design::nctc_arm_gains(
        &model,
        &q,
        0.01,
        limits,
        f64::from(twin::PERIOD),
        f64::from(twin::TORQUE_LIMIT),
        neurocan_shared::control::SafeLaw::Lqr(twin::LQR),
    )
    .map_err(|e| format!("soak NCTC+arm design: {e}"))?;
    Ok(LawConfig::NctcArm(config))
}

fn controller_file(law: LawConfig, nets: NetCrcs, variant: u32) -> Result<Vec<u8>, String> {
    let nets = if law.id().needs_nets() {
        nets
    } else {
        NetCrcs::default()
    };
    ControllerFile::new(
        &format!("soak-{}-{variant}", law.id().name()),
        "neurocan soak",
        law,
        nets,
    )
    .to_bytes()
    .map_err(|e| format!("soak controller file: {e}"))
}

fn file_crc(file: &[u8]) -> u32 {
    file.len()
        .checked_sub(4)
        .and_then(|at| file.get(at..))
        .map_or(0, |c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// Where an upload is.
#[derive(Debug)]
enum UpState<'f> {
    Begin { sent_at: u64 },
    Data { sender: Sender<'f>, since: u64 },
    Commit { sent_at: u64 },
}

/// An upload (and its commit) in progress, over the faulty wire.
#[derive(Debug)]
struct Upload<'f> {
    role: ModelRole,
    file: &'f [u8],
    state: UpState<'f>,
    tries: u32,
    /// Whether the node must refuse the commit (another law while running).
    refuse: bool,
    /// The active CRC of the role when the upload started.
    before: Option<u32>,
}

/// How an upload ended.
#[derive(Debug, PartialEq, Eq)]
enum UpOutcome {
    Committed,
    Refused,
    Failed,
}

/// The node on the wire, its clock, and the soak's bookkeeping of what the node received.
struct Rig {
    node: Node<Port, SimClock>,
    wire: Wire,
    clock: SimClock,
    id: NodeId,
    step: u64,
    /// Frames for the host from the last tick.
    inbox: Vec<Message>,
    /// When the node last received a sensor frame for it (µs), while the watchdog watches.
    last_sensor: Option<u64>,
    last_trips: u8,
    last_counters: neurocan_shared::can::Counters,
    good_crcs: HashSet<u32>,
    torque_limit: f32,
    report: SoakReport,
}

impl Rig {
    fn fail(&self, what: impl Into<String>) -> SoakError {
        SoakError {
            step: self.step,
            time_us: self.clock.now(),
            what: what.into(),
        }
    }

    fn send(&mut self, message: Message) -> Result<(), SoakError> {
        let frame: RawFrame = message
            .encode(self.id)
            .map_err(|e| self.fail(format!("encode {message:?}: {e}")))?;
        self.wire.send_to_node(self.clock.now(), frame);
        Ok(())
    }

    /// One tick: advance the clock, deliver, poll the node, collect, check.
    fn tick(&mut self) -> Result<(), SoakError> {
        self.clock.advance(TICK_US);
        let now = self.clock.now();
        let delivered = self.wire.pump(now).delivered_to_node;
        // What the watchdog watches, from the frames as the node will read them in this
        // poll (the soak's own model of the rule in the node's module doc, not the node's
        // state): a sensor frame while armed or running restarts the wait, an arm or stop
        // command ends it, a run command from armed restarts it.
        let mut mode = self.node.mode();
        for frame in &delivered {
            let Ok((to, message)) = Message::decode_frame(frame) else {
                continue;
            };
            if to != self.id {
                continue;
            }
            let watching = matches!(mode, NodeMode::Armed | NodeMode::Running);
            match message {
                Message::Sensor(_) if watching => self.last_sensor = Some(now),
                Message::Mode(ModeCommand::Arm) => {
                    mode = NodeMode::Armed;
                    self.last_sensor = None;
                }
                Message::Mode(ModeCommand::Stop) => {
                    mode = NodeMode::Stopped;
                    self.last_sensor = None;
                }
                Message::Mode(ModeCommand::Run(law))
                    if watching && self.node.active_law() == Some(law) =>
                {
                    if mode == NodeMode::Armed && self.last_sensor.is_some() {
                        self.last_sensor = Some(now);
                    }
                    mode = NodeMode::Running;
                }
                _ => {}
            }
        }
        self.node.poll();
        let pumped = self.wire.pump(now);
        for frame in &pumped.sent_by_node {
            self.check_sent(frame)?;
        }
        self.inbox = pumped
            .to_host
            .iter()
            .filter_map(|f| match Message::decode_frame(f) {
                Ok((from, m)) if from == self.id => Some(m),
                _ => None,
            })
            .collect();
        self.check_state(now)
    }

    fn check_sent(&mut self, frame: &RawFrame) -> Result<(), SoakError> {
        let Id::Standard(id) = frame.id() else {
            return Err(self.fail("the node sent an extended id"));
        };
        let (kind, _) = split_id(id).map_err(|e| self.fail(format!("node frame id: {e}")))?;
        let message = Message::decode_frame(frame)
            .map_err(|e| self.fail(format!("the node sent a frame that does not decode: {e}")))?
            .1;
        if kind != MessageKind::ActuatorCommand {
            return Ok(());
        }
        let Message::Actuator(a) = message else {
            return Err(self.fail("an actuator id without an actuator message"));
        };
        self.report.actuator_frames += 1;
        if !a.torque.is_finite() || a.torque.abs() > self.torque_limit {
            return Err(self.fail(format!(
                "actuator torque {} outside ±{}",
                a.torque, self.torque_limit
            )));
        }
        if a.mode != NodeMode::Running && a.torque != 0.0 {
            return Err(self.fail(format!(
                "torque {} sent in mode {}",
                a.torque,
                a.mode.name()
            )));
        }
        Ok(())
    }

    fn check_state(&mut self, now: u64) -> Result<(), SoakError> {
        for role in ModelRole::ALL {
            if let Some(crc) = self.node.active_crc(role) {
                if !self.good_crcs.contains(&crc) {
                    return Err(self.fail(format!(
                        "active {} file {crc:#010x} is not a file the soak uploaded",
                        role.name()
                    )));
                }
            }
        }
        let status = self.node.status();
        let bound = self.node.config().watchdog_us();
        let tripped = status.watchdog_trips != self.last_trips;
        if tripped {
            self.last_trips = status.watchdog_trips;
            self.report.watchdog_trips += 1;
            let gap = self.last_sensor.map(|t| now - t);
            match gap {
                Some(gap) if gap > bound && gap <= bound + TICK_US => {}
                _ => {
                    return Err(self.fail(format!(
                        "watchdog tripped {gap:?} µs after the last sensor frame; the bound is \
                         {bound} µs, polled every {TICK_US} µs"
                    )))
                }
            }
            if !status.faults.has(FaultFlags::WATCHDOG) || status.mode != NodeMode::Fault {
                return Err(self.fail("a watchdog trip without the fault flag and mode"));
            }
            self.last_sensor = None;
        } else if !matches!(status.mode, NodeMode::Armed | NodeMode::Running) {
            // Stopped, idle or faulted: nothing is watched until the next sensor frame
            // after an arm command.
            self.last_sensor = None;
        } else if let Some(t) = self.last_sensor {
            if matches!(status.mode, NodeMode::Armed | NodeMode::Running) && now - t > bound {
                return Err(self.fail(format!(
                    "no watchdog trip {} µs after the last sensor frame (bound {bound} µs)",
                    now - t
                )));
            }
        }
        let c = self.node.counters();
        let old = self.last_counters;
        let grew = c.unknown_ids >= old.unknown_ids
            && c.bad_frames >= old.bad_frames
            && c.non_finite_inputs >= old.non_finite_inputs
            && c.bus_errors >= old.bus_errors;
        if !grew {
            return Err(self.fail(format!("counters went back: {old:?} -> {c:?}")));
        }
        if c.unknown_ids != 0 || c.bus_errors != 0 {
            return Err(self.fail(format!(
                "unknown ids or bus errors on a wire that flips data bits only: {c:?}"
            )));
        }
        let corrupted = self.wire.corrupted_towards_node();
        if u64::from(c.bad_frames) > corrupted {
            return Err(self.fail(format!(
                "{} bad frames counted, only {corrupted} corrupted frames sent to the node",
                c.bad_frames
            )));
        }
        self.last_counters = c;
        Ok(())
    }

    /// Send `message` and tick until `done` accepts a frame (resending every `REPLY_US`).
    fn exchange(
        &mut self,
        message: Message,
        mut done: impl FnMut(&Node<Port, SimClock>, &Message) -> bool,
    ) -> Result<(), SoakError> {
        let mut sent_at = self.clock.now();
        self.send(message)?;
        for _ in 0..SETUP_TICKS {
            self.tick()?;
            if self.inbox.iter().any(|m| done(&self.node, m)) {
                return Ok(());
            }
            if self.clock.now() - sent_at >= REPLY_US {
                sent_at = self.clock.now();
                self.send(message)?;
            }
        }
        Err(self.fail(format!("no answer to {message:?}")))
    }

    /// Arm (if the node is not armed or running) and run `law`, until it runs: a run
    /// command corrupted into a stop, or overtaken by a late arm, is followed by another.
    fn run_law(&mut self, law: ControllerId) -> Result<(), SoakError> {
        for _ in 0..UPLOAD_TRIES * 5 {
            if !matches!(self.node.mode(), NodeMode::Armed | NodeMode::Running) {
                self.mode(ModeCommand::Arm)?;
            }
            self.send(Message::Mode(ModeCommand::Run(law)))?;
            for _ in 0..REPLY_US / TICK_US {
                self.tick()?;
                let ran = self.node.mode() == NodeMode::Running
                    && self.inbox.iter().any(|m| matches!(m, Message::Status(_)));
                if ran {
                    return Ok(());
                }
            }
        }
        Err(self.fail(format!("the node does not run {}", law.name())))
    }

    fn mode(&mut self, command: ModeCommand) -> Result<(), SoakError> {
        let want = match command {
            ModeCommand::Arm => NodeMode::Armed,
            ModeCommand::Run(_) => NodeMode::Running,
            ModeCommand::Stop => NodeMode::Stopped,
            ModeCommand::Idle => NodeMode::Idle,
        };
        self.exchange(Message::Mode(command), |node, m| {
            matches!(m, Message::Status(_)) && node.mode() == want
        })
    }

    /// Upload and commit over whatever wire there is, to the end (setup only).
    fn deploy(&mut self, role: ModelRole, file: &[u8]) -> Result<(), SoakError> {
        let mut upload = Upload::start(self, role, file, false)?;
        loop {
            self.tick()?;
            if let Some(outcome) = upload.on_tick(self)? {
                return match outcome {
                    UpOutcome::Committed => Ok(()),
                    other => Err(self.fail(format!(
                        "setup upload of the {} file: {other:?}",
                        role.name()
                    ))),
                };
            }
        }
    }
}

impl<'f> Upload<'f> {
    fn start(
        rig: &mut Rig,
        role: ModelRole,
        file: &'f [u8],
        refuse: bool,
    ) -> Result<Self, SoakError> {
        let mut upload = Self {
            role,
            file,
            state: UpState::Begin { sent_at: 0 },
            tries: 0,
            refuse,
            before: rig.node.active_crc(role),
        };
        upload.begin(rig)?;
        Ok(upload)
    }

    fn begin(&mut self, rig: &mut Rig) -> Result<(), SoakError> {
        self.tries += 1;
        if self.tries > 1 {
            rig.report.upload_restarts += 1;
        }
        self.state = UpState::Begin {
            sent_at: rig.clock.now(),
        };
        rig.send(Message::TransferControl(TransferControl::Begin {
            role: self.role,
            length: self.file.len() as u16,
            file_crc: file_crc(self.file),
        }))
    }

    /// Start over, or give up after [`UPLOAD_TRIES`].
    fn retry(&mut self, rig: &mut Rig) -> Result<Option<UpOutcome>, SoakError> {
        if rig.node.active_crc(self.role) != self.before {
            return Err(rig.fail(format!(
                "a failed upload changed the active {} file",
                self.role.name()
            )));
        }
        if self.tries >= UPLOAD_TRIES {
            // Best effort: drop whatever this upload staged.
            rig.send(Message::TransferControl(TransferControl::Abort))?;
            return Ok(Some(UpOutcome::Failed));
        }
        self.begin(rig)?;
        Ok(None)
    }

    /// Advance on the frames of the last tick.
    fn on_tick(&mut self, rig: &mut Rig) -> Result<Option<UpOutcome>, SoakError> {
        let now = rig.clock.now();
        let inbox = std::mem::take(&mut rig.inbox);
        let status = |op: TransferOp| {
            inbox.iter().find_map(|m| match m {
                Message::TransferStatus(s) if s.op == op => Some(*s),
                _ => None,
            })
        };
        let result = match &mut self.state {
            UpState::Begin { sent_at } => match status(TransferOp::Begin) {
                Some(s) if s.result == TransferResult::Ok => {
                    let config = isotp::Config {
                        timeout_us: REPLY_US,
                        ..isotp::Config::default()
                    };
                    match Sender::new(self.file, config, now) {
                        Ok((sender, first)) => {
                            rig.send(Message::IsoTpData(IsoTpBytes {
                                len: 8,
                                data: first,
                            }))?;
                            self.state = UpState::Data { sender, since: now };
                            None
                        }
                        Err(e) => return Err(rig.fail(format!("ISO-TP sender: {e}"))),
                    }
                }
                Some(_) => self.retry(rig)?,
                None if now - *sent_at >= REPLY_US => self.retry(rig)?,
                None => None,
            },
            UpState::Data { sender, since } => {
                let mut restart = false;
                for m in &inbox {
                    if let Message::IsoTpFlow(bytes) = m {
                        if sender.on_frame(bytes.as_slice(), now).is_err() {
                            restart = true;
                        }
                    }
                }
                let mut out = Vec::new();
                while !restart {
                    match sender.poll(now) {
                        Ok(Some(frame)) => out.push(frame),
                        Ok(None) => break,
                        Err(_) => restart = true,
                    }
                }
                if !out.is_empty() {
                    *since = now;
                }
                for data in out {
                    rig.send(Message::IsoTpData(IsoTpBytes { len: 8, data }))?;
                }
                match status(TransferOp::Data) {
                    _ if restart => self.retry(rig)?,
                    Some(s) if s.result == TransferResult::Ok && sender.is_done() => {
                        self.state = UpState::Commit { sent_at: now };
                        rig.send(Message::TransferControl(TransferControl::Commit))?;
                        None
                    }
                    Some(s) if s.result != TransferResult::Ok => self.retry(rig)?,
                    _ if sender.is_done() && now - *since >= REPLY_US => self.retry(rig)?,
                    _ => None,
                }
            }
            UpState::Commit { sent_at } => {
                let answered = status(TransferOp::Commit);
                let active = rig.node.active_crc(self.role);
                let want = file_crc(self.file);
                if self.refuse {
                    match answered {
                        // Busy (another law while running) or, for an NCTC file whose
                        // nets are not there, NetMismatch: refused either way.
                        Some(s)
                            if matches!(
                                s.result,
                                TransferResult::Busy | TransferResult::NetMismatch
                            ) =>
                        {
                            if active != self.before {
                                return Err(rig.fail("a refused commit changed the active file"));
                            }
                            // Drop the staged file so the next upload starts clean.
                            rig.send(Message::TransferControl(TransferControl::Abort))?;
                            Some(UpOutcome::Refused)
                        }
                        Some(s) if s.result == TransferResult::Ok => {
                            return Err(rig
                                .fail("the node committed another law's controller while running"))
                        }
                        _ if now - *sent_at >= REPLY_US => self.retry(rig)?,
                        _ => None,
                    }
                } else if active == Some(want) {
                    Some(UpOutcome::Committed)
                } else if answered.is_some_and(|s| s.result == TransferResult::Ok) {
                    return Err(rig.fail(format!(
                        "commit answered Ok but the active {} file is {active:?}",
                        self.role.name()
                    )));
                } else if answered.is_some() || now - *sent_at >= REPLY_US {
                    self.retry(rig)?
                } else {
                    None
                }
            }
        };
        rig.inbox = inbox;
        Ok(result)
    }
}

/// The plant's side of one period: send the sensor frame, resend it, apply the answer.
struct PlantSide {
    plant: FurutaPendulum,
    integrator: Integrator,
    state: [f64; 4],
    torque: f32,
}

/// Run the soak (see the module doc).
pub fn soak(options: &SoakOptions) -> Result<SoakReport, SoakError> {
    let id = NodeId::new(1).unwrap_or_else(|| unreachable!("1 is a node id"));
    let clock = SimClock::default();
    let (wire, port) = Wire::new(FaultRates::default(), options.seed);
    let config = NodeConfig::new(id);
    let node = Node::new(port, clock.clone(), config).map_err(|e| SoakError {
        step: 0,
        time_us: 0,
        what: format!("node: {e}"),
    })?;
    let plant = FurutaPendulum::new(twin::PLANT).map_err(|e| SoakError {
        step: 0,
        time_us: 0,
        what: format!("plant: {e}"),
    })?;
    let (n_u, n_cr) = super::nets::linear_inverse_nets(&plant, twin::PLANT_NAME);
    let to_bytes = |m: neurocan_shared::model::ModelFile| {
        m.to_bytes().map_err(|e| SoakError {
            step: 0,
            time_us: 0,
            what: format!("soak net: {e}"),
        })
    };
    let (n_u, n_cr) = (to_bytes(n_u)?, to_bytes(n_cr)?);
    let nets = NetCrcs {
        n_u: Some(file_crc(&n_u)),
        n_cr: Some(file_crc(&n_cr)),
        model: None,
    };
    let setup_error = |what| SoakError {
        step: 0,
        time_us: 0,
        what,
    };
    let laws = [
        LawConfig::Lqr(twin::LQR),
        nctc_arm(&n_cr).map_err(setup_error)?,
    ];
    let mut files = Vec::new();
    for law in laws {
        let setup = |v| {
            controller_file(law, nets, v).map_err(|what| SoakError {
                step: 0,
                time_us: 0,
                what,
            })
        };
        files.push(LawFiles {
            law: law.id(),
            controller: setup(0)?,
            variants: vec![setup(1)?, setup(2)?],
        });
    }
    let mut good_crcs: HashSet<u32> = [file_crc(&n_u), file_crc(&n_cr)].into();
    for f in &files {
        good_crcs.insert(file_crc(&f.controller));
        good_crcs.extend(f.variants.iter().map(|v| file_crc(v)));
    }
    let mut rig = Rig {
        node,
        wire,
        clock,
        id,
        step: 0,
        inbox: Vec::new(),
        last_sensor: None,
        last_trips: 0,
        last_counters: Default::default(),
        good_crcs,
        torque_limit: twin::TORQUE_LIMIT,
        report: SoakReport::default(),
    };
    let integrator = Integrator::new(f64::from(twin::PERIOD), 10).map_err(|e| SoakError {
        step: 0,
        time_us: 0,
        what: format!("integrator: {e:?}"),
    })?;
    let mut side = PlantSide {
        plant,
        integrator,
        state: [0.0; 4],
        torque: 0.0,
    };
    let period_us = u64::from(rig.node.config().period_us);
    let ticks_per_period = period_us / TICK_US;
    let mut phase = 0usize;
    while rig.step < options.steps {
        let law_files = &files[phase % files.len()];
        let law = law_files.law;
        // Setup over a clean wire.
        rig.wire.set_rates(FaultRates::default());
        rig.mode(ModeCommand::Stop)?;
        rig.exchange(
            Message::TransferControl(TransferControl::Abort),
            |node, m| {
                matches!(m, Message::TransferStatus(s) if s.op == TransferOp::Abort)
                    && ModelRole::ALL.iter().all(|r| !node.staged(*r))
            },
        )?;
        if law.needs_nets() {
            rig.deploy(ModelRole::InverseDynamics, &n_u)?;
            rig.deploy(ModelRole::ComputedReference, &n_cr)?;
        }
        rig.deploy(ModelRole::Controller, &law_files.controller)?;
        rig.mode(ModeCommand::Arm)?;
        rig.run_law(law)?;
        rig.wire.set_rates(options.rates);
        side.state = [0.0, 0.05, 0.0, 0.0];
        side.torque = 0.0;
        let phase_end = (rig.step + options.phase_steps.max(1)).min(options.steps);
        let phase_start = rig.step;
        let mut upload: Option<Upload<'_>> = None;
        let mut uploads_in_phase = 0u64;
        let mut seq: u8 = 0;
        let mut last_not_running = false;
        while rig.step < phase_end {
            let k = rig.step;
            if options.pause_every > 0 && k > phase_start && k % options.pause_every == 0 {
                pause(&mut rig, law, period_us)?;
                upload = None;
            }
            if upload.is_none()
                && options.upload_every > 0
                && k > phase_start
                && k % options.upload_every == 0
            {
                uploads_in_phase += 1;
                rig.report.uploads += 1;
                let refuse = uploads_in_phase % 3 == 0;
                let file: &[u8] = if refuse {
                    &files[(phase + 1) % files.len()].controller
                } else {
                    &law_files.variants[(uploads_in_phase % 2) as usize]
                };
                upload = Some(Upload::start(
                    &mut rig,
                    ModelRole::Controller,
                    file,
                    refuse,
                )?);
            }
            seq = seq.wrapping_add(1);
            let (sensor, _) = SensorState::from_plant_state(&side.state, seq);
            rig.send(Message::Sensor(sensor))?;
            let mut answer = None;
            let mut resent = false;
            for t in 1..=ticks_per_period {
                rig.tick()?;
                if answer.is_none() {
                    answer = rig.inbox.iter().find_map(|m| match m {
                        Message::Actuator(a) if a.seq == seq => Some(*a),
                        _ => None,
                    });
                }
                if let Some(u) = upload.as_mut() {
                    if let Some(outcome) = u.on_tick(&mut rig)? {
                        match outcome {
                            UpOutcome::Committed => rig.report.committed += 1,
                            UpOutcome::Refused => rig.report.refused_as_expected += 1,
                            UpOutcome::Failed => rig.report.failed += 1,
                        }
                        upload = None;
                    }
                }
                let since = t * TICK_US;
                if answer.is_none() && (since == RESEND_US || since == 2 * RESEND_US) {
                    resent = true;
                    rig.send(Message::Sensor(sensor))?;
                }
            }
            // The host supervises the mode: a delayed or corrupted mode command (or a
            // watchdog trip) can leave the node armed, stopped or faulted; it is re-armed
            // and told to run again, as an operator would.
            // Two answers in a row, so that one corrupted mode byte is not taken for it.
            let not_running = answer.is_some_and(|a| a.mode != NodeMode::Running);
            let confirmed = not_running && last_not_running;
            last_not_running = not_running && !confirmed;
            if let Some(a) = answer.filter(|_| confirmed) {
                rig.report.recoveries += 1;
                if a.mode != NodeMode::Armed {
                    rig.mode(ModeCommand::Arm)?;
                }
                rig.run_law(law)?;
            }
            match answer {
                // The actuator ignores a torque it cannot apply (not a number, or beyond
                // its limit: a corrupted frame the CAN CRC missed) and holds the last one.
                Some(a) if a.torque.is_finite() && a.torque.abs() <= rig.torque_limit => {
                    side.torque = a.torque;
                    if resent {
                        rig.report.answered_resent += 1;
                    } else {
                        rig.report.answered_first += 1;
                    }
                }
                _ => rig.report.held += 1,
            }
            side.state = side
                .integrator
                .step(&side.plant, &side.state, f64::from(side.torque));
            if !side.state.iter().all(|v| v.is_finite()) {
                return Err(rig.fail(format!("plant state not finite: {:?}", side.state)));
            }
            let beta = libm::remainder(side.state[1], 2.0 * std::f64::consts::PI).abs();
            if k - phase_start >= 100 {
                rig.report.max_abs_beta = rig.report.max_abs_beta.max(beta);
                if beta > options.beta_limit {
                    return Err(rig.fail(format!(
                        "{}: the pendulum is {beta:.3} rad from upright (limit {}), state {:?}, \
                         counters {:?}",
                        law.name(),
                        options.beta_limit,
                        side.state,
                        rig.node.counters()
                    )));
                }
            }
            rig.step += 1;
        }
        match rig.report.law_steps.iter_mut().find(|(l, _)| *l == law) {
            Some((_, n)) => *n += rig.step - phase_start,
            None => rig.report.law_steps.push((law, rig.step - phase_start)),
        }
        phase += 1;
    }
    rig.report.steps = rig.step;
    rig.report.faults = rig.wire.stats();
    Ok(rig.report)
}

/// The plant goes silent past the watchdog bound (the trip is checked by [`Rig::tick`]),
/// then re-arms and runs `law` again over the faulty wire.
fn pause(rig: &mut Rig, law: ControllerId, period_us: u64) -> Result<(), SoakError> {
    let trips = rig.report.watchdog_trips;
    let bound = rig.node.config().watchdog_us();
    let ticks = (bound + 3 * period_us) / TICK_US;
    for _ in 0..ticks {
        rig.tick()?;
    }
    if rig.report.watchdog_trips != trips + 1 {
        return Err(rig.fail(format!(
            "a {} µs pause tripped the watchdog {} times",
            ticks * TICK_US,
            rig.report.watchdog_trips - trips
        )));
    }
    rig.report.pauses += 1;
    rig.mode(ModeCommand::Arm)?;
    rig.run_law(law)
}

/// The report as the soak command prints it.
pub fn summary(rate: f64, r: &SoakReport) -> String {
    let laws: Vec<String> = r
        .law_steps
        .iter()
        .map(|(l, n)| format!("{}:{n}", l.name()))
        .collect();
    format!(
        "SOAK rate={:.0}% steps={} laws=[{}] frames={} dropped={} duplicated={} corrupted={} \
         reordered={} delayed={} answered={} answered_after_resend={} held={} uploads={} \
         committed={} refused_as_expected={} failed={} restarts={} watchdog_trips={} pauses={} \
         recoveries={} actuator_frames={} max_abs_beta={:.4}",
        rate * 100.0,
        r.steps,
        laws.join(","),
        r.faults.frames,
        r.faults.dropped,
        r.faults.duplicated,
        r.faults.corrupted,
        r.faults.reordered,
        r.faults.delayed,
        r.answered_first,
        r.answered_resent,
        r.held,
        r.uploads,
        r.committed,
        r.refused_as_expected,
        r.failed,
        r.upload_restarts,
        r.watchdog_trips,
        r.pauses,
        r.recoveries,
        r.actuator_frames,
        r.max_abs_beta
    )
}
