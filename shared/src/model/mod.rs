//! The NeuroCAN model file: one binary format for every network the product carries.
//!
//! # Layout
//!
//! ```text
//! offset  size  field
//! 0       4     magic  b"NCAN"
//! 4       2     format version, u16 little-endian (FORMAT_VERSION)
//! 6       4     total file length in bytes, u32 little-endian (prefix, body and CRC)
//! 10      n     body: postcard(ModelHeader) then postcard(seq<f32>) of the weights
//! 10+n    4     CRC-32/ISO-HDLC over bytes [0, 10+n), u32 little-endian
//! ```
//!
//! The fixed prefix is not postcard so that a reader can tell the version and the length
//! before it parses anything that a later version may change. The weight sequence is the
//! postcard encoding of `[f32]` (a varint count, then each value as 4 little-endian bytes),
//! so the firmware reads weights straight out of the byte slice without copying them and the
//! host can decode the same bytes as a `Vec<f32>`.
//!
//! # Weight order
//!
//! Every network kind is a list of [`Layer`]s. Each layer stores `outputs × inputs` weights
//! row-major (one row per output unit), then, if [`Layer::bias`] is set, `outputs` biases.
//! Layers follow in order. For a two-layer MLP that is `W1 (H×I), b1 (H), W2 (O×H), b2 (O)`;
//! for an RBF centre layer the "weights" are the centres and the "biases" the widths; an
//! echo state network is input, reservoir and read-out layers; a SOM is one layer of
//! prototypes. Kind-specific scalars (leak rate, grid size, …) go in [`ModelHeader::params`].
//!
//! # Signals
//!
//! Version 2 added the last two header fields: the name and unit of every input and output
//! ([`SignalList`], `u:N·m,alpha:rad,…`), or none. `neurocan train` names the identifiers'
//! and the NCTC nets' signals; a version-1 file is refused by its version, and its JSON
//! export imports unchanged as version 2 (`neurocan model import`).
//!
//! # Contract
//!
//! [`decode`] never panics and never allocates, whatever the bytes. If it returns `Ok`, the
//! header is structurally valid (layer chain, normalisation, envelope and weight counts agree,
//! every number is finite, every scale non-zero), so a consumer only checks that the kind and
//! sizes are the ones it was built for. Checks run in this order, so that each kind of damage
//! gets its own error: magic (as far as the bytes go), length of the prefix, version, declared
//! length against the bytes given, CRC, then the postcard body, then the semantics. So a
//! single flipped bit is reported as `BadMagic`, `UnsupportedVersion`, `BadLength` or
//! `Truncated` (in the length field), or `BadCrc` (anywhere else: CRC-32 catches every
//! single-bit error), and a cut-off file as `Truncated`.
//!
//! Decoding is canonical: a body that parses but is not byte for byte what [`encode`] writes
//! for the same model (an overlong varint) is refused with [`DecodeError::NonCanonical`],
//! so one model has one file and one CRC.
//!
//! A consumer that needs more (a kind, sizes, activations) checks the [`ModelView`] and
//! reports [`DecodeError::WrongKind`], [`DecodeError::ShapeMismatch`] or
//! [`DecodeError::UnsupportedActivation`], naming what it expected and what it found.
//!
//! The network family's kinds (perceptron, linear neuron, RBF, echo state, SOM, competitive,
//! growing neural gas) have their own layout, parameter and weight rules, checked last by
//! [`kinds`] (errors [`DecodeError::Kind`]); their parameters have names ([`param_specs`]).

use core::fmt;

use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::control::ConfigError;
pub mod kinds;
pub use kinds::{param_specs, KindError, ParamRange, ParamSpec};

/// The first four bytes of every model file.
pub const MAGIC: [u8; 4] = *b"NCAN";
/// The model file format version this build reads and writes. The one place it is defined.
pub const FORMAT_VERSION: u16 = 2;
/// Bytes before the postcard body: magic, version and total length.
pub const PREFIX_LEN: usize = 10;
/// Bytes of the trailing CRC.
pub const CRC_LEN: usize = 4;
/// Largest number of network inputs or outputs a model file can describe (64: the units of
/// a competitive layer or the nodes of a growing neural gas are its outputs).
pub const MAX_IO: usize = 64;
/// Largest number of layers a model file can describe.
pub const MAX_LAYERS: usize = 4;
/// Largest number of kind-specific scalar parameters.
pub const MAX_PARAMS: usize = 8;
/// Longest signal name or unit, in bytes of UTF-8.
pub const MAX_SIGNAL_TEXT: usize = 24;
/// Largest model file accepted, in bytes. Bounds the firmware's transfer buffers.
pub const MAX_FILE_LEN: usize = 32 * 1024;

