//! The signal tables: where every signal of every message sits in the frame, and its scaling.
//!
//! One table, [`MESSAGES`], is the single source the Rust codecs read their layout from; the
//! DBC file `shared/neurocan.dbc` describes the same signals for people and tools, and a
//! system test checks the two agree signal by signal. All signals are Intel (little-endian)
//! bit fields: bit `start` of the frame is bit `start % 8` of byte `start / 8`, and the
//! value grows towards higher bits, exactly as DBC's `@1` byte order.
//!
//! Rule the codecs rely on: [`insert`] and [`extract`] never panic, whatever the start and
//! length (bits outside the 8 data bytes are ignored on write and read as zero).

use super::MessageKind;

/// One signal: its place in the frame and how raw integers map to physical values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalSpec {
    /// The name used in the DBC file and in error messages.
    pub name: &'static str,
    /// First (least significant) bit in the frame.
    pub start: u8,
    /// Width in bits (1..=64).
    pub len: u8,
    /// Whether the raw value is two's complement.
    pub signed: bool,
    /// Whether the raw value is an IEEE-754 `f32` (32 bits; DBC `SIG_VALTYPE_ … : 1`).
    pub ieee: bool,
    /// Physical value = raw × factor + offset, as the DBC states it.
    pub factor: f64,
    /// Physical value = raw × factor + offset, as the DBC states it.
    pub offset: f64,
    /// [`Self::factor`] rounded to `f32` at compile time: the codecs scale in `f32` only, so
    /// the target does no double-precision (soft-float) arithmetic.
    pub factor_f32: f32,
    /// [`Self::offset`] rounded to `f32` at compile time.
    pub offset_f32: f32,
    /// Unit shown by tools.
    pub unit: &'static str,
}

impl SignalSpec {
    /// Smallest raw value the field holds.
    #[inline(always)]
    pub const fn raw_min(&self) -> i64 {
        if self.signed {
            -(1i64 << (self.len - 1))
        } else {
            0
        }
    }

    /// Largest raw value the field holds.
    #[inline(always)]
    pub const fn raw_max(&self) -> i64 {
        if self.signed {
            (1i64 << (self.len - 1)) - 1
        } else if self.len >= 63 {
            i64::MAX
        } else {
            (1i64 << self.len) - 1
        }
    }
}

/// One message: its kind, fixed data length and signals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MessageSpec {
    /// Which message.
    pub kind: MessageKind,
    /// The name used in the DBC file.
    pub name: &'static str,
    /// The data length every frame of this message has.
    pub dlc: u8,
    /// Signals in frame order.
    pub signals: &'static [SignalSpec],
}

const fn unsigned(name: &'static str, start: u8, len: u8) -> SignalSpec {
    SignalSpec {
        name,
        start,
        len,
        signed: false,
        ieee: false,
        factor: 1.0,
        offset: 0.0,
        factor_f32: 1.0,
        offset_f32: 0.0,
        unit: "",
    }
}

const fn scaled(
    name: &'static str,
    start: u8,
    len: u8,
    factor: f64,
    unit: &'static str,
) -> SignalSpec {
    SignalSpec {
        name,
        start,
        len,
        signed: true,
        ieee: false,
        factor,
        offset: 0.0,
        factor_f32: factor as f32,
        offset_f32: 0.0,
        unit,
    }
}

const fn scaled_unsigned(
    name: &'static str,
    start: u8,
    len: u8,
    factor: f64,
    unit: &'static str,
) -> SignalSpec {
    SignalSpec {
        signed: false,
        ..scaled(name, start, len, factor, unit)
    }
}

const fn float32(name: &'static str, start: u8, unit: &'static str) -> SignalSpec {
    SignalSpec {
        name,
        start,
        len: 32,
        signed: true,
        ieee: true,
        factor: 1.0,
        offset: 0.0,
        factor_f32: 1.0,
        offset_f32: 0.0,
        unit,
    }
}

/// Mode command signal indices and layout.
pub const MODE_COMMAND: MessageSpec = MessageSpec {
    kind: MessageKind::ModeCommand,
    name: "ModeCommand",
    dlc: 2,
    signals: &[unsigned("Command", 0, 8), unsigned("Controller", 8, 8)],
};

/// Sensor state: four 14-bit angles and rates and a sequence number. The most negative raw
/// value of each angle or rate means "not available" and decodes as NaN. Both angles are
/// wrapped to (−π, π] by the sender (see [`super::SensorState`]).
pub const SENSOR_STATE: MessageSpec = MessageSpec {
    kind: MessageKind::SensorState,
    name: "SensorState",
    dlc: 8,
    signals: &[
        scaled("Alpha", 0, 14, 0.0005, "rad"),
        scaled("Beta", 14, 14, 0.0005, "rad"),
        scaled("AlphaRate", 28, 14, 0.01, "rad/s"),
        scaled("BetaRate", 42, 14, 0.01, "rad/s"),
        unsigned("Seq", 56, 8),
    ],
};

