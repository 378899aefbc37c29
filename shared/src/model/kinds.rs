//! Kind-specific rules of the model file: the layers, parameters and weights each member of
//! the lecture's network family must have, and the names of its parameters.
//!
//! [`super::decode`] and [`super::encode`] call `validate` after the structural checks, so
//! a file of one of the kinds below that decodes has exactly the layout of its row, every
//! parameter in its range, and weights that obey the kind's rules. A consumer (the firmware
//! types in `neurocan_firmware::nn`) then checks only its own sizes. Kinds not listed
//! ([`NetworkKind::Mlp`], [`NetworkKind::Controller`], [`NetworkKind::MovementPrimitive`])
//! pass through unchanged: their consumers or their own modules check them.
//!
//! | kind | layers (activation, bias) | weight rules | params |
//! | --- | --- | --- | --- |
//! | perceptron | `I → O` sign, bias | | [`PerceptronParams`] |
//! | linear-neuron | `I → O` linear, bias | | [`LinearNeuronParams`] |
//! | rbf | `I → K` gaussian, bias = widths σ; `K → O` linear, bias | every σ > 0 and `1/(2σ²)` a finite `f32` | none |
//! | echo-state | `I → N` linear, bias; `N → N` tanh, no bias; `N → O` linear, bias | at most `connectivity` non-zero weights in each reservoir row | [`EchoStateParams`] |
//! | som | `I → N` linear, no bias (prototypes); `N → D` linear, no bias (lattice) | unit `j` at lattice row `j / cols`, column `j % cols` (`D = 1`: column only) | [`SomParams`] |
//! | competitive | `I → K` linear, no bias (prototypes) | | [`CompetitiveParams`] |
//! | growing-neural-gas | `I → N` linear, bias = accumulated errors; `N → N` linear, no bias (edge ages) | errors ≥ 0; ages symmetric, −1 (no edge) or an integer in `[0, max_age]`, none on the diagonal; nodes from `nodes` on have no edges and no error | [`GngParams`] |
//!
//! Outputs that are class labels or unit indices (perceptron, som, competitive,
//! growing-neural-gas) must have the identity as their output de-normalisation.
//!
//! Integers are stored as `f32` and must be exact (at most 2²⁴).

use core::fmt;

use heapless::Vec;

use super::{
    Activation, Affine, DecodeError, Field, ModelHeader, NetworkKind, WeightsView, MAX_PARAMS,
};

/// Largest integer a parameter may hold: every integer up to it is exact in `f32`.
pub const MAX_INTEGER_PARAM: u32 = 1 << 24;

/// The range a parameter must lie in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamRange {
    /// `p > 0`.
    Positive,
    /// `p ≥ 0`.
    NonNegative,
    /// `0 < p < 1`.
    OpenUnit,
    /// `0 < p ≤ 1`.
    Rate,
    /// `0 ≤ p < 1`.
    Fraction,
    /// `0` or `1`.
    Flag,
    /// An integer in `[min, max]`.
    Integer {
        /// Smallest value.
        min: u32,
        /// Largest value.
        max: u32,
    },
}

impl ParamRange {
    /// Whether `p` (finite) lies in the range.
    pub fn contains(self, p: f32) -> bool {
        match self {
            Self::Positive => p > 0.0,
            Self::NonNegative => p >= 0.0,
            Self::OpenUnit => p > 0.0 && p < 1.0,
            Self::Rate => p > 0.0 && p <= 1.0,
            Self::Fraction => (0.0..1.0).contains(&p),
            Self::Flag => p == 0.0 || p == 1.0,
            Self::Integer { min, max } => {
                // min and max are at most 2^24, so exact in f32.
                p == libm::truncf(p) && p >= min as f32 && p <= max as f32
            }
        }
    }
}

impl fmt::Display for ParamRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Positive => f.write_str("> 0"),
            Self::NonNegative => f.write_str(">= 0"),
            Self::OpenUnit => f.write_str("in (0, 1)"),
            Self::Rate => f.write_str("in (0, 1]"),
            Self::Fraction => f.write_str("in [0, 1)"),
            Self::Flag => f.write_str("0 or 1"),
            Self::Integer { min, max } => write!(f, "an integer in [{min}, {max}]"),
        }
    }
}