/// The CRC used over the whole file (CRC-32/ISO-HDLC, the zlib/Ethernet CRC).
pub const FILE_CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// What a model file describes. The postcard tag is the declaration index: append only.
/// In JSON a kind is its [`NetworkKind::name`] (`"mlp"`, `"echo-state"`, …).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
#[serde(rename_all = "kebab-case")]
pub enum NetworkKind {
    /// Multilayer perceptron (the thesis' two-layer net: one hidden layer, linear output).
    Mlp,
    /// Radial basis function network: Gaussian centre layer, linear output layer.
    Rbf,
    /// Echo state network: input, reservoir and read-out layers.
    EchoState,
    /// Kohonen self-organising map: one layer of prototypes.
    Som,
    /// Single-layer perceptron with a threshold output.
    Perceptron,
    /// A controller file: a control law, its gains and limits, and the CRCs of the nets it
    /// runs (not a network; read by [`controller::decode_controller`]).
    Controller,
    /// Winner-take-all competitive learning: one layer of prototypes, no lattice.
    Competitive,
    /// Growing Neural Gas (Fritzke): prototypes, edges with ages, accumulated errors.
    GrowingNeuralGas,
    /// A single linear neuron trained by the LMS (Widrow–Hoff) rule.
    LinearNeuron,
    /// Dynamic movement primitive: RBF forcing-term weights per degree of freedom.
    MovementPrimitive,
}

impl NetworkKind {
    /// A short lower-case name for messages and the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Mlp => "mlp",
            Self::Rbf => "rbf",
            Self::EchoState => "echo-state",
            Self::Som => "som",
            Self::Perceptron => "perceptron",
            Self::Controller => "controller",
            Self::Competitive => "competitive",
            Self::GrowingNeuralGas => "growing-neural-gas",
            Self::LinearNeuron => "linear-neuron",
            Self::MovementPrimitive => "movement-primitive",
        }
    }
}

impl fmt::Display for NetworkKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Activation function of a layer. The postcard tag is the declaration index: append only.
/// In JSON an activation is its [`Activation::name`] (`"tanh"`, …).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// Identity.
    Linear,
    /// Hyperbolic tangent.
    Tanh,
    /// Logistic sigmoid `1 / (1 + e^-x)`.
    Sigmoid,
    /// Gaussian radial basis `exp(-‖x - c‖² / (2 σ²))` (RBF centre layers).
    Gaussian,
    /// Threshold: `+1` if `x >= 0`, else `-1` (perceptron).
    Sign,
}

impl Activation {
    /// A short lower-case name for messages and the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Linear => "linear",
            Self::Tanh => "tanh",
            Self::Sigmoid => "sigmoid",
            Self::Gaussian => "gaussian",
            Self::Sign => "sign",
        }
    }
}

impl fmt::Display for Activation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One layer: its sizes, activation and whether it carries a bias (the thesis' nets have no
/// output bias).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct Layer {
    /// Inputs to the layer.
    pub inputs: u16,
    /// Units (outputs) of the layer.
    pub outputs: u16,
    /// Activation applied to each unit.
    pub activation: Activation,
    /// Whether the layer adds a bias per unit.
    pub bias: bool,
}

impl Layer {
    /// Number of `f32` values this layer stores (weights, then biases). Saturates instead of
    /// overflowing on a 16-bit `usize`; on 32 bits `u16 × u16 + u16` always fits.
    pub const fn parameter_count(&self) -> usize {
        let weights = (self.inputs as usize).saturating_mul(self.outputs as usize);
        if self.bias {
            weights.saturating_add(self.outputs as usize)
        } else {
            weights
        }
    }
}

/// An affine map for one signal.
///
/// For inputs it normalises: `x_n = (x - offset) * scale`. For outputs it de-normalises:
/// `y = y_n * scale + offset`. The identity is `offset = 0, scale = 1`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Affine {
    /// Subtracted from an input before scaling; added to an output after scaling.
    pub offset: f32,
    /// Multiplies the (shifted) signal. Never zero in a valid file.
    pub scale: f32,
}

