//! Radial basis function network: `y = D(W · φ(N(x)) + b)`, `φ_u(x) = exp(−‖x − c_u‖² /
//! (2 σ_u²))` (the robotics summary's `f̂ = w_0 + Σ w_u K_u(x)`, one output row per output).
//!
//! The model file stores the centres `c_u` as the first layer's weights (row `u`) and the
//! widths `σ_u` as its biases; [`Rbf::from_model`] turns each width into `1/(2σ_u²)` once, so
//! a forward pass costs `K·I` subtractions and squares, `K` exponentials and `O·K`
//! multiply-adds. It takes only an `rbf` file with `I` inputs, `K` units and `O` outputs.

use nalgebra::{SMatrix, SVector};
use neurocan_shared::model::{DecodeError, Field, ModelView, NetworkKind};

use super::activation::{DefaultKernel, Kernel};
use super::load::{self, rows_from, vector_from, InputMap, OutputMap};
use super::replay::{vector, Replay};

/// A forward pass with its unit activations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RbfForward<const K: usize, const O: usize> {
    /// `φ_u`, each in `[0, 1]`.
    pub activations: SVector<f32, K>,
    /// De-normalised outputs.
    pub output: SVector<f32, O>,
}

/// An RBF network with `I` inputs, `K` Gaussian units and `O` linear outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct Rbf<const I: usize, const K: usize, const O: usize> {
    /// Column `u` is centre `c_u`.
    centres: SMatrix<f32, I, K>,
    /// `1 / (2 σ_u²)`.
    inverse_spread: SVector<f32, K>,
    w: SMatrix<f32, O, K>,
    b: SVector<f32, O>,
    input: InputMap<I>,
    output: OutputMap<O>,
    crc: u32,
}

impl<const I: usize, const K: usize, const O: usize> Rbf<I, K, O> {
    /// Multiply-adds of one forward pass (distances and output layer).
    pub const MULTIPLY_ADDS: usize = K * I + O * K;

    /// Build from an `rbf` file of `I` inputs, `K` units and `O` outputs.
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, DecodeError> {
        let header = &model.header;
        load::kind(header, NetworkKind::Rbf)?;
        load::sizes([
            (Field::Layers, 2, header.layers.len()),
            (Field::Inputs, I, header.inputs()),
            (
                Field::Hidden,
                K,
                header.layers.first().map_or(0, |l| l.outputs.into()),
            ),
            (Field::Outputs, O, header.outputs()),
        ])?;
        let (centres, widths) = load::layer(model, 0)?;
        let (w, b) = load::layer(model, 1)?;
        let mismatch = load::shape(Field::Weights, K * I + K + O * K + O, model.weights.len());
        let widths = vector_from::<K>(widths.iter()).ok_or(mismatch)?;
        Ok(Self {
            centres: rows_from::<K, I>(centres).ok_or(mismatch)?.transpose(),
            inverse_spread: widths.map(|s| 0.5 / (s * s)),
            w: rows_from(w).ok_or(mismatch)?,
            b: vector_from(b.iter()).ok_or(mismatch)?,
            input: InputMap::from_header(header)?,
            output: OutputMap::from_header(header)?,
            crc: model.crc,
        })
    }

    /// The CRC-32 of the model file this net was built from.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// Predict the outputs for raw inputs `x` with the default kernel.
    #[inline]
    pub fn predict(&self, x: &SVector<f32, I>) -> SVector<f32, O> {
        self.forward_with::<DefaultKernel>(x).output
    }

    /// Forward pass with kernel `K2`'s exponential.
    // `&W * x`: nalgebra's `W * x` takes a fixed-size `W` by value, which copies it to the
    // stack on every call on the Cortex-M4 (measured in firmware/qemu/README.md).
    #[allow(clippy::op_ref)]
    pub fn forward_with<K2: Kernel>(&self, x: &SVector<f32, I>) -> RbfForward<K, O> {
        let xn = self.input.normalise(x);
        let mut activations = SVector::<f32, K>::zeros();
        for ((phi, centre), spread) in activations
            .iter_mut()
            .zip(self.centres.column_iter())
            .zip(self.inverse_spread.iter())
        {
            let distance_sq = xn.iter().zip(centre.iter()).fold(0.0, |acc, (v, c)| {
                let d = v - c;
                acc + d * d
            });
            *phi = K2::exp(-distance_sq * spread);
        }
        let output = self.output.apply(&(&self.w * &activations + self.b));
        RbfForward {
            activations,
            output,
        }
    }

    /// The first input outside the training envelope, if any (NaN counts as outside).
    pub fn envelope_violation(&self, x: &SVector<f32, I>) -> Option<usize> {
        self.input.envelope_violation(x)
    }
}

/// Golden record: inputs `x (I)`, outputs `y (O)` with the exact kernel.
impl<const I: usize, const K: usize, const O: usize> Replay for Rbf<I, K, O> {
    const INPUTS: usize = I;
    const OUTPUTS: usize = O;

    fn model_crc(&self) -> u32 {
        self.crc
    }

    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        let y = self
            .forward_with::<super::Exact>(&vector::<I>(inputs))
            .output;
        for (slot, value) in outputs.iter_mut().zip(y.iter()) {
            *slot = *value;
        }
    }
}