/// One named parameter of a kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamSpec {
    /// Its name in messages, `neurocan model inspect` and the JSON form.
    pub name: &'static str,
    /// The range it must lie in.
    pub range: ParamRange,
    /// What it means, in a few words.
    pub doc: &'static str,
}

const fn spec(name: &'static str, range: ParamRange, doc: &'static str) -> ParamSpec {
    ParamSpec { name, range, doc }
}

const fn integer(min: u32, max: u32) -> ParamRange {
    ParamRange::Integer { min, max }
}

const PERCEPTRON: [ParamSpec; 1] = [spec(
    "learning_rate",
    ParamRange::Positive,
    "eta of Rosenblatt's rule w += eta (c - o) x",
)];

const LINEAR_NEURON: [ParamSpec; 4] = [
    spec(
        "learning_rate",
        ParamRange::Positive,
        "mu of the LMS rule (below 2 when normalised)",
    ),
    spec(
        "normalised",
        ParamRange::Flag,
        "1: NLMS, the step divided by regularisation + |x|^2",
    ),
    spec(
        "regularisation",
        ParamRange::NonNegative,
        "added to |x|^2 in the NLMS step",
    ),
    spec(
        "horizon",
        integer(0, 4096),
        "samples ahead an online predictor forecasts (0: a plain neuron)",
    ),
];

const ECHO_STATE: [ParamSpec; 5] = [
    spec(
        "spectral_radius",
        ParamRange::OpenUnit,
        "largest |eigenvalue| of the reservoir matrix",
    ),
    spec(
        "leak_rate",
        ParamRange::Rate,
        "a in x <- (1 - a) x + a tanh(...)",
    ),
    spec(
        "input_scaling",
        ParamRange::Positive,
        "input weights were drawn from [-s, s]",
    ),
    spec(
        "connectivity",
        integer(1, u16::MAX as u32),
        "most non-zero weights per reservoir row",
    ),
    spec(
        "washout",
        integer(0, MAX_INTEGER_PARAM),
        "steps after a reset before the outputs are valid",
    ),
];

const RATE_INITIAL: ParamSpec = spec(
    "learning_rate_initial",
    ParamRange::Rate,
    "learning rate at step 0",
);
const RATE_FINAL: ParamSpec = spec(
    "learning_rate_final",
    ParamRange::Rate,
    "learning rate from `steps` on (exponential decay in between)",
);
const STEPS: ParamSpec = spec(
    "steps",
    integer(1, MAX_INTEGER_PARAM),
    "length of the decay schedule",
);
const STEP: ParamSpec = spec(
    "step",
    integer(0, MAX_INTEGER_PARAM),
    "inputs learnt so far (the position in the schedule)",
);

const SOM: [ParamSpec; 8] = [
    spec("rows", integer(1, u16::MAX as u32), "lattice rows"),
    spec("cols", integer(1, u16::MAX as u32), "lattice columns"),
    RATE_INITIAL,
    RATE_FINAL,
    spec(
        "radius_initial",
        ParamRange::Positive,
        "neighbourhood width sigma at step 0, in lattice units",
    ),
    spec(
        "radius_final",
        ParamRange::Positive,
        "neighbourhood width from `steps` on",
    ),
    STEPS,
    STEP,
];

const COMPETITIVE: [ParamSpec; 4] = [RATE_INITIAL, RATE_FINAL, STEPS, STEP];

const GNG: [ParamSpec; 8] = [
    spec(
        "winner_rate",
        ParamRange::Rate,
        "epsilon_b: the winner moves this fraction towards the input",
    ),
    spec(
        "neighbour_rate",
        ParamRange::Rate,
        "epsilon_n: the winner's neighbours move this fraction",
    ),
    spec(
        "max_age",
        integer(1, u16::MAX as u32 - 1),
        "edges older than this are removed",
    ),
    spec(
        "insertion_interval",
        integer(1, MAX_INTEGER_PARAM),
        "lambda: a node is inserted every lambda inputs",
    ),
    spec(
        "error_reduction",
        ParamRange::Fraction,
        "alpha: errors of q and f are multiplied by it at an insertion",
    ),
    spec(
        "error_decay",
        ParamRange::Rate,
        "d: every error is multiplied by it after each input",
    ),
    spec(
        "nodes",
        integer(2, u16::MAX as u32),
        "active nodes (the first rows)",
    ),
    spec(
        "phase",
        integer(0, MAX_INTEGER_PARAM),
        "inputs since the last insertion (below insertion_interval)",
    ),
];