impl Affine {
    /// The identity map.
    pub const IDENTITY: Self = Self {
        offset: 0.0,
        scale: 1.0,
    };
}

/// The closed range of one input seen in training.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Interval {
    /// Smallest value seen.
    pub min: f32,
    /// Largest value seen.
    pub max: f32,
}

impl Interval {
    /// Whether `x` lies in `[min, max]` (false for NaN).
    pub fn contains(&self, x: f32) -> bool {
        x >= self.min && x <= self.max
    }
}

/// The name and unit of one signal a net reads or writes: `beta` in `rad`, `u` in `N·m`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Signal<'a> {
    /// What the signal is.
    pub name: &'a str,
    /// Its unit (empty: dimensionless).
    pub unit: &'a str,
}

/// The names and units of a net's inputs or outputs, as the file stores them: one text of
/// `name:unit` entries joined by `,`, in signal order (`u:N·m,alpha:rad,beta:rad`); a
/// dimensionless signal is its bare name. The empty text names no signal.
///
/// A valid list ([`SignalList::is_valid`]) names every signal or none: a name is 1 to
/// [`MAX_SIGNAL_TEXT`] bytes, a unit at most [`MAX_SIGNAL_TEXT`], and neither holds `,`, `:`
/// or a control character. Read in place, without allocation.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(transparent)]
pub struct SignalList<'a>(pub &'a str);

impl<'a> SignalList<'a> {
    /// The signals in order (none for the empty text).
    pub fn iter(&self) -> impl Iterator<Item = Signal<'a>> + 'a {
        let text = self.0;
        text.split(',')
            .filter(move |_| !text.is_empty())
            .map(|entry| match entry.split_once(':') {
                Some((name, unit)) => Signal { name, unit },
                None => Signal {
                    name: entry,
                    unit: "",
                },
            })
    }

    /// How many signals it names.
    pub fn len(&self) -> usize {
        self.iter().count()
    }

    /// Whether it names none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The index of the first entry that breaks the rules of the type doc, if any.
    pub fn first_invalid(&self) -> Option<usize> {
        let clean = |t: &str| !t.chars().any(|c| c.is_control() || c == ':' || c == ',');
        self.iter().position(|s| {
            s.name.is_empty()
                || s.name.len() > MAX_SIGNAL_TEXT
                || s.unit.len() > MAX_SIGNAL_TEXT
                || !clean(s.name)
                || !clean(s.unit)
        })
    }

    /// Whether every entry keeps the rules of the type doc.
    pub fn is_valid(&self) -> bool {
        self.first_invalid().is_none()
    }
}

/// Everything in a model file but the weights. Strings borrow from the file's bytes.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModelHeader<'a> {
    /// What kind of network the layers make.
    pub kind: NetworkKind,
    /// A short name, e.g. `furuta-identifier`.
    pub name: &'a str,
    /// Free text: plant, data set, training settings, tool version.
    pub provenance: &'a str,
    /// The layers, input first.
    pub layers: Vec<Layer, MAX_LAYERS>,
    /// Input normalisation, one per network input.
    pub input_norm: Vec<Affine, MAX_IO>,
    /// Output de-normalisation, one per network output.
    pub output_denorm: Vec<Affine, MAX_IO>,
    /// Training envelope, one per network input, in the units of the raw inputs.
    pub envelope: Vec<Interval, MAX_IO>,
    /// Kind-specific scalars (empty for an MLP).
    pub params: Vec<f32, MAX_PARAMS>,
    /// Name and unit of each input, in input order; empty when the file names none (a
    /// file names every input or none).
    #[serde(borrow)]
    pub input_signals: SignalList<'a>,
    /// Name and unit of each output, in output order; empty when the file names none.
    #[serde(borrow)]
    pub output_signals: SignalList<'a>,
}

