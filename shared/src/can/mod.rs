//! The NeuroCAN CAN protocol: identifiers, messages and their encoders and decoders.
//!
//! # Identifiers
//!
//! Classic CAN, 11-bit identifiers: `id = kind << 4 | node`. The upper seven bits say which
//! message ([`MessageKind`], lower value = higher bus priority), the lower four which board
//! ([`NodeId`], 0..=15), so up to sixteen boards share a bus and every message names the board
//! it comes from or goes to. The mode command has the highest priority, then the sensor and
//! actuator frames of the control loop; the model transfer and the excitation command and
//! status run at the lowest priorities so they can never delay a control step.
//!
//! # Layout
//!
//! Every message has a fixed data length and Intel (little-endian) bit fields listed in
//! [`signal::MESSAGES`]; `shared/neurocan.dbc` is the same description for tools (the DBC
//! shows node 1; add `node - 1` to each id for another board). The model-transfer channel
//! carries ISO-TP ([`isotp`]) on [`MessageKind::IsoTpData`] and [`MessageKind::IsoTpFlow`].
//!
//! # Model transfer
//!
//! ```text
//! host                                        node
//! TransferControl Begin{role, length, crc} ->
//!                                          <- TransferStatus{op: Begin, result}
//! IsoTpData first frame                    ->
//!                                          <- IsoTpFlow continue (block size 8)
//! IsoTpData consecutive frames …           ->  (a flow control after every block)
//!                                          <- TransferStatus{op: Data, result}
//! TransferControl Commit                   ->
//!                                          <- TransferStatus{op: Commit, result}
//! ```
//!
//! The node checks the received file completely (length against the begin command, the file
//! CRC, the model decode, the CRC against the begin command, kind and shape) before it stages
//! it; every refusal is a [`TransferResult`] code the host shows. Commit swaps every staged
//! net in at once; abort drops them.
//!
//! # Excitation
//!
//! [`ExcitationCommand`] starts a known excitation ([`ExcitationSpec`]) on a running node, or
//! stops it; the node answers at once with an [`ExcitationStatus`], sends one when the
//! excitation ends by itself, and one with every telemetry period. Each actuator frame of a
//! step the excitation was added to has [`ActuatorFlags::excited`] set, and its torque is
//! the input applied: `sat(u_ctrl + e_k)`. When and why a node stops an excitation is
//! `neurocan_firmware::control::excitation`.
//!
//! # Contract
//!
//! [`Message::decode`] never panics, whatever the identifier and bytes: it returns a small
//! [`DecodeError`] for an unknown id, a wrong data length or a field value outside its enum.
//! [`Message::encode`] refuses a non-finite or out-of-range physical value instead of
//! wrapping it. The two are exact inverses on the quantisation grid of each signal, which
//! the golden-byte tests pin.

use core::fmt;

use embedded_can::{Frame, Id, StandardId};

pub mod isotp;
pub mod signal;
pub mod slcan;

use signal::{MessageSpec, SignalSpec};

/// The version of this protocol; the one place it is defined. Bump it on any layout change.
pub const PROTOCOL_VERSION: u8 = 3;

/// A board's address on the bus (0..=15).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeId(u8);

impl NodeId {
    /// Largest node id.
    pub const MAX: u8 = 15;

    /// The node id `raw`, or `None` above [`Self::MAX`].
    pub const fn new(raw: u8) -> Option<Self> {
        if raw <= Self::MAX {
            Some(Self(raw))
        } else {
            None
        }
    }

    /// The raw value.
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node {}", self.0)
    }
}

/// Which message a frame carries: the upper seven bits of its identifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// Host to node: idle, arm, run a controller, stop.
    ModeCommand = 0x01,
    /// Plant to node: measured angles and rates.
    SensorState = 0x02,
    /// Node to plant: torque to apply.
    ActuatorCommand = 0x03,
    /// Host to node: the pendulum reference.
    Reference = 0x04,
    /// Host to node: begin, commit or abort a model transfer.
    TransferControl = 0x05,
    /// Node to host: the result of a transfer step.
    TransferStatus = 0x06,
    /// Node to host: mode, faults and loop counters.
    Status = 0x07,
    /// Node to host: rejected frames and bus errors.
    Counters = 0x08,
    /// Node to host: the active model of one role and its CRC.
    ModelInfo = 0x09,
    /// Node to host: alive.
    Heartbeat = 0x0A,
    /// Host to node: ISO-TP frames carrying a model file.
    IsoTpData = 0x0B,
    /// Node to host: ISO-TP flow control.
    IsoTpFlow = 0x0C,
    /// Host to node: start or stop the identification excitation.
    ExcitationCommand = 0x0D,
    /// Node to host: the excitation's state and samples.
    ExcitationStatus = 0x0E,
}

impl MessageKind {
    /// Every kind, in id order.
    pub const ALL: [MessageKind; 14] = [
        Self::ModeCommand,
        Self::SensorState,
        Self::ActuatorCommand,
        Self::Reference,
        Self::TransferControl,
        Self::TransferStatus,
        Self::Status,
        Self::Counters,
        Self::ModelInfo,
        Self::Heartbeat,
        Self::IsoTpData,
        Self::IsoTpFlow,
        Self::ExcitationCommand,
        Self::ExcitationStatus,
    ];

    /// The kind with code `code`, if any.
    pub fn from_code(code: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u16 == code)
    }

    /// The 11-bit identifier of this message for `node`.
    #[inline(always)]
    pub fn id(self, node: NodeId) -> StandardId {
        // (0x0E << 4) | 15 = 0xEF < 0x7FF: always a valid standard id.
        StandardId::new(((self as u16) << 4) | u16::from(node.get())).unwrap_or(StandardId::ZERO)
    }

    /// The layout of this message.
    #[inline(always)]
    pub fn spec(self) -> &'static MessageSpec {
        signal::spec(self)
    }
}