/// The parameters of `kind`, in file order; empty for kinds without named parameters.
pub const fn param_specs(kind: NetworkKind) -> &'static [ParamSpec] {
    match kind {
        NetworkKind::Perceptron => &PERCEPTRON,
        NetworkKind::LinearNeuron => &LINEAR_NEURON,
        NetworkKind::EchoState => &ECHO_STATE,
        NetworkKind::Som => &SOM,
        NetworkKind::Competitive => &COMPETITIVE,
        NetworkKind::GrowingNeuralGas => &GNG,
        _ => &[],
    }
}

/// An `f32` kept as its bits, so that errors stay `Eq`; shown as the number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamValue(pub u32);

impl From<f32> for ParamValue {
    fn from(v: f32) -> Self {
        Self(v.to_bits())
    }
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", f32::from_bits(self.0))
    }
}

/// Why a file breaks its kind's rules (wrapped in [`DecodeError::Kind`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum KindError {
    /// A parameter lies outside its range.
    Param {
        /// The file's kind.
        kind: NetworkKind,
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: ParamValue,
        /// The range it must lie in.
        range: ParamRange,
    },
    /// Parameter `name` exceeds `limit`, which it must not (a final rate above the
    /// initial one, a phase past the insertion interval, a normalised LMS step of 2 or more).
    ParamAbove {
        /// The file's kind.
        kind: NetworkKind,
        /// The parameter.
        name: &'static str,
        /// What bounds it.
        limit: &'static str,
    },
    /// A layer has a bias where the kind has none, or none where it needs one.
    Bias {
        /// The file's kind.
        kind: NetworkKind,
        /// The layer.
        layer: u8,
        /// Whether the kind needs a bias there.
        expected: bool,
    },
    /// An output de-normalisation entry is not the identity, though the outputs are labels.
    OutputMap {
        /// The file's kind.
        kind: NetworkKind,
        /// The output.
        index: u16,
    },
    /// An RBF unit's width is not positive or too small for `1/(2σ²)` to be finite.
    Width {
        /// The unit.
        unit: u16,
    },
    /// A reservoir row has more non-zero weights than the `connectivity` parameter says.
    Connectivity {
        /// The row (unit).
        row: u16,
        /// The declared connectivity.
        limit: u16,
        /// Non-zero weights in the row.
        found: u16,
    },
    /// The SOM's lattice size does not match its units or its lattice layer.
    LatticeSize {
        /// The `rows` parameter.
        rows: u16,
        /// The `cols` parameter.
        cols: u16,
        /// Units (prototypes) in the file.
        units: u16,
    },
    /// A SOM unit's lattice coordinates are not its grid position.
    Lattice {
        /// The unit.
        unit: u16,
    },
    /// A GNG edge age is not −1 or an integer in `[0, max_age]`, differs from its mirror, or
    /// sits on the diagonal.
    Edge {
        /// Row of the entry.
        from: u16,
        /// Column of the entry.
        to: u16,
    },
    /// A GNG node has a negative error, or an inactive node has an error or an edge.
    Node {
        /// The node.
        node: u16,
    },
    /// The consumer was built for less than the file needs (a firmware type's capacity).
    Capacity {
        /// What does not fit.
        what: &'static str,
        /// The consumer's limit.
        limit: u32,
        /// What the file needs.
        found: u32,
    },
}

impl fmt::Display for KindError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Param {
                kind,
                name,
                value,
                range,
            } => write!(f, "{kind} param {name} = {value} must be {range}"),
            Self::ParamAbove { kind, name, limit } => {
                write!(f, "{kind} param {name} must not exceed {limit}")
            }
            Self::Bias {
                kind,
                layer,
                expected,
            } => write!(
                f,
                "{kind} layer {layer} must {}have a bias",
                if expected { "" } else { "not " }
            ),
            Self::OutputMap { kind, index } => write!(
                f,
                "{kind} output {index}: the outputs are labels, the de-normalisation must be \
                 the identity"
            ),
            Self::Width { unit } => write!(
                f,
                "rbf unit {unit}: the width must be positive and 1/(2 width^2) finite"
            ),
            Self::Connectivity { row, limit, found } => write!(
                f,
                "echo-state reservoir row {row} has {found} connections, connectivity is {limit}"
            ),
            Self::LatticeSize { rows, cols, units } => write!(
                f,
                "som lattice {rows} x {cols} does not fit {units} units and the lattice layer"
            ),
            Self::Lattice { unit } => write!(
                f,
                "som unit {unit}: lattice coordinates differ from its grid position"
            ),
            Self::Edge { from, to } => write!(
                f,
                "growing-neural-gas edge {from}-{to}: age must be -1 or an integer in \
                 [0, max_age], the same both ways, and there are no self edges"
            ),
            Self::Node { node } => write!(
                f,
                "growing-neural-gas node {node}: negative error, or an inactive node with an \
                 error or an edge"
            ),
            Self::Capacity { what, limit, found } => {
                write!(
                    f,
                    "{what}: the file needs {found}, this build holds {limit}"
                )
            }
        }
    }
}