impl ModelHeader<'_> {
    /// Number of network inputs (inputs of the first layer; 0 without layers).
    pub fn inputs(&self) -> usize {
        self.layers.first().map_or(0, |l| l.inputs as usize)
    }

    /// Number of network outputs (units of the last layer; 0 without layers).
    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs as usize)
    }

    /// Number of `f32` values the layers need. Saturates at `usize::MAX` (four huge layers
    /// overflow a 32-bit `usize`), which no real weight count can equal.
    pub fn parameter_count(&self) -> usize {
        self.layers
            .iter()
            .fold(0usize, |n, l| n.saturating_add(l.parameter_count()))
    }

    /// Structural checks that hold for every kind; see the module contract.
    pub fn validate(&self) -> Result<(), DecodeError> {
        if self.layers.is_empty() {
            return Err(DecodeError::ShapeMismatch {
                field: Field::Layers,
                expected: 1,
                found: 0,
            });
        }
        if let Some(layer) = self
            .layers
            .iter()
            .position(|l| l.inputs == 0 || l.outputs == 0)
        {
            return Err(DecodeError::EmptyLayer { layer: layer as u8 });
        }
        for (index, pair) in self.layers.windows(2).enumerate() {
            if pair[0].outputs != pair[1].inputs {
                return Err(DecodeError::LayerChain {
                    layer: (index + 1) as u8,
                    expected: pair[0].outputs,
                    found: pair[1].inputs,
                });
            }
        }
        let checks = [
            (Field::InputNorm, self.inputs(), self.input_norm.len()),
            (
                Field::OutputDenorm,
                self.outputs(),
                self.output_denorm.len(),
            ),
            (Field::Envelope, self.inputs(), self.envelope.len()),
        ];
        for (field, expected, found) in checks {
            if expected != found {
                return Err(DecodeError::ShapeMismatch {
                    field,
                    expected: expected as u32,
                    found: found as u32,
                });
            }
        }
        let maps = self.input_norm.iter().map(|a| (Field::InputNorm, a));
        let maps = maps.chain(self.output_denorm.iter().map(|a| (Field::OutputDenorm, a)));
        for (index, (field, map)) in maps.enumerate() {
            if !map.offset.is_finite() || !map.scale.is_finite() || map.scale == 0.0 {
                let index = match field {
                    Field::InputNorm => index,
                    _ => index - self.input_norm.len(),
                };
                return Err(DecodeError::BadNormalisation {
                    field,
                    index: index as u8,
                });
            }
        }
        for (index, range) in self.envelope.iter().enumerate() {
            if !range.min.is_finite() || !range.max.is_finite() || range.min > range.max {
                return Err(DecodeError::BadEnvelope { index: index as u8 });
            }
        }
        if let Some(index) = self.params.iter().position(|p| !p.is_finite()) {
            return Err(DecodeError::NonFiniteParam { index: index as u8 });
        }
        for (field, signals, count) in [
            (Field::InputSignals, &self.input_signals, self.inputs()),
            (Field::OutputSignals, &self.output_signals, self.outputs()),
        ] {
            if !signals.is_empty() && signals.len() != count {
                return Err(DecodeError::ShapeMismatch {
                    field,
                    expected: count as u32,
                    found: signals.len() as u32,
                });
            }
            if let Some(index) = signals.first_invalid() {
                return Err(DecodeError::BadSignal {
                    field,
                    index: index as u8,
                });
            }
        }
        Ok(())
    }
}

/// The weights of a decoded model, read in place from the file's bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WeightsView<'a> {
    bytes: &'a [u8],
}

impl<'a> WeightsView<'a> {
    /// Number of weights.
    pub fn len(&self) -> usize {
        self.bytes.len() / 4
    }

    /// Whether there are no weights.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// Weight `index`, or `None` past the end.
    pub fn get(&self, index: usize) -> Option<f32> {
        let start = index.checked_mul(4)?;
        let chunk = self.bytes.get(start..start.checked_add(4)?)?;
        let mut raw = [0u8; 4];
        raw.copy_from_slice(chunk);
        Some(f32::from_le_bytes(raw))
    }

    /// All weights in file order.
    pub fn iter(&self) -> impl Iterator<Item = f32> + 'a {
        self.bytes.chunks_exact(4).map(|c| {
            let mut raw = [0u8; 4];
            raw.copy_from_slice(c);
            f32::from_le_bytes(raw)
        })
    }

    /// The weights `range` of the file order, for a consumer filling one layer at a time.
    pub fn slice(&self, start: usize, len: usize) -> Option<WeightsView<'a>> {
        let from = start.checked_mul(4)?;
        let to = from.checked_add(len.checked_mul(4)?)?;
        Some(WeightsView {
            bytes: self.bytes.get(from..to)?,
        })
    }
}

/// A decoded, validated model file borrowing from its bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelView<'a> {
    /// The header.
    pub header: ModelHeader<'a>,
    /// The weights in file order (see the module doc).
    pub weights: WeightsView<'a>,
    /// The file's CRC-32: the model's identity on the bus and in telemetry.
    pub crc: u32,
}