/// Split a standard identifier into message kind and node.
pub fn split_id(id: StandardId) -> Result<(MessageKind, NodeId), DecodeError> {
    let raw = id.as_raw();
    let kind = MessageKind::from_code(raw >> 4).ok_or(DecodeError::UnknownId { id: raw })?;
    let node = NodeId((raw & 0x0F) as u8);
    Ok((kind, node))
}

/// Why a message could not be written to a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EncodeError {
    /// A physical value is NaN or infinite (and the signal has no "not available" code).
    NonFinite {
        /// The signal.
        signal: &'static str,
    },
    /// A physical value does not fit the signal's range.
    OutOfRange {
        /// The signal.
        signal: &'static str,
    },
    /// The frame type refused the identifier or data.
    FrameRejected,
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite { signal } => write!(f, "signal {signal}: value is not finite"),
            Self::OutOfRange { signal } => write!(f, "signal {signal}: value out of range"),
            Self::FrameRejected => write!(f, "the frame type refused the id or data"),
        }
    }
}

impl core::error::Error for EncodeError {}

/// Why a frame is not a valid NeuroCAN message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum DecodeError {
    /// A 29-bit identifier: NeuroCAN uses 11-bit ones only.
    ExtendedId,
    /// A remote frame: NeuroCAN sends none.
    RemoteFrame,
    /// The identifier's message code is not one of ours.
    UnknownId {
        /// The raw identifier.
        id: u16,
    },
    /// The data length differs from the message's.
    WrongDlc {
        /// The message.
        kind: MessageKind,
        /// Its data length.
        expected: u8,
        /// The frame's.
        found: u8,
    },
    /// A field holds a value its enum does not define.
    BadValue {
        /// The signal.
        signal: &'static str,
        /// The raw value.
        raw: u32,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::ExtendedId => write!(f, "extended (29-bit) identifier"),
            Self::RemoteFrame => write!(f, "remote frame"),
            Self::UnknownId { id } => write!(f, "unknown identifier {id:#05x}"),
            Self::WrongDlc {
                kind,
                expected,
                found,
            } => write!(f, "{kind:?}: data length {found}, expected {expected}"),
            Self::BadValue { signal, raw } => write!(f, "signal {signal}: invalid value {raw}"),
        }
    }
}

impl core::error::Error for DecodeError {}

pub use crate::control::ControllerId;
pub use crate::excitation::{ExcitationKind, ExcitationSignal, ExcitationSpec, ExcitationState};

/// The frame's view of an excitation (kept here, with the codec it runs, so the excitation
/// module needs nothing of the CAN layer).
impl ExcitationSpec {
    /// The spec as a node receives it from the command frame: the amplitude rounded to a
    /// multiple of [`crate::excitation::AMPLITUDE_STEP`] by the frame's own encoder and decoder, everything else
    /// unchanged. The host regenerates a node's samples from this, never from the spec it
    /// typed, so both sides start from the same bits.
    pub fn as_sent(&self) -> Result<Self, crate::excitation::ExcitationError> {
        self.validate()?;
        let message = Message::Excitation(ExcitationCommand::Start(*self));
        let sent = NodeId::new(0)
            .and_then(|node| message.encode::<RawFrame>(node).ok())
            .and_then(|frame| Message::decode_frame(&frame).ok());
        match sent {
            Some((_, Message::Excitation(ExcitationCommand::Start(spec)))) => Ok(spec),
            // validate() passed, so the frame encodes and decodes (tested below).
            _ => Err(crate::excitation::ExcitationError::Amplitude),
        }
    }
}

/// What a node is doing. The code is the wire value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum NodeMode {
    /// Not controlling; zero torque; watchdog off.
    #[default]
    Idle = 0,
    /// Ready: zero torque, watchdog on, waiting for a run command.
    Armed = 1,
    /// Running a controller.
    Running = 2,
    /// Stopped by a stop command: zero torque until re-armed.
    Stopped = 3,
    /// A fault (watchdog, bus-off): zero torque until re-armed.
    Fault = 4,
}

impl NodeMode {
    /// Every mode.
    pub const ALL: [NodeMode; 5] = [
        Self::Idle,
        Self::Armed,
        Self::Running,
        Self::Stopped,
        Self::Fault,
    ];

    /// The mode with wire code `code`.
    pub fn from_code(code: u64) -> Option<Self> {
        Self::ALL.into_iter().find(|m| *m as u64 == code)
    }

    /// A short lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Armed => "armed",
            Self::Running => "running",
            Self::Stopped => "stopped",
            Self::Fault => "fault",
        }
    }
}

/// The mode command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModeCommand {
    /// Go idle (from any mode but a latched stop or fault).
    Idle,
    /// Arm: clear faults, start the watchdog, zero torque.
    Arm,
    /// Run this controller (from armed or running).
    Run(ControllerId),
    /// Stop now: zero torque, latched until re-armed.
    Stop,
}

/// Which file a transfer carries: one of the NCTC's nets, or the controller file. The code
/// is the wire value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ModelRole {
    /// The inverse-dynamics net `n_u`.
    InverseDynamics = 0,
    /// The computed-reference net `n_CR`.
    ComputedReference = 1,
    /// The controller file: the law, its gains and limits, the CRCs of its nets.
    Controller = 2,
    /// The identified plant model a controller's delay predictor runs (`Mlp<5, 40, 2>`).
    PlantModel = 3,
}

impl ModelRole {
    /// Every role.
    pub const ALL: [ModelRole; 4] = [
        Self::InverseDynamics,
        Self::ComputedReference,
        Self::Controller,
        Self::PlantModel,
    ];
    /// Number of roles.
    pub const COUNT: usize = 4;
    /// The roles of the NCTC's nets.
    pub const NETS: [ModelRole; 2] = [Self::InverseDynamics, Self::ComputedReference];