impl core::error::Error for KindError {}

impl From<KindError> for DecodeError {
    fn from(e: KindError) -> Self {
        DecodeError::Kind(e)
    }
}

/// Read access to weights in file order, for the checks (a decoded view or a slice to encode).
pub(super) trait WeightSource {
    /// Weight `index`, `None` past the end.
    fn weight(&self, index: usize) -> Option<f32>;
}

impl WeightSource for WeightsView<'_> {
    fn weight(&self, index: usize) -> Option<f32> {
        self.get(index)
    }
}

impl WeightSource for [f32] {
    fn weight(&self, index: usize) -> Option<f32> {
        self.get(index).copied()
    }
}

/// Check the header and weights of a structurally valid file against its kind's rules (the
/// module table). Called by `decode` and `encode`; never panics.
pub(super) fn validate<W: WeightSource + ?Sized>(
    header: &ModelHeader<'_>,
    weights: &W,
) -> Result<(), DecodeError> {
    let kind = header.kind;
    match kind {
        NetworkKind::Perceptron => {
            layout(header, &[(Activation::Sign, true)])?;
            PerceptronParams::from_params(&header.params)?;
            identity_outputs(header)
        }
        NetworkKind::LinearNeuron => {
            layout(header, &[(Activation::Linear, true)])?;
            let params = LinearNeuronParams::from_params(&header.params)?;
            if params.horizon > 0 && header.outputs() != 1 {
                return Err(shape(Field::Outputs, 1, header.outputs()));
            }
            Ok(())
        }
        NetworkKind::Rbf => {
            layout(
                header,
                &[(Activation::Gaussian, true), (Activation::Linear, true)],
            )?;
            count(kind, &header.params)?;
            let (centres, units) = layer_at(header, 0);
            for unit in 0..units.outputs as usize {
                let width = weights.weight(centres + unit_weights(&units) + unit);
                if !width.is_some_and(width_is_usable) {
                    return Err(KindError::Width { unit: unit as u16 }.into());
                }
            }
            Ok(())
        }
        NetworkKind::EchoState => {
            layout(
                header,
                &[
                    (Activation::Linear, true),
                    (Activation::Tanh, false),
                    (Activation::Linear, true),
                ],
            )?;
            let params = EchoStateParams::from_params(&header.params)?;
            let (start, reservoir) = layer_at(header, 1);
            let units = reservoir.inputs as usize;
            if reservoir.outputs as usize != units {
                return Err(shape(Field::Hidden, units, reservoir.outputs as usize));
            }
            if params.connectivity as usize > units {
                return Err(above(kind, "connectivity", "the reservoir units"));
            }
            for row in 0..units {
                let found = (0..units)
                    .filter(|col| {
                        weights
                            .weight(start + row * units + col)
                            .is_some_and(|w| w != 0.0)
                    })
                    .count();
                if found > params.connectivity as usize {
                    return Err(KindError::Connectivity {
                        row: row as u16,
                        limit: params.connectivity,
                        found: found as u16,
                    }
                    .into());
                }
            }
            Ok(())
        }
        NetworkKind::Som => {
            layout(
                header,
                &[(Activation::Linear, false), (Activation::Linear, false)],
            )?;
            let params = SomParams::from_params(&header.params)?;
            let (start, lattice) = layer_at(header, 1);
            let units = lattice.inputs as usize;
            let dims = params.lattice_dims();
            if params.units() != units || lattice.outputs as usize != dims {
                return Err(KindError::LatticeSize {
                    rows: params.rows,
                    cols: params.cols,
                    units: units as u16,
                }
                .into());
            }
            for unit in 0..units {
                let (row, col) = params.position(unit);
                let stored = if dims == 1 {
                    (Some(row), weights.weight(start + unit))
                } else {
                    (
                        weights.weight(start + unit),
                        weights.weight(start + units + unit),
                    )
                };
                if stored != (Some(row), Some(col)) {
                    return Err(KindError::Lattice { unit: unit as u16 }.into());
                }
            }
            identity_outputs(header)
        }
        NetworkKind::Competitive => {
            layout(header, &[(Activation::Linear, false)])?;
            CompetitiveParams::from_params(&header.params)?;
            identity_outputs(header)
        }
        NetworkKind::GrowingNeuralGas => {
            layout(
                header,
                &[(Activation::Linear, true), (Activation::Linear, false)],
            )?;
            let params = GngParams::from_params(&header.params)?;
            let (_, nodes_layer) = layer_at(header, 0);
            let (edges_at, edges) = layer_at(header, 1);
            let n = edges.inputs as usize;
            if edges.outputs as usize != n {
                return Err(shape(Field::Hidden, n, edges.outputs as usize));
            }
            if params.nodes as usize > n {
                return Err(above(kind, "nodes", "the node capacity (layer 0 units)"));
            }
            let errors_at = unit_weights(&nodes_layer);
            for node in 0..n {
                let error = weights.weight(errors_at + node).unwrap_or(-1.0);
                let active = node < params.nodes as usize;
                if error < 0.0 || (!active && error != 0.0) {
                    return Err(KindError::Node { node: node as u16 }.into());
                }
                for other in 0..n {
                    let age = weights.weight(edges_at + node * n + other);
                    let mirror = weights.weight(edges_at + other * n + node);
                    let is_edge = age.is_some_and(|a| a != NO_EDGE);
                    let valid = age == mirror
                        && age.is_some_and(|a| {
                            a == NO_EDGE
                                || (node != other
                                    && integer(0, u32::from(params.max_age)).contains(a))
                        });
                    if !valid {
                        return Err(KindError::Edge {
                            from: node as u16,
                            to: other as u16,
                        }
                        .into());
                    }
                    if is_edge && !active {
                        return Err(KindError::Node { node: node as u16 }.into());
                    }
                }
            }
            identity_outputs(header)
        }
        _ => Ok(()),
    }
}