impl<'a> ModelView<'a> {
    /// The weights of layer `index`, as (`outputs × inputs` row-major weights, biases).
    /// The bias view is empty when the layer has no bias.
    pub fn layer_weights(&self, index: usize) -> Option<(WeightsView<'a>, WeightsView<'a>)> {
        let layer = self.header.layers.get(index)?;
        let start = self
            .header
            .layers
            .get(..index)?
            .iter()
            .try_fold(0usize, |n, l| n.checked_add(l.parameter_count()))?;
        let n = (layer.inputs as usize).checked_mul(layer.outputs as usize)?;
        let weights = self.weights.slice(start, n)?;
        let bias_count = if layer.bias {
            layer.outputs as usize
        } else {
            0
        };
        let biases = self.weights.slice(start.checked_add(n)?, bias_count)?;
        Some((weights, biases))
    }
}

/// Which part of a model a shape error is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Field {
    /// The number of layers.
    Layers,
    /// The number of network inputs.
    Inputs,
    /// The number of hidden units.
    Hidden,
    /// The number of network outputs.
    Outputs,
    /// The number of weights.
    Weights,
    /// The input normalisation list.
    InputNorm,
    /// The output de-normalisation list.
    OutputDenorm,
    /// The training envelope list.
    Envelope,
    /// The activation of a layer.
    Activation,
    /// The kind-specific parameter list.
    Params,
    /// The names and units of the inputs.
    InputSignals,
    /// The names and units of the outputs.
    OutputSignals,
}

impl Field {
    /// The field's name as messages show it.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Layers => "layers",
            Self::Inputs => "inputs",
            Self::Hidden => "hidden units",
            Self::Outputs => "outputs",
            Self::Weights => "weights",
            Self::InputNorm => "input normalisation",
            Self::OutputDenorm => "output de-normalisation",
            Self::Envelope => "envelope",
            Self::Activation => "activation",
            Self::Params => "params",
            Self::InputSignals => "input signals",
            Self::OutputSignals => "output signals",
        }
    }
}