    /// The role with wire code `code`.
    pub fn from_code(code: u64) -> Option<Self> {
        Self::ALL.into_iter().find(|r| *r as u64 == code)
    }

    /// Bit of this role in a role mask.
    pub const fn bit(self) -> u8 {
        1 << (self as u8)
    }

    /// A short name.
    pub const fn name(self) -> &'static str {
        match self {
            Self::InverseDynamics => "n_u",
            Self::ComputedReference => "n_cr",
            Self::Controller => "controller",
            Self::PlantModel => "model",
        }
    }
}

/// Measured pendulum state, as it travels on the bus. NaN means "not available".
///
/// Both angles travel wrapped to `(−π, π]`, so an arm that has turned any number of times
/// still fits the frame; the node counts the turns (`neurocan_firmware::node::sensor`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorState {
    /// Arm angle α (rad), wrapped to (−π, π].
    pub alpha: f32,
    /// Pendulum angle β (rad, zero upright), wrapped to (−π, π].
    pub beta: f32,
    /// Arm rate (rad/s), ±81.9.
    pub alpha_rate: f32,
    /// Pendulum rate (rad/s), ±81.9.
    pub beta_rate: f32,
    /// Sequence number; the actuator frame echoes it.
    pub seq: u8,
}

impl SensorState {
    /// The sensor frame a plant in state `x = [α, β, α̇, β̇]` (f64) sends: both angles
    /// wrapped to (−π, π], a rate outside its signal's range sent as "not available" (NaN).
    /// Returns the frame and whether a value was out of range. The plant node and the
    /// closed-loop twin both call this, so they send the same bits.
    pub fn from_plant_state(x: &[f64; 4], seq: u8) -> (Self, bool) {
        let mut clipped = false;
        let mut fit = |v: f64, signal: usize| {
            let limit = signal::SENSOR_STATE
                .signals
                .get(signal)
                .map_or(0.0, |s| s.factor * s.raw_max() as f64);
            if v.is_finite() && v.abs() <= limit {
                v as f32
            } else {
                clipped = true;
                f32::NAN
            }
        };
        let tau = 2.0 * core::f64::consts::PI;
        let state = Self {
            alpha: fit(libm::remainder(x[0], tau), 0),
            beta: fit(libm::remainder(x[1], tau), 1),
            alpha_rate: fit(x[2], 2),
            beta_rate: fit(x[3], 3),
            seq,
        };
        (state, clipped)
    }
}

/// Flags of an actuator frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ActuatorFlags {
    /// The torque was clipped.
    pub saturated: bool,
    /// A network input left its training envelope.
    pub envelope_violation: bool,
    /// A safe fallback law produced the torque.
    pub fallback: bool,
    /// A sensor value was not available or not finite: zero torque.
    pub non_finite_input: bool,
    /// The watchdog tripped: zero torque.
    pub watchdog: bool,
    /// The node is in a fault or stop state: zero torque.
    pub fault: bool,
    /// An excitation sample was added to the controller's output in this step: the torque
    /// is `sat(u_ctrl + e_k)`.
    pub excited: bool,
}

/// The torque command.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorCommand {
    /// Torque on the arm (N·m, or V for a voltage-driven plant): the input the node applies,
    /// its `f32` bit for bit (an IEEE-754 signal): the controller's output, plus the
    /// excitation sample when [`ActuatorFlags::excited`].
    pub torque: f32,
    /// The sequence number of the sensor frame this answers.
    pub seq: u8,
    /// What happened in the step.
    pub flags: ActuatorFlags,
    /// The controller that ran.
    pub controller: ControllerId,
    /// The node's mode.
    pub mode: NodeMode,
}

/// The pendulum reference.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReferenceSetpoint {
    /// Desired β (rad).
    pub beta: f32,
    /// Desired β̇ (rad/s).
    pub beta_rate: f32,
    /// Desired β̈ (rad/s²).
    pub beta_accel: f32,
}

/// A model transfer command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransferControl {
    /// Start receiving a model file of `length` bytes whose CRC field is `file_crc`.
    Begin {
        /// Which net.
        role: ModelRole,
        /// File length in bytes.
        length: u16,
        /// The CRC-32 stored at the end of the file.
        file_crc: u32,
    },
    /// Make every staged model active, atomically.
    Commit,
    /// Drop the transfer in progress and every staged model.
    Abort,
}

/// The step a transfer status answers. The code is the wire value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransferOp {
    /// A begin command.
    Begin = 1,
    /// A commit command.
    Commit = 2,
    /// An abort command.
    Abort = 3,
    /// The end (or failure) of the ISO-TP data.
    Data = 4,
}

impl TransferOp {
    fn from_code(code: u64) -> Option<Self> {
        [Self::Begin, Self::Commit, Self::Abort, Self::Data]
            .into_iter()
            .find(|o| *o as u64 == code)
    }
}