/// The edge-age entry of a growing neural gas that means "no edge".
pub const NO_EDGE: f32 = -1.0;

/// Whether an RBF width is positive and `1/(2σ²)` finite in `f32`.
pub fn width_is_usable(width: f32) -> bool {
    width > 0.0 && (0.5 / (width * width)).is_finite()
}

fn shape(field: Field, expected: usize, found: usize) -> DecodeError {
    DecodeError::ShapeMismatch {
        field,
        expected: expected as u32,
        found: found as u32,
    }
}

fn above(kind: NetworkKind, name: &'static str, limit: &'static str) -> DecodeError {
    KindError::ParamAbove { kind, name, limit }.into()
}

/// Weights (without biases) of a layer.
fn unit_weights(layer: &super::Layer) -> usize {
    layer.inputs as usize * layer.outputs as usize
}

/// Offset of layer `index`'s first weight, and the layer (a default one past the end, which
/// the callers never ask for: `layout` has checked the count).
fn layer_at(header: &ModelHeader<'_>, index: usize) -> (usize, super::Layer) {
    let start = header
        .layers
        .iter()
        .take(index)
        .map(super::Layer::parameter_count)
        .sum();
    let layer = header.layers.get(index).copied().unwrap_or(super::Layer {
        inputs: 0,
        outputs: 0,
        activation: Activation::Linear,
        bias: false,
    });
    (start, layer)
}

/// The layers must be exactly `rules` (activation, bias), in order.
fn layout(header: &ModelHeader<'_>, rules: &[(Activation, bool)]) -> Result<(), DecodeError> {
    if header.layers.len() != rules.len() {
        return Err(shape(Field::Layers, rules.len(), header.layers.len()));
    }
    for (index, (layer, &(activation, bias))) in header.layers.iter().zip(rules).enumerate() {
        if layer.activation != activation {
            return Err(DecodeError::UnsupportedActivation {
                layer: index as u8,
                found: layer.activation,
            });
        }
        if layer.bias != bias {
            return Err(KindError::Bias {
                kind: header.kind,
                layer: index as u8,
                expected: bias,
            }
            .into());
        }
    }
    Ok(())
}