/// Actuator command: the torque as an IEEE-754 `f32` (the plant applies the very bits the node
/// computed: the controller's output, plus the excitation sample while one runs, saturated),
/// the sequence number of the sensor frame it answers, flags. Bit 47 and byte 7 (bits 56–63)
/// are free.
pub const ACTUATOR_COMMAND: MessageSpec = MessageSpec {
    kind: MessageKind::ActuatorCommand,
    name: "ActuatorCommand",
    dlc: 8,
    signals: &[
        float32("Torque", 0, "N.m"),
        unsigned("Seq", 32, 8),
        unsigned("Saturated", 40, 1),
        unsigned("EnvelopeViolation", 41, 1),
        unsigned("Fallback", 42, 1),
        unsigned("NonFiniteInput", 43, 1),
        unsigned("WatchdogTripped", 44, 1),
        unsigned("Fault", 45, 1),
        unsigned("Excited", 46, 1),
        unsigned("Controller", 48, 4),
        unsigned("Mode", 52, 4),
    ],
};

/// Reference: desired pendulum angle, rate and acceleration.
pub const REFERENCE: MessageSpec = MessageSpec {
    kind: MessageKind::Reference,
    name: "Reference",
    dlc: 6,
    signals: &[
        scaled("BetaRef", 0, 16, 0.0005, "rad"),
        scaled("BetaRateRef", 16, 16, 0.005, "rad/s"),
        scaled("BetaAccelRef", 32, 16, 0.05, "rad/s^2"),
    ],
};

/// Model transfer control: begin (with length and file CRC), commit, abort.
pub const TRANSFER_CONTROL: MessageSpec = MessageSpec {
    kind: MessageKind::TransferControl,
    name: "TransferControl",
    dlc: 8,
    signals: &[
        unsigned("Op", 0, 8),
        unsigned("Role", 8, 8),
        unsigned("Length", 16, 16),
        unsigned("FileCrc", 32, 32),
    ],
};

/// Model transfer status: the node's answer to every transfer step.
pub const TRANSFER_STATUS: MessageSpec = MessageSpec {
    kind: MessageKind::TransferStatus,
    name: "TransferStatus",
    dlc: 8,
    signals: &[
        unsigned("Op", 0, 8),
        unsigned("Role", 8, 8),
        unsigned("Result", 16, 8),
        unsigned("Detail", 24, 8),
        unsigned("Received", 32, 16),
        unsigned("StagedRoles", 48, 8),
        unsigned("ActiveRoles", 56, 8),
    ],
};

/// Status telemetry: mode, faults and counters of the control loop.
pub const STATUS: MessageSpec = MessageSpec {
    kind: MessageKind::Status,
    name: "Status",
    dlc: 8,
    signals: &[
        unsigned("Mode", 0, 4),
        unsigned("Controller", 4, 4),
        unsigned("Faults", 8, 8),
        unsigned("Overruns", 16, 16),
        unsigned("EnvelopeViolations", 32, 16),
        unsigned("WatchdogTrips", 48, 8),
        unsigned("Seq", 56, 8),
    ],
};

/// Error counters: frames the node rejected and bus errors it saw.
pub const COUNTERS: MessageSpec = MessageSpec {
    kind: MessageKind::Counters,
    name: "Counters",
    dlc: 8,
    signals: &[
        unsigned("UnknownIds", 0, 16),
        unsigned("BadFrames", 16, 16),
        unsigned("NonFiniteInputs", 32, 16),
        unsigned("BusErrors", 48, 16),
    ],
};

/// Model info: for one role, whether a model is active and its file CRC-32; for the
/// controller role, the law of the active controller file.
pub const MODEL_INFO: MessageSpec = MessageSpec {
    kind: MessageKind::ModelInfo,
    name: "ModelInfo",
    dlc: 6,
    signals: &[
        unsigned("Role", 0, 4),
        unsigned("ActivePresent", 4, 1),
        unsigned("StagedPresent", 5, 1),
        unsigned("ActiveCrc", 8, 32),
        unsigned("ActiveSlot", 40, 1),
        unsigned("LawPresent", 41, 1),
        unsigned("Law", 44, 4),
    ],
};

/// Heartbeat: a counter, the mode and the uptime.
pub const HEARTBEAT: MessageSpec = MessageSpec {
    kind: MessageKind::Heartbeat,
    name: "Heartbeat",
    dlc: 4,
    signals: &[
        unsigned("Counter", 0, 8),
        unsigned("Mode", 8, 8),
        unsigned("UptimeS", 16, 16),
    ],
};

/// The layout both ISO-TP directions share: the PCI nibbles, then up to seven payload bytes.
const ISOTP_SIGNALS: &[SignalSpec] = &[
    unsigned("PciInfo", 0, 4),
    unsigned("PciType", 4, 4),
    unsigned("Payload", 8, 56),
];