/// The outcome of a transfer step: `Ok` or the reason the node refused it. The code is the
/// wire value the host shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum TransferResult {
    /// Accepted.
    Ok = 0,
    /// Data or commit without a begun transfer or staged model.
    NoTransfer = 1,
    /// The declared length exceeds the node's buffer.
    TooLong = 2,
    /// The ISO-TP length differs from the one the begin command declared.
    LengthMismatch = 3,
    /// An ISO-TP consecutive frame arrived out of sequence.
    Sequence = 4,
    /// The ISO-TP data stopped arriving.
    Timeout = 5,
    /// The file is shorter than its header says.
    Truncated = 6,
    /// Not a NeuroCAN model file (magic, version or length field).
    BadHeader = 7,
    /// The file's CRC does not match its contents.
    BadCrc = 8,
    /// The file CRC differs from the one the begin command declared.
    CrcMismatch = 9,
    /// The body does not parse, or a value in it is invalid.
    Malformed = 10,
    /// The model has another kind, size or activation than the node runs.
    WrongShape = 11,
    /// The transfer was aborted (by the host or by a new begin).
    Aborted = 12,
    /// An ISO-TP frame that is not valid here (bad PCI, flow control to the node).
    Protocol = 13,
    /// Commit refused: the controller names a net CRC that is neither staged nor active.
    NetMismatch = 14,
    /// Commit refused: it would change the law of the controller that is running.
    Busy = 15,
    /// The file's kind does not fit the role (a net sent as the controller, or the reverse).
    WrongRole = 16,
    /// The controller file's configuration is refused (a gain, limit or law rule).
    BadController = 17,
}

impl TransferResult {
    /// Every result.
    pub const ALL: [TransferResult; 18] = [
        Self::Ok,
        Self::NoTransfer,
        Self::TooLong,
        Self::LengthMismatch,
        Self::Sequence,
        Self::Timeout,
        Self::Truncated,
        Self::BadHeader,
        Self::BadCrc,
        Self::CrcMismatch,
        Self::Malformed,
        Self::WrongShape,
        Self::Aborted,
        Self::Protocol,
        Self::NetMismatch,
        Self::Busy,
        Self::WrongRole,
        Self::BadController,
    ];

    /// The result with wire code `code`.
    pub fn from_code(code: u64) -> Option<Self> {
        Self::ALL.into_iter().find(|r| *r as u64 == code)
    }

    /// What the code means, for the host to show.
    pub const fn describe(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::NoTransfer => "no transfer in progress or nothing staged",
            Self::TooLong => "declared length exceeds the node's buffer",
            Self::LengthMismatch => "received length differs from the declared length",
            Self::Sequence => "ISO-TP consecutive frame out of sequence",
            Self::Timeout => "ISO-TP data stopped arriving (timeout)",
            Self::Truncated => "model file truncated",
            Self::BadHeader => "not a NeuroCAN model file (magic, version or length)",
            Self::BadCrc => "model file CRC does not match its contents",
            Self::CrcMismatch => "model file CRC differs from the one announced",
            Self::Malformed => "model file body malformed or holds invalid values",
            Self::WrongShape => "model kind, size or activation is not what the node runs",
            Self::Aborted => "transfer aborted",
            Self::Protocol => "invalid ISO-TP frame",
            Self::NetMismatch => "the controller names a net CRC that is neither staged nor active",
            Self::Busy => "commit would change the law of the running controller",
            Self::WrongRole => "the file's kind does not fit the role it was sent as",
            Self::BadController => "the controller's configuration is refused",
        }
    }
}

impl fmt::Display for TransferResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (code {})", self.describe(), *self as u8)
    }
}

/// The node's answer to a transfer step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TransferStatus {
    /// The step answered.
    pub op: TransferOp,
    /// The role concerned (0 for commit and abort).
    pub role: u8,
    /// The outcome.
    pub result: TransferResult,
    /// Extra detail for an error (e.g. the ISO-TP sequence number expected).
    pub detail: u8,
    /// Bytes received in the transfer.
    pub received: u16,
    /// Roles with a staged model (bit mask of [`ModelRole::bit`]).
    pub staged_roles: u8,
    /// Roles with an active model (bit mask).
    pub active_roles: u8,
}

/// Fault flags of the status frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultFlags(pub u8);

impl FaultFlags {
    /// The sensor watchdog tripped.
    pub const WATCHDOG: u8 = 1 << 0;
    /// The CAN controller went bus-off.
    pub const BUS_OFF: u8 = 1 << 1;
    /// The CAN controller is error-passive.
    pub const ERROR_PASSIVE: u8 = 1 << 2;
    /// A sensor input was not available or not finite.
    pub const NON_FINITE: u8 = 1 << 3;
    /// A run command asked for a law the node cannot run: NCTC without nets, or a law other
    /// than that of the committed controller file.
    pub const CONTROLLER_UNAVAILABLE: u8 = 1 << 4;
    /// A control step started late (loop overrun).
    pub const OVERRUN: u8 = 1 << 5;
    /// A frame could not be sent (transmit queue full or error).
    pub const TX_FAILED: u8 = 1 << 6;

    /// Whether `bit` is set.
    pub const fn has(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
}

/// Status telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Status {
    /// The mode.
    pub mode: NodeMode,
    /// The selected controller.
    pub controller: ControllerId,
    /// Fault flags (latched until re-armed).
    pub faults: FaultFlags,
    /// Control steps that started later than one period after the previous (saturating).
    pub overruns: u16,
    /// Steps with a network input outside its training envelope (saturating).
    pub envelope_violations: u16,
    /// Watchdog trips since start (saturating).
    pub watchdog_trips: u8,
    /// Status frame counter.
    pub seq: u8,
}

/// Error counters (saturating).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames with an id no NeuroCAN message has.
    pub unknown_ids: u16,
    /// Frames for this node with a wrong DLC or an invalid field.
    pub bad_frames: u16,
    /// Sensor frames with a value not available or a non-finite controller output.
    pub non_finite_inputs: u16,
    /// Receive or transmit errors from the CAN controller.
    pub bus_errors: u16,
}

/// The active model of one role.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ModelInfo {
    /// The role.
    pub role: ModelRole,
    /// The active model's file CRC, if one is active.
    pub active_crc: Option<u32>,
    /// Whether a model is staged for this role.
    pub staged: bool,
    /// Which of the two slots is active (0 or 1).
    pub active_slot: u8,
    /// For [`ModelRole::Controller`]: the law of the active controller file (`None` for a
    /// net, and for a node that runs its factory defaults).
    pub law: Option<ControllerId>,
}