fn identity_outputs(header: &ModelHeader<'_>) -> Result<(), DecodeError> {
    match header
        .output_denorm
        .iter()
        .position(|a| *a != Affine::IDENTITY)
    {
        Some(index) => Err(KindError::OutputMap {
            kind: header.kind,
            index: index as u16,
        }
        .into()),
        None => Ok(()),
    }
}

/// The parameter count must be the kind's.
fn count(kind: NetworkKind, params: &[f32]) -> Result<(), DecodeError> {
    let expected = param_specs(kind).len();
    if params.len() != expected {
        return Err(shape(Field::Params, expected, params.len()));
    }
    Ok(())
}

/// Check count and ranges, returning the values in spec order.
fn checked<const N: usize>(kind: NetworkKind, params: &[f32]) -> Result<[f32; N], DecodeError> {
    count(kind, params)?;
    let mut out = [0.0; N];
    for ((slot, &value), spec) in out.iter_mut().zip(params).zip(param_specs(kind)) {
        if !spec.range.contains(value) {
            return Err(KindError::Param {
                kind,
                name: spec.name,
                value: value.into(),
                range: spec.range,
            }
            .into());
        }
        *slot = value;
    }
    Ok(out)
}

/// A parameter list for a file (at most [`MAX_PARAMS`], which every kind here fits).
fn list(values: &[f32]) -> Vec<f32, MAX_PARAMS> {
    let mut out = Vec::new();
    for v in values {
        // Every kind has at most MAX_PARAMS parameters (tested), so this never drops one.
        let _ = out.push(*v);
    }
    out
}

/// Parameters of a perceptron.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PerceptronParams {
    /// `η` of `w += η (c − o) x`.
    pub learning_rate: f32,
}

impl PerceptronParams {
    /// Read and check a file's parameters.
    pub fn from_params(params: &[f32]) -> Result<Self, DecodeError> {
        let [learning_rate] = checked(NetworkKind::Perceptron, params)?;
        Ok(Self { learning_rate })
    }

    /// The file's parameter list.
    pub fn to_params(&self) -> Vec<f32, MAX_PARAMS> {
        list(&[self.learning_rate])
    }
}

/// Parameters of a linear neuron (LMS, optionally normalised, optionally a predictor).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearNeuronParams {
    /// `μ` of `w += μ e x` (NLMS: `w += μ e x / (ε + ‖x‖²)`).
    pub learning_rate: f32,
    /// NLMS instead of LMS.
    pub normalised: bool,
    /// `ε` of the NLMS step.
    pub regularisation: f32,
    /// Samples ahead an online predictor forecasts (0: a plain neuron).
    pub horizon: u32,
}

impl LinearNeuronParams {
    /// Read and check a file's parameters (NLMS is stable only for `0 < μ < 2`).
    pub fn from_params(params: &[f32]) -> Result<Self, DecodeError> {
        let [learning_rate, normalised, regularisation, horizon] =
            checked(NetworkKind::LinearNeuron, params)?;
        let normalised = normalised == 1.0;
        if normalised && learning_rate >= 2.0 {
            return Err(above(
                NetworkKind::LinearNeuron,
                "learning_rate",
                "2 (the NLMS stability limit)",
            ));
        }
        Ok(Self {
            learning_rate,
            normalised,
            regularisation,
            horizon: horizon as u32,
        })
    }

    /// The file's parameter list.
    pub fn to_params(&self) -> Vec<f32, MAX_PARAMS> {
        list(&[
            self.learning_rate,
            f32::from(u8::from(self.normalised)),
            self.regularisation,
            self.horizon as f32,
        ])
    }
}

/// Parameters of an echo state network.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EchoStateParams {
    /// Largest `|λ|` of the reservoir matrix (the host measures it when it writes the file).
    pub spectral_radius: f32,
    /// `a` of the leaky update.
    pub leak_rate: f32,
    /// Input weights were drawn from `[−s, s]`.
    pub input_scaling: f32,
    /// Most non-zero weights per reservoir row.
    pub connectivity: u16,
    /// Steps after a reset before the outputs are valid.
    pub washout: u32,
}

