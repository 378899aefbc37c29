//! The DBC file as a second, independent reading of the protocol.
//!
//! [`Database`] parses `shared/neurocan.dbc` with `can-dbc` and decodes signals with its own
//! bit arithmetic (a 64-bit little-endian word, shift and mask), not with the firmware's
//! packer, so that comparing the two ([`Database::compare_with_protocol`], the system tests)
//! checks the DBC, the signal tables and the codecs against each other. [`Database::check_log`]
//! checks a `candump -L` capture: every frame's id is in the DBC (for some node), its length
//! matches, every enumerated value is one the DBC names, and the Rust decoder accepts it.

use std::collections::HashMap;
use std::path::Path;

use can_dbc::{ByteOrder, MessageId, ValueType, DBC};
use embedded_can::{Id, StandardId};
use neurocan_shared::can::{signal::MESSAGES, split_id, Message, NodeId};

use super::log::LogLine;

/// Why the DBC or a log does not agree with the protocol.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The text is not a DBC file.
    #[error("{path}: not a valid DBC file: {detail}")]
    Parse {
        /// The file.
        path: String,
        /// What the parser said.
        detail: String,
    },
}

/// One signal as the DBC describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct DbcSignal {
    /// Name.
    pub name: String,
    /// Start bit (Intel numbering).
    pub start: u64,
    /// Width.
    pub size: u64,
    /// Intel byte order.
    pub little_endian: bool,
    /// Two's complement.
    pub signed: bool,
    /// An IEEE-754 single (`SIG_VALTYPE_ … : 1`).
    pub ieee: bool,
    /// Scale.
    pub factor: f64,
    /// Offset.
    pub offset: f64,
    /// Minimum physical value.
    pub min: f64,
    /// Maximum physical value.
    pub max: f64,
    /// Names of raw values, if the DBC has a value table for the signal.
    pub values: Vec<(i64, String)>,
}

impl DbcSignal {
    /// The raw field of `data` (zero-padded to eight bytes).
    pub fn raw(&self, data: &[u8]) -> i64 {
        let mut bytes = [0u8; 8];
        for (dst, src) in bytes.iter_mut().zip(data) {
            *dst = *src;
        }
        let word = u64::from_le_bytes(bytes);
        let size = self.size.min(64);
        let mask = if size == 64 {
            u64::MAX
        } else {
            (1u64 << size) - 1
        };
        let raw = (word >> self.start.min(63)) & mask;
        if self.signed && size < 64 && raw >> (size - 1) & 1 == 1 {
            (raw | !mask) as i64
        } else {
            raw as i64
        }
    }

    /// The physical value of the signal in `data`.
    pub fn physical(&self, data: &[u8]) -> f64 {
        if self.ieee {
            let bits = (self.raw(data) as u64 & u64::from(u32::MAX)) as u32;
            return f64::from(f32::from_bits(bits)) * self.factor + self.offset;
        }
        self.raw(data) as f64 * self.factor + self.offset
    }
}

/// One message as the DBC describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct DbcMessage {
    /// Name.
    pub name: String,
    /// Identifier for node 1.
    pub id: u16,
    /// Data length.
    pub dlc: u64,
    /// Signals in file order.
    pub signals: Vec<DbcSignal>,
}

impl DbcMessage {
    /// The signal called `name`.
    pub fn signal(&self, name: &str) -> Option<&DbcSignal> {
        self.signals.iter().find(|s| s.name == name)
    }
}

/// The messages of a DBC file.
#[derive(Clone, Debug)]
pub struct Database {
    /// Messages by identifier (node 1).
    pub messages: Vec<DbcMessage>,
}

/// The DBC the product speaks (`shared/neurocan.dbc`), embedded in the binary so an installed
/// `neurocan` keeps it; `neurocan dbc` prints it.
pub const EMBEDDED: &str = include_str!("../../../shared/neurocan.dbc");

/// The embedded DBC, parsed (the tests check that it parses and equals the tree's file).
pub fn embedded() -> Result<Database, DbcError> {
    Database::parse(EMBEDDED, "shared/neurocan.dbc (embedded)")
}