/// Why a byte string is not a usable model file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum DecodeError {
    /// Fewer bytes than the prefix or the declared length needs.
    Truncated {
        /// Bytes needed.
        needed: u32,
        /// Bytes present.
        available: u32,
    },
    /// The first four bytes are not `NCAN`.
    BadMagic,
    /// The file was written in a format version this build does not read.
    UnsupportedVersion {
        /// The version in the file.
        found: u16,
    },
    /// The declared length is impossible (smaller than prefix and CRC, larger than
    /// [`MAX_FILE_LEN`]) or shorter than the bytes given.
    BadLength {
        /// The length in the prefix.
        declared: u32,
        /// Bytes present.
        available: u32,
    },
    /// The CRC stored in the file does not match its contents.
    BadCrc {
        /// The CRC stored in the file.
        stored: u32,
        /// The CRC computed over the contents.
        computed: u32,
    },
    /// The body is not a valid postcard header followed by a weight sequence.
    Malformed,
    /// The body parses but is not in its one canonical encoding (a number written with
    /// more varint bytes than it needs): one model has exactly one file and one CRC.
    NonCanonical,
    /// The file describes another kind of network than the consumer's.
    WrongKind {
        /// The kind the consumer runs.
        expected: NetworkKind,
        /// The kind in the file.
        found: NetworkKind,
    },
    /// A size in the file differs from the one expected.
    ShapeMismatch {
        /// Which size.
        field: Field,
        /// Expected value.
        expected: u32,
        /// Value in the file.
        found: u32,
    },
    /// Layer `layer` has no inputs or no units.
    EmptyLayer {
        /// The empty layer (0 is the first).
        layer: u8,
    },
    /// Layer `layer`'s inputs differ from the previous layer's outputs.
    LayerChain {
        /// The layer whose inputs are wrong.
        layer: u8,
        /// The previous layer's outputs.
        expected: u16,
        /// This layer's inputs.
        found: u16,
    },
    /// A layer has an activation the consumer does not run.
    UnsupportedActivation {
        /// The layer.
        layer: u8,
        /// Its activation.
        found: Activation,
    },
    /// Weight `index` is NaN or infinite.
    NonFiniteWeight {
        /// Index in file order.
        index: u32,
    },
    /// An offset or scale is not finite, or a scale is zero.
    BadNormalisation {
        /// The input or output list.
        field: Field,
        /// Index within that list.
        index: u8,
    },
    /// Envelope entry `index` is not finite or has `min > max`.
    BadEnvelope {
        /// Input index.
        index: u8,
    },
    /// A kind-specific parameter is not finite.
    NonFiniteParam {
        /// Index in the parameter list.
        index: u8,
    },
    /// A signal's name is empty, a name or unit is longer than [`MAX_SIGNAL_TEXT`] bytes, or
    /// either holds `:`, `,` or a control character (see [`SignalList`]).
    BadSignal {
        /// The input or output list.
        field: Field,
        /// Index within that list.
        index: u8,
    },
    /// A controller file was given where a network model file is expected.
    NotANetwork,
    /// A network model file was given where a controller file is expected.
    NotAController {
        /// The kind in the file.
        found: NetworkKind,
    },
    /// The controller file's configuration is refused (which rule, which field).
    BadController(ConfigError),
    /// The file breaks its kind's layout, parameter or weight rules (see [`kinds`]).
    Kind(KindError),
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Truncated { needed, available } => {
                write!(f, "truncated: needs {needed} bytes, has {available}")
            }
            Self::BadMagic => write!(f, "bad magic: not a NeuroCAN model file"),
            Self::UnsupportedVersion { found } => write!(
                f,
                "unsupported format version {found} (this build reads {FORMAT_VERSION})"
            ),
            Self::BadLength {
                declared,
                available,
            } => write!(
                f,
                "bad length: header declares {declared} bytes, {available} given"
            ),
            Self::BadCrc { stored, computed } => write!(
                f,
                "bad CRC: file says {stored:#010x}, contents give {computed:#010x}"
            ),
            Self::Malformed => write!(f, "malformed body: header or weights do not parse"),
            Self::NonCanonical => write!(
                f,
                "non-canonical body: a number is written with more bytes than it needs"
            ),
            Self::WrongKind { expected, found } => {
                write!(f, "wrong network kind: expected {expected}, found {found}")
            }
            Self::ShapeMismatch {
                field,
                expected,
                found,
            } => write!(
                f,
                "shape mismatch in {}: expected {expected}, found {found}",
                field.name()
            ),
            Self::EmptyLayer { layer } => write!(f, "layer {layer} has no inputs or no units"),
            Self::LayerChain {
                layer,
                expected,
                found,
            } => write!(
                f,
                "layer {layer} takes {found} inputs but the layer before gives {expected}"
            ),
            Self::UnsupportedActivation { layer, found } => {
                write!(f, "layer {layer}: activation {found} is not supported here")
            }
            Self::NonFiniteWeight { index } => write!(f, "weight {index} is not finite"),
            Self::BadNormalisation { field, index } => write!(
                f,
                "{} entry {index} is not finite or has zero scale",
                field.name()
            ),
            Self::BadEnvelope { index } => {
                write!(f, "envelope entry {index} is not finite or has min > max")
            }
            Self::NonFiniteParam { index } => write!(f, "param {index} is not finite"),
            Self::BadSignal { field, index } => write!(
                f,
                "{} {index}: a name of 1 to {MAX_SIGNAL_TEXT} bytes and a unit of at most \
                 {MAX_SIGNAL_TEXT}, without `:`, `,` or control characters",
                field.name()
            ),
            Self::NotANetwork => write!(f, "a controller file, not a network model"),
            Self::NotAController { found } => {
                write!(f, "a {found} model, not a controller file")
            }
            Self::BadController(e) => write!(f, "controller configuration: {e}"),
            Self::Kind(e) => e.fmt(f),
        }
    }
}

impl core::error::Error for DecodeError {}

/// Why a model could not be written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EncodeError {
    /// The output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        needed: u32,
    },
    /// The file would exceed [`MAX_FILE_LEN`].
    TooLarge {
        /// Bytes it would take.
        needed: u32,
    },
    /// The header and weights do not make a valid model (the decoder would reject it).
    Invalid(DecodeError),
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BufferTooSmall { needed } => write!(f, "buffer too small: needs {needed} bytes"),
            Self::TooLarge { needed } => write!(
                f,
                "model too large: {needed} bytes, the format allows {MAX_FILE_LEN}"
            ),
            Self::Invalid(e) => write!(f, "invalid model: {e}"),
        }
    }
}