impl EchoStateParams {
    /// Read and check a file's parameters.
    pub fn from_params(params: &[f32]) -> Result<Self, DecodeError> {
        let [spectral_radius, leak_rate, input_scaling, connectivity, washout] =
            checked(NetworkKind::EchoState, params)?;
        Ok(Self {
            spectral_radius,
            leak_rate,
            input_scaling,
            connectivity: connectivity as u16,
            washout: washout as u32,
        })
    }

    /// The file's parameter list.
    pub fn to_params(&self) -> Vec<f32, MAX_PARAMS> {
        list(&[
            self.spectral_radius,
            self.leak_rate,
            self.input_scaling,
            f32::from(self.connectivity),
            self.washout as f32,
        ])
    }
}

/// A learning-rate or radius schedule: `initial · (final/initial)^(t/steps)` for
/// `t < steps`, then `final` (the exponential decay of Ritter, Martinetz and Schulten).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decay {
    /// Value at step 0.
    pub initial: f32,
    /// Value from `steps` on; not above `initial`.
    pub final_value: f32,
}

/// Parameters of a Kohonen self-organising map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SomParams {
    /// Lattice rows (1 for a 1-D map).
    pub rows: u16,
    /// Lattice columns.
    pub cols: u16,
    /// Learning rate schedule.
    pub learning_rate: Decay,
    /// Neighbourhood width schedule, in lattice units.
    pub radius: Decay,
    /// Length of both schedules.
    pub steps: u32,
    /// Where in the schedules the map is.
    pub step: u32,
}

fn decay(
    kind: NetworkKind,
    initial: f32,
    final_value: f32,
    name: &'static str,
) -> Result<Decay, DecodeError> {
    if final_value > initial {
        return Err(above(kind, name, "its initial value"));
    }
    Ok(Decay {
        initial,
        final_value,
    })
}

impl SomParams {
    /// Read and check a file's parameters.
    pub fn from_params(params: &[f32]) -> Result<Self, DecodeError> {
        let kind = NetworkKind::Som;
        let [rows, cols, rate0, rate1, radius0, radius1, steps, step] = checked(kind, params)?;
        Ok(Self {
            rows: rows as u16,
            cols: cols as u16,
            learning_rate: decay(kind, rate0, rate1, "learning_rate_final")?,
            radius: decay(kind, radius0, radius1, "radius_final")?,
            steps: steps as u32,
            step: step as u32,
        })
    }

    /// The file's parameter list.
    pub fn to_params(&self) -> Vec<f32, MAX_PARAMS> {
        list(&[
            f32::from(self.rows),
            f32::from(self.cols),
            self.learning_rate.initial,
            self.learning_rate.final_value,
            self.radius.initial,
            self.radius.final_value,
            self.steps as f32,
            self.step as f32,
        ])
    }

    /// Number of units, `rows · cols`.
    pub fn units(&self) -> usize {
        usize::from(self.rows) * usize::from(self.cols)
    }

    /// Lattice dimension: 1 for a single row, else 2.
    pub fn lattice_dims(&self) -> usize {
        if self.rows == 1 {
            1
        } else {
            2
        }
    }

    /// Lattice position (row, column) of unit `j` (row-major).
    pub fn position(&self, unit: usize) -> (f32, f32) {
        let cols = usize::from(self.cols.max(1));
        ((unit / cols) as f32, (unit % cols) as f32)
    }
}

/// Parameters of a winner-take-all competitive layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CompetitiveParams {
    /// Learning rate schedule.
    pub learning_rate: Decay,
    /// Length of the schedule.
    pub steps: u32,
    /// Where in the schedule the layer is.
    pub step: u32,
}

impl CompetitiveParams {
    /// Read and check a file's parameters.
    pub fn from_params(params: &[f32]) -> Result<Self, DecodeError> {
        let kind = NetworkKind::Competitive;
        let [rate0, rate1, steps, step] = checked(kind, params)?;
        Ok(Self {
            learning_rate: decay(kind, rate0, rate1, "learning_rate_final")?,
            steps: steps as u32,
            step: step as u32,
        })
    }

    /// The file's parameter list.
    pub fn to_params(&self) -> Vec<f32, MAX_PARAMS> {
        list(&[
            self.learning_rate.initial,
            self.learning_rate.final_value,
            self.steps as f32,
            self.step as f32,
        ])
    }
}