/// The repository's DBC file (the source of [`EMBEDDED`]; tests read it from the tree).
pub fn default_path() -> &'static Path {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/neurocan.dbc"
    ))
}

impl Database {
    /// Read and parse a DBC file.
    pub fn load(path: &Path) -> Result<Self, DbcError> {
        let text = std::fs::read_to_string(path).map_err(|source| DbcError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parse DBC text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, DbcError> {
        let dbc = DBC::try_from(text).map_err(|e| DbcError::Parse {
            path: origin.to_owned(),
            detail: match e {
                can_dbc::Error::Incomplete(_, rest) => {
                    format!(
                        "unparsed text from: {:?}",
                        rest.lines().next().unwrap_or("")
                    )
                }
                other => format!("{other:?}"),
            },
        })?;
        let mut values: HashMap<(u32, String), Vec<(i64, String)>> = HashMap::new();
        for description in dbc.value_descriptions() {
            if let can_dbc::ValueDescription::Signal {
                message_id,
                signal_name,
                value_descriptions,
            } = description
            {
                values.insert(
                    (message_id.raw(), signal_name.clone()),
                    value_descriptions
                        .iter()
                        .map(|v| (*v.a() as i64, v.b().clone()))
                        .collect(),
                );
            }
        }
        let messages = dbc
            .messages()
            .iter()
            .filter_map(|m| {
                let MessageId::Standard(id) = *m.message_id() else {
                    return None;
                };
                Some(DbcMessage {
                    name: m.message_name().clone(),
                    id,
                    dlc: *m.message_size(),
                    signals: m
                        .signals()
                        .iter()
                        .map(|s| DbcSignal {
                            name: s.name().clone(),
                            start: *s.start_bit(),
                            size: *s.signal_size(),
                            little_endian: *s.byte_order() == ByteOrder::LittleEndian,
                            signed: *s.value_type() == ValueType::Signed,
                            ieee: dbc.extended_value_type_for_signal(*m.message_id(), s.name())
                                == Some(&can_dbc::SignalExtendedValueType::IEEEfloat32Bit),
                            factor: *s.factor(),
                            offset: *s.offset(),
                            min: *s.min(),
                            max: *s.max(),
                            values: values
                                .get(&(u32::from(id), s.name().clone()))
                                .cloned()
                                .unwrap_or_default(),
                        })
                        .collect(),
                })
            })
            .collect();
        Ok(Self { messages })
    }

    /// The message with identifier `id` for node 1.
    pub fn message(&self, id: u16) -> Option<&DbcMessage> {
        self.messages.iter().find(|m| m.id == id)
    }

    /// The message a frame with identifier `id` (any node) is.
    pub fn message_for(&self, id: u16) -> Option<&DbcMessage> {
        self.message((id & !0x0F) | 1)
    }

    /// Every way the DBC differs from the Rust signal tables, one line each (empty: agree).
    pub fn compare_with_protocol(&self) -> Vec<String> {
        let mut problems = Vec::new();
        let node1 = NodeId::new(1).unwrap_or_else(|| unreachable!("1 is a valid node id"));
        for spec in &MESSAGES {
            let id = spec.kind.id(node1).as_raw();
            let Some(m) = self.message(id) else {
                problems.push(format!("{} ({id:#05x}): missing from the DBC", spec.name));
                continue;
            };
            if m.name != spec.name {
                problems.push(format!(
                    "{id:#05x}: DBC name {}, Rust {}",
                    m.name, spec.name
                ));
            }
            if m.dlc != u64::from(spec.dlc) {
                problems.push(format!(
                    "{}: DBC length {}, Rust {}",
                    spec.name, m.dlc, spec.dlc
                ));
            }
            if m.signals.len() != spec.signals.len() {
                problems.push(format!(
                    "{}: DBC has {} signals, Rust {}",
                    spec.name,
                    m.signals.len(),
                    spec.signals.len()
                ));
            }
            for s in spec.signals {
                let Some(d) = m.signal(s.name) else {
                    problems.push(format!("{}.{}: missing from the DBC", spec.name, s.name));
                    continue;
                };
                let here = format!("{}.{}", spec.name, s.name);
                if d.start != u64::from(s.start) || d.size != u64::from(s.len) {
                    problems.push(format!(
                        "{here}: DBC bits {}|{}, Rust {}|{}",
                        d.start, d.size, s.start, s.len
                    ));
                }
                if !d.little_endian {
                    problems.push(format!("{here}: DBC says big-endian, Rust is Intel"));
                }
                if d.signed != s.signed {
                    problems.push(format!(
                        "{here}: DBC signed {}, Rust {}",
                        d.signed, s.signed
                    ));
                }
                if d.ieee != s.ieee {
                    problems.push(format!(
                        "{here}: DBC IEEE float {}, Rust {}",
                        d.ieee, s.ieee
                    ));
                }
                if d.factor != s.factor || d.offset != s.offset {
                    problems.push(format!(
                        "{here}: DBC scaling ({},{}), Rust ({},{})",
                        d.factor, d.offset, s.factor, s.offset
                    ));
                }
                if s.ieee {
                    continue;
                }
                let low = s.raw_min() as f64 * s.factor + s.offset;
                if d.min < low - 1e-9 * low.abs().max(1.0) {
                    problems.push(format!(
                        "{here}: DBC minimum {} below the field's {low}",
                        d.min
                    ));
                }
                let high = s.raw_max() as f64 * s.factor + s.offset;
                if d.max > high + 1e-9 * high.abs().max(1.0) {
                    problems.push(format!(
                        "{here}: DBC maximum {} above the field's {high}",
                        d.max
                    ));
                }
            }
        }
        for m in &self.messages {
            if !MESSAGES.iter().any(|s| s.kind.id(node1).as_raw() == m.id) {
                problems.push(format!(
                    "DBC message {} ({:#05x}) has no Rust codec",
                    m.name, m.id
                ));
            }
        }
        problems
    }

    /// Check every frame of a `candump -L` capture; returns the problems, one per frame
    /// (empty: the log agrees with the DBC and the decoder).
    pub fn check_log(&self, lines: &[LogLine]) -> Vec<String> {
        let mut problems = Vec::new();
        for (index, line) in lines.iter().enumerate() {
            let at = format!(
                "log line {} ({:03X}#{})",
                index + 1,
                line.id,
                hex(&line.data)
            );
            let Some(m) = self.message_for(line.id) else {
                problems.push(format!("{at}: id not in the DBC"));
                continue;
            };
            if line.data.len() as u64 != m.dlc {
                problems.push(format!(
                    "{at}: {} has length {}, DBC says {}",
                    m.name,
                    line.data.len(),
                    m.dlc
                ));
                continue;
            }
            for s in &m.signals {
                let raw = s.raw(&line.data);
                if !s.values.is_empty() && !s.values.iter().any(|(v, _)| *v == raw) {
                    problems.push(format!(
                        "{at}: {}.{} = {raw} has no name in the DBC",
                        m.name, s.name
                    ));
                }
                let value = s.physical(&line.data);
                // The NaN code (most negative raw value) is allowed below the range.
                let not_available = !s.ieee && s.signed && raw == -(1i64 << (s.size - 1));
                let inside = value >= s.min - 1e-9 && value <= s.max + 1e-9;
                if !not_available && !inside {
                    problems.push(format!(
                        "{at}: {}.{} = {value} outside [{}, {}]",
                        m.name, s.name, s.min, s.max
                    ));
                }
            }
            let decoded = StandardId::new(line.id)
                .ok_or(())
                .and_then(|id| Message::decode(Id::Standard(id), &line.data).map_err(|_| ()));
            if decoded.is_err() {
                problems.push(format!("{at}: the Rust decoder refuses it"));
            }
            if let Some(id) = StandardId::new(line.id) {
                if split_id(id).is_err() {
                    problems.push(format!("{at}: not a NeuroCAN id"));
                }
            }
        }
        problems
    }
}

fn hex(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02X}")).collect()
}