impl core::error::Error for EncodeError {}

/// The little-endian `u32` at `at`, or 0 if the bytes are not there (callers check lengths
/// first; this only keeps the decoder free of panicking indexing).
fn read_u32(bytes: &[u8], at: usize) -> u32 {
    let mut raw = [0u8; 4];
    if let Some(src) = at.checked_add(4).and_then(|end| bytes.get(at..end)) {
        raw.copy_from_slice(src);
    }
    u32::from_le_bytes(raw)
}

/// Check that `weights` has the header's count and only finite values.
fn validate_weights(
    header: &ModelHeader<'_>,
    weights: impl Iterator<Item = f32>,
) -> Result<(), DecodeError> {
    let mut count = 0usize;
    for (index, w) in weights.enumerate() {
        if !w.is_finite() {
            return Err(DecodeError::NonFiniteWeight {
                index: index as u32,
            });
        }
        count += 1;
    }
    let expected = header.parameter_count();
    if count != expected {
        return Err(DecodeError::ShapeMismatch {
            field: Field::Weights,
            expected: expected as u32,
            found: count as u32,
        });
    }
    Ok(())
}

/// Check the file's frame (magic, version, length, CRC; see the module contract) and return
/// its postcard body and CRC. Shared by every kind of file.
fn checked_body(bytes: &[u8]) -> Result<(&[u8], u32), DecodeError> {
    let available = bytes.len().min(u32::MAX as usize) as u32;
    // Whatever part of the magic is there must match, so that a short file that is not a
    // model at all says so rather than "truncated"; a truncated model keeps its magic.
    let magic_len = bytes.len().min(MAGIC.len());
    if bytes.get(..magic_len) != MAGIC.get(..magic_len) {
        return Err(DecodeError::BadMagic);
    }
    let (Some(&[v0, v1]), true) = (bytes.get(4..6), bytes.len() >= PREFIX_LEN) else {
        return Err(DecodeError::Truncated {
            needed: PREFIX_LEN as u32,
            available,
        });
    };
    let version = u16::from_le_bytes([v0, v1]);
    if version != FORMAT_VERSION {
        return Err(DecodeError::UnsupportedVersion { found: version });
    }
    let declared = read_u32(bytes, 6);
    let declared_len = declared as usize;
    if !(PREFIX_LEN + CRC_LEN..=MAX_FILE_LEN).contains(&declared_len) {
        return Err(DecodeError::BadLength {
            declared,
            available,
        });
    }
    if declared_len > bytes.len() {
        return Err(DecodeError::Truncated {
            needed: declared,
            available,
        });
    }
    if declared_len < bytes.len() {
        return Err(DecodeError::BadLength {
            declared,
            available,
        });
    }
    let crc_at = declared_len - CRC_LEN;
    let stored = read_u32(bytes, crc_at);
    let (Some(covered), Some(body)) = (bytes.get(..crc_at), bytes.get(PREFIX_LEN..crc_at)) else {
        return Err(DecodeError::Malformed);
    };
    let computed = FILE_CRC.checksum(covered);
    if stored != computed {
        return Err(DecodeError::BadCrc { stored, computed });
    }
    Ok((body, computed))
}

/// Check that `value` took exactly the bytes [`encode`] writes for it. postcard reads an
/// overlong varint (`0x80 0x00` for 0) as the same number, so without this one model would
/// have several valid files and several CRCs; every other postcard field (fixed-width
/// floats, 0/1 for bools and options, UTF-8 strings) has one encoding already, so equal
/// lengths mean equal bytes.
fn canonical<T: Serialize + ?Sized>(value: &T, consumed: usize) -> Result<(), DecodeError> {
    match postcard::experimental::serialized_size(value) {
        Ok(len) if len == consumed => Ok(()),
        _ => Err(DecodeError::NonCanonical),
    }
}

/// The kind a file's body says it is (its first field), without parsing the rest.
fn body_kind(body: &[u8]) -> Result<NetworkKind, DecodeError> {
    postcard::take_from_bytes::<NetworkKind>(body)
        .map(|(kind, _)| kind)
        .map_err(|_| DecodeError::Malformed)
}

/// The kind of a model or controller file, after the frame checks of [`decode`].
pub fn file_kind(bytes: &[u8]) -> Result<NetworkKind, DecodeError> {
    checked_body(bytes).and_then(|(body, _)| body_kind(body))
}