/// Heartbeat.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Heartbeat {
    /// Wrapping counter.
    pub counter: u8,
    /// The node's mode.
    pub mode: NodeMode,
    /// Seconds since start (saturating).
    pub uptime_s: u16,
}

/// The excitation command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ExcitationCommand {
    /// Start this excitation (from the next control step, while running; a running one is
    /// replaced and restarts at sample 0).
    Start(ExcitationSpec),
    /// Stop the excitation.
    Stop,
}

/// The excitation's state, as the node reports it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExcitationStatus {
    /// What it is doing (or why it ended).
    pub state: ExcitationState,
    /// The kind of the last excitation started (`None`: none yet).
    pub kind: Option<ExcitationKind>,
    /// Its seed.
    pub seed: u16,
    /// Samples added so far: the index of the next sample while running.
    pub samples: u32,
}

/// Bytes of one ISO-TP frame (classic CAN, up to 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IsoTpBytes {
    /// Data length.
    pub len: u8,
    /// The bytes (only the first `len` count).
    pub data: [u8; 8],
}

impl IsoTpBytes {
    /// The frame's bytes.
    pub fn as_slice(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

/// Any NeuroCAN message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    /// See [`ModeCommand`].
    Mode(ModeCommand),
    /// See [`SensorState`].
    Sensor(SensorState),
    /// See [`ActuatorCommand`].
    Actuator(ActuatorCommand),
    /// See [`ReferenceSetpoint`].
    Reference(ReferenceSetpoint),
    /// See [`TransferControl`].
    TransferControl(TransferControl),
    /// See [`TransferStatus`].
    TransferStatus(TransferStatus),
    /// See [`Status`].
    Status(Status),
    /// See [`Counters`].
    Counters(Counters),
    /// See [`ModelInfo`].
    ModelInfo(ModelInfo),
    /// See [`Heartbeat`].
    Heartbeat(Heartbeat),
    /// An ISO-TP frame of the model transfer, host to node.
    IsoTpData(IsoTpBytes),
    /// An ISO-TP flow control frame, node to host.
    IsoTpFlow(IsoTpBytes),
    /// See [`ExcitationCommand`].
    Excitation(ExcitationCommand),
    /// See [`ExcitationStatus`].
    ExcitationStatus(ExcitationStatus),
}

struct Packer {
    spec: &'static MessageSpec,
    data: [u8; 8],
}

impl Packer {
    #[inline(always)]
    fn new(kind: MessageKind) -> Self {
        Self {
            spec: kind.spec(),
            data: [0; 8],
        }
    }

    #[inline(always)]
    fn signal(&self, index: usize) -> Result<&'static SignalSpec, EncodeError> {
        self.spec
            .signals
            .get(index)
            .ok_or(EncodeError::FrameRejected)
    }

    #[inline(always)]
    fn raw(&mut self, index: usize, raw: i64) -> Result<(), EncodeError> {
        let s = self.signal(index)?;
        if raw < s.raw_min() || raw > s.raw_max() {
            return Err(EncodeError::OutOfRange { signal: s.name });
        }
        signal::insert(&mut self.data, s.start, s.len, raw as u64);
        Ok(())
    }

    #[inline(always)]
    fn uint(&mut self, index: usize, value: u64) -> Result<(), EncodeError> {
        self.raw(index, value.min(i64::MAX as u64) as i64)
    }

    #[inline(always)]
    fn flag(&mut self, index: usize, value: bool) -> Result<(), EncodeError> {
        self.raw(index, i64::from(value))
    }

    /// A physical value; with `not_available`, NaN is sent as the most negative raw value and
    /// that raw value is not used for numbers. Scaled signals are at most 24 bits wide, so
    /// every raw value is exact in `f32` and the scaling is done in `f32` alone.
    #[inline(always)]
    fn float(&mut self, index: usize, value: f32, not_available: bool) -> Result<(), EncodeError> {
        let s = self.signal(index)?;
        if value.is_nan() && not_available {
            return self.raw(index, s.raw_min());
        }
        if !value.is_finite() {
            return Err(EncodeError::NonFinite { signal: s.name });
        }
        if s.ieee {
            signal::insert(&mut self.data, s.start, s.len, u64::from(value.to_bits()));
            return Ok(());
        }
        let raw = libm::roundf((value - s.offset_f32) / s.factor_f32);
        let low = s.raw_min() as i32 + i32::from(not_available);
        if !(raw >= low as f32 && raw <= s.raw_max() as i32 as f32) {
            return Err(EncodeError::OutOfRange { signal: s.name });
        }
        self.raw(index, i64::from(raw as i32))
    }

    #[inline(always)]
    fn finish<F: Frame>(self, node: NodeId) -> Result<F, EncodeError> {
        let len = usize::from(self.spec.dlc);
        let data = self.data.get(..len).ok_or(EncodeError::FrameRejected)?;
        F::new(self.spec.kind.id(node), data).ok_or(EncodeError::FrameRejected)
    }
}

struct Unpacker<'a> {
    spec: &'static MessageSpec,
    data: &'a [u8],
}

