//! On-device learning for [`Mlp`]: one back-propagation step on one sample, fixed size, no
//! heap (the lecture's rule `Δw = −η ∂E/∂w` without momentum).
//!
//! The loss is `E = ½ ‖y_n − t_n‖²` in the net's *normalised* output units
//! (`t_n = (t − offset) / scale`, the output de-normalisation inverted), the units the
//! host's trainers use, so a learning rate means the same for every output. The step
//! changes `W2` and, with [`Trainable::AllLayers`], `W1` and `b1`; the output bias `b2`
//! stays as the model file had it (zero for the thesis' nets without one) and so do the
//! normalisation and the envelope. After a step the net no longer matches its model file;
//! [`Mlp::model_crc`] still names the file it started from.
//!
//! A step never panics and never leaves non-finite weights: an input, target or rate that
//! is not finite, or a gradient that overflows, leaves the net unchanged and returns `None`.

use nalgebra::SVector;

use super::{Forward, HiddenActivation, Mlp};
use crate::nn::activation::{DefaultKernel, Kernel};

/// Which weights a learning step changes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trainable {
    /// `W2` only: a linear least-mean-squares step on the hidden activations (cheap, and
    /// the loss is convex in these weights).
    OutputLayer,
    /// `W2`, `W1` and `b1`: full back-propagation.
    AllLayers,
}

impl<const I: usize, const H: usize, const O: usize> Mlp<I, H, O> {
    /// One gradient step of size `rate` towards `target` at raw input `x`, with the default
    /// kernel. Returns the loss *before* the step, or `None` (net unchanged) as the module
    /// doc says.
    pub fn learn_step(
        &mut self,
        x: &SVector<f32, I>,
        target: &SVector<f32, O>,
        rate: f32,
        trainable: Trainable,
    ) -> Option<f32> {
        self.learn_step_with::<DefaultKernel>(x, target, rate, trainable)
    }

    /// [`Self::learn_step`] with kernel `K`.
    pub fn learn_step_with<K: Kernel>(
        &mut self,
        x: &SVector<f32, I>,
        target: &SVector<f32, O>,
        rate: f32,
        trainable: Trainable,
    ) -> Option<f32> {
        let finite = |v: &[f32]| v.iter().all(|e| e.is_finite());
        let usable =
            rate.is_finite() && rate > 0.0 && finite(x.as_slice()) && finite(target.as_slice());
        if !usable {
            return None;
        }
        let Forward { hidden, output } = self.forward_with::<K>(x);
        // y_n − t_n = (y − t) / scale: the output's offset cancels.
        let error = (output - target).component_div(&self.out_scale);
        let xn = self.normalise(x);
        let loss = 0.5 * error.norm_squared();
        let w2 = self.w2();
        let w2_step = (error * hidden.transpose()) * rate;
        let hidden_step = match trainable {
            Trainable::OutputLayer => None,
            Trainable::AllLayers => {
                let slope = match self.activation {
                    HiddenActivation::Tanh => hidden.map(|h| 1.0 - h * h),
                    HiddenActivation::Sigmoid => hidden.map(|h| h * (1.0 - h)),
                };
                let delta = (w2.transpose() * error).component_mul(&slope) * rate;
                // The step of `W1`, `b1` in normalised inputs, `δ xnᵀ` and `δ`, carried
                // over to the folded weights the net keeps (`W1' = W1 diag(s)`, `b1' = b1 −
                // W1 (o∘s)`): `δ (xn∘s)ᵀ` and `δ (1 − xn·(o∘s))`.
                let (scale, shift) = self.input_normalisation();
                let xs = xn.component_mul(scale);
                Some((delta * xs.transpose(), delta * (1.0 - xn.dot(shift))))
            }
        };
        if !loss.is_finite() || !finite(w2_step.as_slice()) {
            return None;
        }
        if let Some((w1_step, b1_step)) = &hidden_step {
            if !finite(w1_step.as_slice()) || !finite(b1_step.as_slice()) {
                return None;
            }
        }
        self.step_weights(&w2_step, hidden_step.as_ref());
        Some(loss)
    }
}