/// ISO-TP data, host to node: protocol control information and up to seven payload bytes.
pub const ISOTP_DATA: MessageSpec = MessageSpec {
    kind: MessageKind::IsoTpData,
    name: "IsoTpData",
    dlc: 8,
    signals: ISOTP_SIGNALS,
};

/// ISO-TP flow control, node to host.
pub const ISOTP_FLOW: MessageSpec = MessageSpec {
    kind: MessageKind::IsoTpFlow,
    name: "IsoTpFlow",
    dlc: 8,
    signals: ISOTP_SIGNALS,
};

/// Excitation command, host to node: kind (0 stop), seed, amplitude (plant input unit, 0.0005
/// steps), band (holds or harmonics, see `crate::excitation::ExcitationSignal::band`) and
/// duration in control periods (0: until stopped).
pub const EXCITATION_COMMAND: MessageSpec = MessageSpec {
    kind: MessageKind::ExcitationCommand,
    name: "ExcitationCommand",
    dlc: 8,
    signals: &[
        unsigned("Kind", 0, 4),
        unsigned("Seed", 4, 12),
        scaled_unsigned("Amplitude", 16, 16, 0.0005, "N.m"),
        unsigned("BandLow", 32, 8),
        unsigned("BandHigh", 40, 8),
        unsigned("Periods", 48, 16),
    ],
};

/// Excitation status, node to host: state, kind and seed of the last excitation, samples
/// added so far. Bits 20–31 are free.
pub const EXCITATION_STATUS: MessageSpec = MessageSpec {
    kind: MessageKind::ExcitationStatus,
    name: "ExcitationStatus",
    dlc: 8,
    signals: &[
        unsigned("State", 0, 4),
        unsigned("Kind", 4, 4),
        unsigned("Seed", 8, 12),
        unsigned("Samples", 32, 32),
    ],
};

/// Every message of the protocol, in id order.
pub const MESSAGES: [MessageSpec; 14] = [
    MODE_COMMAND,
    SENSOR_STATE,
    ACTUATOR_COMMAND,
    REFERENCE,
    TRANSFER_CONTROL,
    TRANSFER_STATUS,
    STATUS,
    COUNTERS,
    MODEL_INFO,
    HEARTBEAT,
    ISOTP_DATA,
    ISOTP_FLOW,
    EXCITATION_COMMAND,
    EXCITATION_STATUS,
];

/// The spec of `kind`.
#[inline(always)]
pub fn spec(kind: MessageKind) -> &'static MessageSpec {
    match kind {
        MessageKind::ModeCommand => &MODE_COMMAND,
        MessageKind::SensorState => &SENSOR_STATE,
        MessageKind::ActuatorCommand => &ACTUATOR_COMMAND,
        MessageKind::Reference => &REFERENCE,
        MessageKind::TransferControl => &TRANSFER_CONTROL,
        MessageKind::TransferStatus => &TRANSFER_STATUS,
        MessageKind::Status => &STATUS,
        MessageKind::Counters => &COUNTERS,
        MessageKind::ModelInfo => &MODEL_INFO,
        MessageKind::Heartbeat => &HEARTBEAT,
        MessageKind::IsoTpData => &ISOTP_DATA,
        MessageKind::IsoTpFlow => &ISOTP_FLOW,
        MessageKind::ExcitationCommand => &EXCITATION_COMMAND,
        MessageKind::ExcitationStatus => &EXCITATION_STATUS,
    }
}

/// Write the low `len` bits of `raw` at bit `start` (Intel order). Bits past the data are
/// dropped.
#[inline(always)]
pub fn insert(data: &mut [u8; 8], start: u8, len: u8, raw: u64) {
    if start >= 64 || len == 0 {
        return;
    }
    let mask = field_mask(len.min(64 - start));
    let word = u64::from_le_bytes(*data);
    let word = (word & !(mask << start)) | ((raw & mask) << start);
    *data = word.to_le_bytes();
}

/// Read `len` bits at bit `start` (Intel order), unsigned. Bits past the data read as zero.
#[inline(always)]
pub fn extract(data: &[u8], start: u8, len: u8) -> u64 {
    if start >= 64 || len == 0 {
        return 0;
    }
    let mut bytes = [0u8; 8];
    for (dst, src) in bytes.iter_mut().zip(data) {
        *dst = *src;
    }
    (u64::from_le_bytes(bytes) >> start) & field_mask(len.min(64))
}

/// The low `len` bits set (`len` in 1..=64).
#[inline(always)]
const fn field_mask(len: u8) -> u64 {
    if len >= 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    }
}

/// Read a field as a signed value when `signed` (sign-extending from `len` bits).
#[inline(always)]
pub fn extract_signed(data: &[u8], start: u8, len: u8, signed: bool) -> i64 {
    let raw = extract(data, start, len);
    if signed && len > 0 && len < 64 && raw & (1 << (len - 1)) != 0 {
        (raw | (u64::MAX << len)) as i64
    } else {
        raw as i64
    }
}