impl Unpacker<'_> {
    #[inline(always)]
    fn signal(&self, index: usize) -> Option<&'static SignalSpec> {
        self.spec.signals.get(index)
    }

    #[inline(always)]
    fn raw(&self, index: usize) -> i64 {
        self.signal(index).map_or(0, |s| {
            signal::extract_signed(self.data, s.start, s.len, s.signed)
        })
    }

    #[inline(always)]
    fn uint(&self, index: usize) -> u64 {
        self.raw(index).max(0) as u64
    }

    #[inline(always)]
    fn flag(&self, index: usize) -> bool {
        self.raw(index) != 0
    }

    #[inline(always)]
    fn float(&self, index: usize, not_available: bool) -> f32 {
        let Some(s) = self.signal(index) else {
            return f32::NAN;
        };
        if s.ieee {
            return f32::from_bits(signal::extract(self.data, s.start, s.len) as u32);
        }
        let raw = self.raw(index);
        if not_available && raw == s.raw_min() {
            return f32::NAN;
        }
        // At most 24 bits (see `Packer::float`): exact as i32 and as f32.
        raw as i32 as f32 * s.factor_f32 + s.offset_f32
    }

    fn bad(&self, index: usize) -> DecodeError {
        DecodeError::BadValue {
            signal: self.signal(index).map_or("?", |s| s.name),
            raw: self.uint(index).min(u64::from(u32::MAX)) as u32,
        }
    }

    #[inline(always)]
    fn enumerated<T>(
        &self,
        index: usize,
        from: impl Fn(u64) -> Option<T>,
    ) -> Result<T, DecodeError> {
        from(self.uint(index)).ok_or_else(|| self.bad(index))
    }
}

impl Message {
    /// The kind of this message.
    pub fn kind(&self) -> MessageKind {
        match self {
            Self::Mode(_) => MessageKind::ModeCommand,
            Self::Sensor(_) => MessageKind::SensorState,
            Self::Actuator(_) => MessageKind::ActuatorCommand,
            Self::Reference(_) => MessageKind::Reference,
            Self::TransferControl(_) => MessageKind::TransferControl,
            Self::TransferStatus(_) => MessageKind::TransferStatus,
            Self::Status(_) => MessageKind::Status,
            Self::Counters(_) => MessageKind::Counters,
            Self::ModelInfo(_) => MessageKind::ModelInfo,
            Self::Heartbeat(_) => MessageKind::Heartbeat,
            Self::IsoTpData(_) => MessageKind::IsoTpData,
            Self::IsoTpFlow(_) => MessageKind::IsoTpFlow,
            Self::Excitation(_) => MessageKind::ExcitationCommand,
            Self::ExcitationStatus(_) => MessageKind::ExcitationStatus,
        }
    }

    /// Write this message as a frame to or from `node`.
    ///
    /// Each arm packs with its own message's table, known at compile time, so the compiler
    /// turns the table-driven packing into constant shifts and masks (the node's actuator
    /// frame costs a few dozen instructions on the Cortex-M4, not hundreds).
    pub fn encode<F: Frame>(&self, node: NodeId) -> Result<F, EncodeError> {
        let mut p;
        match *self {
            Self::Mode(cmd) => {
                p = Packer::new(MessageKind::ModeCommand);
                let (code, controller) = match cmd {
                    ModeCommand::Idle => (0, 0),
                    ModeCommand::Arm => (1, 0),
                    ModeCommand::Run(c) => (2, c as u64),
                    ModeCommand::Stop => (3, 0),
                };
                p.uint(0, code)?;
                p.uint(1, controller)?;
            }
            Self::Sensor(s) => {
                p = Packer::new(MessageKind::SensorState);
                p.float(0, s.alpha, true)?;
                p.float(1, s.beta, true)?;
                p.float(2, s.alpha_rate, true)?;
                p.float(3, s.beta_rate, true)?;
                p.uint(4, u64::from(s.seq))?;
            }
            Self::Actuator(a) => {
                p = Packer::new(MessageKind::ActuatorCommand);
                p.float(0, a.torque, false)?;
                p.uint(1, u64::from(a.seq))?;
                p.flag(2, a.flags.saturated)?;
                p.flag(3, a.flags.envelope_violation)?;
                p.flag(4, a.flags.fallback)?;
                p.flag(5, a.flags.non_finite_input)?;
                p.flag(6, a.flags.watchdog)?;
                p.flag(7, a.flags.fault)?;
                p.flag(8, a.flags.excited)?;
                p.uint(9, a.controller as u64)?;
                p.uint(10, a.mode as u64)?;
            }
            Self::Reference(r) => {
                p = Packer::new(MessageKind::Reference);
                p.float(0, r.beta, false)?;
                p.float(1, r.beta_rate, false)?;
                p.float(2, r.beta_accel, false)?;
            }
            Self::TransferControl(t) => {
                p = Packer::new(MessageKind::TransferControl);
                match t {
                    TransferControl::Begin {
                        role,
                        length,
                        file_crc,
                    } => {
                        p.uint(0, 1)?;
                        p.uint(1, role as u64)?;
                        p.uint(2, u64::from(length))?;
                        p.uint(3, u64::from(file_crc))?;
                    }
                    TransferControl::Commit => p.uint(0, 2)?,
                    TransferControl::Abort => p.uint(0, 3)?,
                }
            }
            Self::TransferStatus(t) => {
                p = Packer::new(MessageKind::TransferStatus);
                p.uint(0, t.op as u64)?;
                p.uint(1, u64::from(t.role))?;
                p.uint(2, t.result as u64)?;
                p.uint(3, u64::from(t.detail))?;
                p.uint(4, u64::from(t.received))?;
                p.uint(5, u64::from(t.staged_roles))?;
                p.uint(6, u64::from(t.active_roles))?;
            }
            Self::Status(s) => {
                p = Packer::new(MessageKind::Status);
                p.uint(0, s.mode as u64)?;
                p.uint(1, s.controller as u64)?;
                p.uint(2, u64::from(s.faults.0))?;
                p.uint(3, u64::from(s.overruns))?;
                p.uint(4, u64::from(s.envelope_violations))?;
                p.uint(5, u64::from(s.watchdog_trips))?;
                p.uint(6, u64::from(s.seq))?;
            }
            Self::Counters(c) => {
                p = Packer::new(MessageKind::Counters);
                p.uint(0, u64::from(c.unknown_ids))?;
                p.uint(1, u64::from(c.bad_frames))?;
                p.uint(2, u64::from(c.non_finite_inputs))?;
                p.uint(3, u64::from(c.bus_errors))?;
            }
            Self::ModelInfo(m) => {
                p = Packer::new(MessageKind::ModelInfo);
                p.uint(0, m.role as u64)?;
                p.flag(1, m.active_crc.is_some())?;
                p.flag(2, m.staged)?;
                p.uint(3, u64::from(m.active_crc.unwrap_or(0)))?;
                p.uint(4, u64::from(m.active_slot))?;
                p.flag(5, m.law.is_some())?;
                p.uint(6, m.law.map_or(0, |l| l as u64))?;
            }
            Self::Heartbeat(h) => {
                p = Packer::new(MessageKind::Heartbeat);
                p.uint(0, u64::from(h.counter))?;
                p.uint(1, h.mode as u64)?;
                p.uint(2, u64::from(h.uptime_s))?;
            }
            Self::Excitation(command) => {
                p = Packer::new(MessageKind::ExcitationCommand);
                if let ExcitationCommand::Start(spec) = command {
                    spec.validate()
                        .map_err(|e| EncodeError::OutOfRange { signal: e.signal() })?;
                    let (low, high) = spec.signal.band();
                    p.uint(0, spec.signal.kind() as u64)?;
                    p.uint(1, u64::from(spec.seed))?;
                    p.float(2, spec.amplitude, false)?;
                    p.uint(3, u64::from(low))?;
                    p.uint(4, u64::from(high))?;
                    p.uint(5, u64::from(spec.periods))?;
                }
            }
            Self::ExcitationStatus(s) => {
                p = Packer::new(MessageKind::ExcitationStatus);
                p.uint(0, s.state as u64)?;
                p.uint(1, s.kind.map_or(0, |k| k as u64))?;
                p.uint(2, u64::from(s.seed))?;
                p.uint(3, u64::from(s.samples))?;
            }
            Self::IsoTpData(b) | Self::IsoTpFlow(b) => {
                let id = self.kind().id(node);
                return F::new(id, b.as_slice()).ok_or(EncodeError::FrameRejected);
            }
        }
        p.finish(node)
    }

