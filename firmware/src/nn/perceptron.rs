//! Rosenblatt's perceptron: `o = sign(W · N(x) + b)`, `sign(z) = +1` for `z ≥ 0`, else `−1`,
//! learning online by `W += η (c − o) N(x)ᵀ`, `b += η (c − o)` (the lecture's rule; nothing
//! changes when the output is right).
//!
//! [`Perceptron::from_model`] takes only a `perceptron` file with `I` inputs and `O` outputs.
//! The rule a caller relies on: [`Perceptron::learn`] never panics and leaves the weights as
//! they are when an input or a target is not finite, so one bad sample cannot poison them.

use nalgebra::{SMatrix, SVector};
use neurocan_shared::model::kinds::PerceptronParams;
use neurocan_shared::model::{DecodeError, ModelView, NetworkKind};

use super::load::{self, InputMap};
use super::replay::{vector, Replay};

/// `+1` for `z ≥ 0`, else `−1` (NaN gives `−1`).
#[inline]
pub fn sign(z: f32) -> f32 {
    if z >= 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// A single-layer perceptron with `I` inputs and `O` threshold outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct Perceptron<const I: usize, const O: usize> {
    w: SMatrix<f32, O, I>,
    b: SVector<f32, O>,
    learning_rate: f32,
    input: InputMap<I>,
    crc: u32,
}

impl<const I: usize, const O: usize> Perceptron<I, O> {
    /// Build from a `perceptron` file of `I` inputs and `O` outputs (the decoder has checked
    /// the kind's rules; this checks the kind and sizes again, naming both sides).
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, DecodeError> {
        let header = &model.header;
        load::kind(header, NetworkKind::Perceptron)?;
        let params = PerceptronParams::from_params(&header.params)?;
        let (w, b) = load::single_layer::<I, O>(model)?;
        Ok(Self {
            w,
            b,
            learning_rate: params.learning_rate,
            input: InputMap::from_header(header)?,
            crc: model.crc,
        })
    }

    /// The CRC-32 of the model file this net was built from.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// The weights `W` (`O × I`, normalised inputs) and the biases `b`.
    pub fn weights(&self) -> (&SMatrix<f32, O, I>, &SVector<f32, O>) {
        (&self.w, &self.b)
    }

    /// `W · N(x) + b`, before the threshold.
    // `&W * x`: nalgebra's `W * x` takes a fixed-size `W` by value, which copies it to the
    // stack on every call on the Cortex-M4 (measured in firmware/qemu/README.md).
    #[allow(clippy::op_ref)]
    #[inline]
    pub fn activation(&self, x: &SVector<f32, I>) -> SVector<f32, O> {
        &self.w * self.input.normalise(x) + self.b
    }

    /// The class outputs, each `+1` or `−1`.
    #[inline]
    pub fn predict(&self, x: &SVector<f32, I>) -> SVector<f32, O> {
        self.activation(x).map(sign)
    }

    /// One step of Rosenblatt's rule for input `x` and targets `c` (each read as its sign);
    /// returns the outputs before the update. No update when `x` or `c` is not finite.
    // `&W * x`: nalgebra's `W * x` takes a fixed-size `W` by value, which copies it to the
    // stack on every call on the Cortex-M4 (measured in firmware/qemu/README.md).
    #[allow(clippy::op_ref)]
    pub fn learn(&mut self, x: &SVector<f32, I>, c: &SVector<f32, O>) -> SVector<f32, O> {
        let xn = self.input.normalise(x);
        let o = (&self.w * xn + self.b).map(sign);
        if !(xn.iter().all(|v| v.is_finite()) && c.iter().all(|v| v.is_finite())) {
            return o;
        }
        let step = (c.map(sign) - o) * self.learning_rate;
        self.w += step * xn.transpose();
        self.b += step;
        o
    }
}

/// Golden record of a learning sequence: inputs `x (I), c (1)`; outputs `o` before the
/// update, then `W (I)` and `b` after it.
impl<const I: usize> Replay for Perceptron<I, 1> {
    const INPUTS: usize = I + 1;
    const OUTPUTS: usize = I + 2;

    fn model_crc(&self) -> u32 {
        self.crc
    }

    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        let x = vector::<I>(inputs);
        let c = SVector::<f32, 1>::new(inputs.get(I).copied().unwrap_or(f32::NAN));
        let o = self.learn(&x, &c);
        let after = o.iter().chain(self.w.iter()).chain(self.b.iter());
        for (slot, value) in outputs.iter_mut().zip(after) {
            *slot = *value;
        }
    }
}
