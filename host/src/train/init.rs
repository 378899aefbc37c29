//! Initial weights: the thesis' input-range scaling and Nguyen–Widrow, both seeded.
//!
//! Both first set the net's input normalisation to map each input's training range onto
//! `[-1, 1]` and its output de-normalisation to the targets' range, then draw the hidden
//! layer for those normalised inputs. Folding the affine normalisation into `W1, b1` gives
//! exactly the thesis' scaling of raw inputs (eqs. 14–20), so nothing is lost by it.
//!
//! - [`Init::InputScaled`] (thesis, Section II): every hidden pre-activation
//!   `z_j = w_j·x + b_j` stays inside `[-0.7, 0.7]` over the whole input box, the nearly
//!   linear part of tanh. Each `w_j` has a random direction and `Σ_i |w_ji| Δx_i = 0.7 ρ_j`
//!   with `ρ_j ∈ [0.5, 1]`; the bias centres the range and shifts it by at most `0.7 (1 − ρ_j)`.
//! - [`Init::NguyenWidrow`] (Nguyen & Widrow 1990): random directions of norm
//!   `0.7 H^(1/I)`, biases uniform in `±` that norm, so the hidden units tile the input box.
//!
//! Output weights are uniform in `[-0.5, 0.5]`, output biases zero. Without an output bias
//! the output de-normalisation has zero offset (a symmetric scale), so a net that is told
//! to have no output bias really has none.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::Samples;
use crate::reference::{ReferenceMlp, Scaling};

/// How to start training.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    /// Thesis: hidden pre-activations kept inside ±0.7 over the input ranges.
    InputScaled,
    /// Nguyen–Widrow.
    NguyenWidrow,
    /// Keep the net's weights and normalisation (warm start from a previous cycle).
    Keep,
}

impl Init {
    /// The name as written in configs (`input-scaled`, `nguyen-widrow`, `keep`).
    pub fn name(self) -> &'static str {
        match self {
            Self::InputScaled => "input-scaled",
            Self::NguyenWidrow => "nguyen-widrow",
            Self::Keep => "keep",
        }
    }
}