    /// Read a frame. See the module contract.
    pub fn decode_frame<F: Frame>(frame: &F) -> Result<(NodeId, Message), DecodeError> {
        if frame.is_remote_frame() {
            return Err(DecodeError::RemoteFrame);
        }
        Self::decode(frame.id(), frame.data())
    }

    /// Read an identifier and data bytes. See the module contract.
    pub fn decode(id: Id, data: &[u8]) -> Result<(NodeId, Message), DecodeError> {
        let Id::Standard(id) = id else {
            return Err(DecodeError::ExtendedId);
        };
        let (kind, node) = split_id(id)?;
        let spec = kind.spec();
        let found = data.len().min(255) as u8;
        let iso_tp = matches!(kind, MessageKind::IsoTpData | MessageKind::IsoTpFlow);
        let length_ok = if iso_tp {
            (1..=8).contains(&found)
        } else {
            found == spec.dlc
        };
        if !length_ok {
            return Err(DecodeError::WrongDlc {
                kind,
                expected: spec.dlc,
                found,
            });
        }
        // Each arm reads with its own message's table (known there at compile time, see
        // `encode`).
        let unpacker = |kind: MessageKind| Unpacker {
            spec: kind.spec(),
            data,
        };
        let message = match kind {
            MessageKind::ModeCommand => {
                let u = unpacker(MessageKind::ModeCommand);
                Self::Mode(match u.uint(0) {
                    0 => ModeCommand::Idle,
                    1 => ModeCommand::Arm,
                    2 => ModeCommand::Run(u.enumerated(1, ControllerId::from_code)?),
                    3 => ModeCommand::Stop,
                    _ => return Err(u.bad(0)),
                })
            }
            MessageKind::SensorState => {
                let u = unpacker(MessageKind::SensorState);
                Self::Sensor(SensorState {
                    alpha: u.float(0, true),
                    beta: u.float(1, true),
                    alpha_rate: u.float(2, true),
                    beta_rate: u.float(3, true),
                    seq: u.uint(4) as u8,
                })
            }
            MessageKind::ActuatorCommand => {
                let u = unpacker(MessageKind::ActuatorCommand);
                let torque = u.float(0, false);
                // The encoder writes finite torques only; a NaN or infinite bit pattern is
                // not a command (decode refuses what encode refuses: one value, one frame).
                if !torque.is_finite() {
                    return Err(DecodeError::BadValue {
                        signal: "Torque",
                        raw: torque.to_bits(),
                    });
                }
                Self::Actuator(ActuatorCommand {
                    torque,
                    seq: u.uint(1) as u8,
                    flags: ActuatorFlags {
                        saturated: u.flag(2),
                        envelope_violation: u.flag(3),
                        fallback: u.flag(4),
                        non_finite_input: u.flag(5),
                        watchdog: u.flag(6),
                        fault: u.flag(7),
                        excited: u.flag(8),
                    },
                    controller: u.enumerated(9, ControllerId::from_code)?,
                    mode: u.enumerated(10, NodeMode::from_code)?,
                })
            }
            MessageKind::Reference => {
                let u = unpacker(MessageKind::Reference);
                Self::Reference(ReferenceSetpoint {
                    beta: u.float(0, false),
                    beta_rate: u.float(1, false),
                    beta_accel: u.float(2, false),
                })
            }
            MessageKind::TransferControl => {
                let u = unpacker(MessageKind::TransferControl);
                Self::TransferControl(match u.uint(0) {
                    1 => TransferControl::Begin {
                        role: u.enumerated(1, ModelRole::from_code)?,
                        length: u.uint(2) as u16,
                        file_crc: u.uint(3) as u32,
                    },
                    2 => TransferControl::Commit,
                    3 => TransferControl::Abort,
                    _ => return Err(u.bad(0)),
                })
            }
            MessageKind::TransferStatus => {
                let u = unpacker(MessageKind::TransferStatus);
                Self::TransferStatus(TransferStatus {
                    op: u.enumerated(0, TransferOp::from_code)?,
                    role: u.uint(1) as u8,
                    result: u.enumerated(2, TransferResult::from_code)?,
                    detail: u.uint(3) as u8,
                    received: u.uint(4) as u16,
                    staged_roles: u.uint(5) as u8,
                    active_roles: u.uint(6) as u8,
                })
            }
            MessageKind::Status => {
                let u = unpacker(MessageKind::Status);
                Self::Status(Status {
                    mode: u.enumerated(0, NodeMode::from_code)?,
                    controller: u.enumerated(1, ControllerId::from_code)?,
                    faults: FaultFlags(u.uint(2) as u8),
                    overruns: u.uint(3) as u16,
                    envelope_violations: u.uint(4) as u16,
                    watchdog_trips: u.uint(5) as u8,
                    seq: u.uint(6) as u8,
                })
            }
            MessageKind::Counters => {
                let u = unpacker(MessageKind::Counters);
                Self::Counters(Counters {
                    unknown_ids: u.uint(0) as u16,
                    bad_frames: u.uint(1) as u16,
                    non_finite_inputs: u.uint(2) as u16,
                    bus_errors: u.uint(3) as u16,
                })
            }
            MessageKind::ModelInfo => {
                let u = unpacker(MessageKind::ModelInfo);
                Self::ModelInfo(ModelInfo {
                    role: u.enumerated(0, ModelRole::from_code)?,
                    active_crc: u.flag(1).then(|| u.uint(3) as u32),
                    staged: u.flag(2),
                    active_slot: u.uint(4) as u8,
                    law: if u.flag(5) {
                        Some(u.enumerated(6, ControllerId::from_code)?)
                    } else {
                        None
                    },
                })
            }
            MessageKind::Heartbeat => {
                let u = unpacker(MessageKind::Heartbeat);
                Self::Heartbeat(Heartbeat {
                    counter: u.uint(0) as u8,
                    mode: u.enumerated(1, NodeMode::from_code)?,
                    uptime_s: u.uint(2) as u16,
                })
            }
            MessageKind::ExcitationCommand => {
                let u = unpacker(MessageKind::ExcitationCommand);
                if u.uint(0) == 0 {
                    Self::Excitation(ExcitationCommand::Stop)
                } else {
                    let kind = u.enumerated(0, ExcitationKind::from_code)?;
                    let (low, high) = (u.uint(3) as u8, u.uint(4) as u8);
                    // A PRBS has one hold, which the frame carries twice (see `encode`).
                    if kind == ExcitationKind::Prbs && high != low {
                        return Err(u.bad(4));
                    }
                    let spec = ExcitationSpec {
                        signal: ExcitationSignal::from_band(kind, low, high),
                        amplitude: u.float(2, false),
                        seed: u.uint(1) as u16,
                        periods: u.uint(5) as u16,
                    };
                    if let Err(e) = spec.validate() {
                        let index = u
                            .spec
                            .signals
                            .iter()
                            .position(|s| s.name == e.signal())
                            .unwrap_or(0);
                        return Err(u.bad(index));
                    }
                    Self::Excitation(ExcitationCommand::Start(spec))
                }
            }
            MessageKind::ExcitationStatus => {
                let u = unpacker(MessageKind::ExcitationStatus);
                let kind = match u.uint(1) {
                    0 => None,
                    _ => Some(u.enumerated(1, ExcitationKind::from_code)?),
                };
                Self::ExcitationStatus(ExcitationStatus {
                    state: u.enumerated(0, ExcitationState::from_code)?,
                    kind,
                    seed: u.uint(2) as u16,
                    samples: u.uint(3) as u32,
                })
            }
            MessageKind::IsoTpData | MessageKind::IsoTpFlow => {
                let mut bytes = IsoTpBytes {
                    len: found,
                    data: [0; 8],
                };
                for (dst, src) in bytes.data.iter_mut().zip(data) {
                    *dst = *src;
                }
                if kind == MessageKind::IsoTpData {
                    Self::IsoTpData(bytes)
                } else {
                    Self::IsoTpFlow(bytes)
                }
            }
        };
        Ok((node, message))
    }
}