/// Parameters of a growing neural gas (Fritzke 1995; his values in brackets).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GngParams {
    /// `ε_b` (0.2).
    pub winner_rate: f32,
    /// `ε_n` (0.006).
    pub neighbour_rate: f32,
    /// `a_max` (50).
    pub max_age: u16,
    /// `λ` (100).
    pub insertion_interval: u32,
    /// `α` (0.5).
    pub error_reduction: f32,
    /// `d` (0.995).
    pub error_decay: f32,
    /// Active nodes.
    pub nodes: u16,
    /// Inputs since the last insertion.
    pub phase: u32,
}

impl GngParams {
    /// Fritzke's values (1995), with two nodes and phase 0: a new graph.
    pub const FRITZKE: Self = Self {
        winner_rate: 0.2,
        neighbour_rate: 0.006,
        max_age: 50,
        insertion_interval: 100,
        error_reduction: 0.5,
        error_decay: 0.995,
        nodes: 2,
        phase: 0,
    };

    /// Read and check a file's parameters.
    pub fn from_params(params: &[f32]) -> Result<Self, DecodeError> {
        let kind = NetworkKind::GrowingNeuralGas;
        let [winner_rate, neighbour_rate, max_age, interval, reduction, decay, nodes, phase] =
            checked(kind, params)?;
        if neighbour_rate > winner_rate {
            return Err(above(kind, "neighbour_rate", "winner_rate"));
        }
        if phase >= interval {
            return Err(above(kind, "phase", "insertion_interval - 1"));
        }
        Ok(Self {
            winner_rate,
            neighbour_rate,
            max_age: max_age as u16,
            insertion_interval: interval as u32,
            error_reduction: reduction,
            error_decay: decay,
            nodes: nodes as u16,
            phase: phase as u32,
        })
    }

    /// The file's parameter list.
    pub fn to_params(&self) -> Vec<f32, MAX_PARAMS> {
        list(&[
            self.winner_rate,
            self.neighbour_rate,
            f32::from(self.max_age),
            self.insertion_interval as f32,
            self.error_reduction,
            self.error_decay,
            f32::from(self.nodes),
            self.phase as f32,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_fits_the_parameter_limit() {
        for kind in [
            NetworkKind::Perceptron,
            NetworkKind::LinearNeuron,
            NetworkKind::EchoState,
            NetworkKind::Som,
            NetworkKind::Competitive,
            NetworkKind::GrowingNeuralGas,
        ] {
            assert!(param_specs(kind).len() <= MAX_PARAMS, "{kind}");
        }
    }

    #[test]
    fn ranges_hold_what_they_say() {
        let cases = [
            (ParamRange::Positive, [1e-30, 5.0], [0.0, -1.0]),
            (ParamRange::NonNegative, [0.0, 3.0], [-1e-30, -2.0]),
            (ParamRange::OpenUnit, [1e-6, 0.999], [0.0, 1.0]),
            (ParamRange::Rate, [1.0, 0.5], [0.0, 1.0001]),
            (ParamRange::Fraction, [0.0, 0.5], [1.0, -0.1]),
            (ParamRange::Flag, [0.0, 1.0], [0.5, 2.0]),
            (integer(2, 10), [2.0, 10.0], [1.0, 2.5]),
        ];
        for (range, inside, outside) in cases {
            for p in inside {
                assert!(range.contains(p), "{p} {range}");
            }
            for p in outside {
                assert!(!range.contains(p), "{p} {range}");
            }
        }
        assert!(!integer(0, MAX_INTEGER_PARAM).contains(MAX_INTEGER_PARAM as f32 * 2.0));
    }

    #[test]
    fn typed_params_round_trip() {
        let som = SomParams {
            rows: 10,
            cols: 12,
            learning_rate: Decay {
                initial: 0.5,
                final_value: 0.01,
            },
            radius: Decay {
                initial: 5.0,
                final_value: 0.5,
            },
            steps: 20_000,
            step: 3,
        };
        assert_eq!(SomParams::from_params(&som.to_params()), Ok(som));
        assert_eq!(som.position(13), (1.0, 1.0));
        let gng = GngParams::FRITZKE;
        assert_eq!(GngParams::from_params(&gng.to_params()), Ok(gng));
        let mut late = gng;
        late.phase = 100;
        assert_eq!(
            GngParams::from_params(&late.to_params()),
            Err(above(
                NetworkKind::GrowingNeuralGas,
                "phase",
                "insertion_interval - 1"
            ))
        );
    }
}