/// Decode and validate a network model file. See the module contract. A controller file
/// (kind [`NetworkKind::Controller`]) is refused with [`DecodeError::NotANetwork`]; read
/// it with [`controller::decode_controller`].
pub fn decode(bytes: &[u8]) -> Result<ModelView<'_>, DecodeError> {
    let (body, crc) = checked_body(bytes)?;
    if body_kind(body)? == NetworkKind::Controller {
        return Err(DecodeError::NotANetwork);
    }
    let (header, rest): (ModelHeader<'_>, _) =
        postcard::take_from_bytes(body).map_err(|_| DecodeError::Malformed)?;
    canonical(&header, body.len() - rest.len())?;
    let (count, raw): (u32, _) =
        postcard::take_from_bytes(rest).map_err(|_| DecodeError::Malformed)?;
    canonical(&count, rest.len() - raw.len())?;
    if (count as usize).checked_mul(4) != Some(raw.len()) {
        return Err(DecodeError::Malformed);
    }
    let weights = WeightsView { bytes: raw };
    header.validate()?;
    validate_weights(&header, weights.iter())?;
    kinds::validate(&header, &weights)?;
    Ok(ModelView {
        header,
        weights,
        crc,
    })
}

/// Bytes [`encode`] will write for this header and weight count.
pub fn encoded_len(header: &ModelHeader<'_>, weight_count: usize) -> Result<usize, EncodeError> {
    let header_len = postcard::experimental::serialized_size(header)
        .map_err(|_| EncodeError::Invalid(DecodeError::Malformed))?;
    let count_len = postcard::experimental::serialized_size(&(weight_count as u32))
        .map_err(|_| EncodeError::Invalid(DecodeError::Malformed))?;
    Ok((PREFIX_LEN + header_len + count_len + CRC_LEN)
        .saturating_add(weight_count.saturating_mul(4)))
}

/// Write a model file into `out` and return its length. The model is validated first, so
/// nothing the decoder would reject is ever written.
pub fn encode(
    header: &ModelHeader<'_>,
    weights: &[f32],
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    header.validate().map_err(EncodeError::Invalid)?;
    validate_weights(header, weights.iter().copied()).map_err(EncodeError::Invalid)?;
    kinds::validate(header, weights).map_err(EncodeError::Invalid)?;
    let total = encoded_len(header, weights.len())?;
    if total > MAX_FILE_LEN {
        return Err(EncodeError::TooLarge {
            needed: total as u32,
        });
    }
    if out.len() < total {
        return Err(EncodeError::BufferTooSmall {
            needed: total as u32,
        });
    }
    let too_small = EncodeError::BufferTooSmall {
        needed: total as u32,
    };
    let mut at = PREFIX_LEN;
    at += postcard::to_slice(header, &mut out[at..])
        .map_err(|_| too_small)?
        .len();
    at += postcard::to_slice(&(weights.len() as u32), &mut out[at..])
        .map_err(|_| too_small)?
        .len();
    for w in weights {
        out[at..at + 4].copy_from_slice(&w.to_le_bytes());
        at += 4;
    }
    frame(out, at)
}

/// Write the prefix (magic, version, total length) and the CRC around a body that fills
/// `out[PREFIX_LEN..body_end]`; returns the file length. The caller checked that `out`
/// holds `body_end + CRC_LEN` bytes and that this is at most [`MAX_FILE_LEN`].
fn frame(out: &mut [u8], body_end: usize) -> Result<usize, EncodeError> {
    let total = body_end + CRC_LEN;
    let too_small = EncodeError::BufferTooSmall {
        needed: total as u32,
    };
    let (Some(prefix), true) = (out.get_mut(..PREFIX_LEN), total <= MAX_FILE_LEN) else {
        return Err(EncodeError::TooLarge {
            needed: total as u32,
        });
    };
    prefix[..4].copy_from_slice(&MAGIC);
    prefix[4..6].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    prefix[6..10].copy_from_slice(&(total as u32).to_le_bytes());
    let crc = FILE_CRC.checksum(out.get(..body_end).ok_or(too_small)?);
    out.get_mut(body_end..total)
        .ok_or(too_small)?
        .copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

pub mod controller;
pub mod movement_primitive;

#[cfg(feature = "std")]
mod owned;
#[cfg(feature = "std")]
pub use owned::{signal_text, ModelFile, ModelFileError, IMPORTED_VERSIONS};