/// A plain classic CAN frame implementing [`embedded_can::Frame`]: what the in-process bus
/// and the tests carry. Copy, no heap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawFrame {
    id: Id,
    remote: bool,
    len: u8,
    data: [u8; 8],
}

impl RawFrame {
    /// The data bytes, mutable (fault injection corrupts them).
    pub fn data_mut(&mut self) -> &mut [u8] {
        let len = usize::from(self.len);
        self.data.get_mut(..len).unwrap_or(&mut [])
    }

    /// Copy any frame into a `RawFrame`.
    pub fn from_frame<F: Frame>(frame: &F) -> Self {
        let mut data = [0u8; 8];
        for (dst, src) in data.iter_mut().zip(frame.data()) {
            *dst = *src;
        }
        Self {
            id: frame.id(),
            remote: frame.is_remote_frame(),
            len: frame.dlc().min(8) as u8,
            data,
        }
    }
}

impl Frame for RawFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut bytes = [0u8; 8];
        for (dst, src) in bytes.iter_mut().zip(data) {
            *dst = *src;
        }
        Some(Self {
            id: id.into(),
            remote: false,
            len: data.len() as u8,
            data: bytes,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        Some(Self {
            id: id.into(),
            remote: true,
            len: dlc as u8,
            data: [0; 8],
        })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            return &[];
        }
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

#[cfg(test)]
mod tests;