impl std::fmt::Display for Init {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The half-width of the nearly linear part of tanh the thesis keeps pre-activations in.
pub const LINEAR_ZONE: f64 = 0.7;

/// Set normalisation and envelope from `samples`, then draw weights as `init` says (does
/// nothing for [`Init::Keep`] but widen the envelope).
pub fn initialise(net: &mut ReferenceMlp, samples: &Samples, init: Init, seed: u64) {
    let ranges = samples.input_ranges();
    if init == Init::Keep {
        for (env, (lo, hi)) in net.envelope.iter_mut().zip(&ranges) {
            *env = (env.0.min(*lo), env.1.max(*hi));
        }
        return;
    }
    net.envelope = ranges.clone();
    net.input_norm = ranges
        .iter()
        .map(|&(lo, hi)| Scaling::to_unit_range(lo, hi))
        .collect();
    net.output_denorm = samples
        .target_ranges()
        .iter()
        .map(|&(lo, hi)| {
            if net.output_bias {
                // De-normalisation is y = y_n · scale + offset: the inverse of the unit map.
                let half = 0.5 * (hi - lo);
                if half > 0.0 && half.is_finite() {
                    Scaling {
                        offset: 0.5 * (hi + lo),
                        scale: half,
                    }
                } else {
                    Scaling::IDENTITY
                }
            } else {
                let peak = lo.abs().max(hi.abs());
                if peak > 0.0 && peak.is_finite() {
                    Scaling {
                        offset: 0.0,
                        scale: peak,
                    }
                } else {
                    Scaling::IDENTITY
                }
            }
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (i, h) = (net.inputs(), net.hidden());
    // Normalised input box: each input's normalised min and max (±1 unless degenerate).
    let boxes: Vec<(f64, f64)> = ranges
        .iter()
        .zip(&net.input_norm)
        .map(|(&(lo, hi), s)| ((lo - s.offset) * s.scale, (hi - s.offset) * s.scale))
        .collect();
    match init {
        Init::InputScaled => {
            for j in 0..h {
                let dir: Vec<f64> = (0..i).map(|_| rng.random_range(-1.0..1.0)).collect();
                let rho = rng.random_range(0.5..1.0);
                let shift = rng.random_range(-1.0..1.0) * LINEAR_ZONE * (1.0 - rho);
                let spread: f64 = dir
                    .iter()
                    .zip(&boxes)
                    .map(|(w, (lo, hi))| w.abs() * 0.5 * (hi - lo))
                    .sum();
                let gain = if spread > 0.0 {
                    LINEAR_ZONE * rho / spread
                } else {
                    0.0
                };
                let mut centre = 0.0;
                for (c, w) in dir.iter().enumerate() {
                    net.w1[(j, c)] = w * gain;
                    centre += w * gain * 0.5 * (boxes[c].0 + boxes[c].1);
                }
                net.b1[j] = shift - centre;
            }
        }
        Init::NguyenWidrow => {
            let beta = 0.7 * (h as f64).powf(1.0 / i.max(1) as f64);
            for j in 0..h {
                let dir: Vec<f64> = (0..i).map(|_| rng.random_range(-1.0..1.0)).collect();
                let norm = dir.iter().map(|w| w * w).sum::<f64>().sqrt();
                for (c, w) in dir.iter().enumerate() {
                    net.w1[(j, c)] = if norm > 0.0 { beta * w / norm } else { 0.0 };
                }
                net.b1[j] = rng.random_range(-beta..beta);
            }
        }
        Init::Keep => {}
    }
    for v in net.w2.iter_mut() {
        *v = rng.random_range(-0.5..0.5);
    }
    net.b2.fill(0.0);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::jacobian::normalised_inputs;
    use nalgebra::DMatrix;
    use neurocan_shared::model::Activation;

    #[test]
    fn input_scaled_keeps_every_pre_activation_inside_the_linear_zone() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let inputs = DMatrix::from_fn(300, 5, |_, c| {
            rng.random_range(-10.0..30.0) * (c as f64 + 1.0)
        });
        let targets = DMatrix::from_fn(300, 2, |k, _| inputs[(k, 0)]);
        let samples = Samples::new(inputs, targets).unwrap();
        let mut net = ReferenceMlp::zeros(5, 40, 2, Activation::Tanh, false);
        initialise(&mut net, &samples, Init::InputScaled, 1);
        let x1 = normalised_inputs(&net, &samples);
        let mut w1b = DMatrix::zeros(40, 6);
        w1b.view_mut((0, 0), (40, 5)).copy_from(&net.w1);
        w1b.set_column(5, &net.b1);
        let z = x1 * w1b.transpose();
        let peak = z.amax();
        assert!(peak <= LINEAR_ZONE + 1e-12, "largest |z| {peak}");
        assert!(peak > 0.3, "weights so small the net starts dead: {peak}");
        // No output bias: symmetric output scaling.
        assert!(net.output_denorm.iter().all(|s| s.offset == 0.0));
    }

    #[test]
    fn nguyen_widrow_has_the_documented_norm_and_is_seeded() {
        let inputs = DMatrix::from_fn(50, 5, |k, c| (k * (c + 1)) as f64);
        let targets = DMatrix::from_fn(50, 2, |k, _| k as f64);
        let samples = Samples::new(inputs, targets).unwrap();
        let mut a = ReferenceMlp::zeros(5, 40, 2, Activation::Tanh, false);
        let mut b = a.clone();
        initialise(&mut a, &samples, Init::NguyenWidrow, 9);
        initialise(&mut b, &samples, Init::NguyenWidrow, 9);
        assert_eq!(a, b);
        let beta = 0.7 * 40f64.powf(0.2);
        for row in a.w1.row_iter() {
            assert!((row.norm() - beta).abs() < 1e-12);
        }
    }
}
