//! Training the NCTC's inverse nets from the identified model.
//!
//! As in the thesis, the identified model is the data source: [`inverse_samples`] draws
//! seeded random states and torques inside a box (the control region, intersected with the
//! identification net's envelope by the caller), asks the model for `[α̈, β̈]`, and forms
//!
//! - `n_u`: `[α̈, α, β, α̇, β̇] → u` (the torque that gives that arm acceleration);
//! - `n_CR`: `[β̈, α, β, α̇, β̇] → α̈` (the arm acceleration that goes with that pendulum
//!   acceleration; the model is affine in `u`, so for `cos β ≠ 0` this is a function).
//!
//! Drawing states over the box rather than integrating the model along one trajectory (the
//! thesis' way) covers the region the controller visits evenly, including the upright
//! states with large rates that an open-loop trajectory of an unstable pendulum never
//! revisits. Both nets are 5-20-1 tanh with an output bias, trained by the LM trainer of
//! [`crate::train`], and exported through [`ReferenceMlp::to_model_file`] with their
//! training envelopes; [`to_firmware`] turns a model file into the firmware's net, so what
//! the experiments run is what the MCU runs.

use nalgebra::DMatrix;
use neurocan_firmware::control::InverseNet;
use neurocan_shared::model::{decode, Activation, ModelFile};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use super::design::AccelerationModel;
use crate::reference::ReferenceMlp;
use crate::train::{train, Samples, SamplesError, TrainError, TrainOptions, TrainReport};

/// Hidden units of both inverse nets (the thesis' 20).
pub const HIDDEN: usize = 20;

/// A box of `[u, α, β, α̇, β̇]` to draw samples from: `(min, max)` each.
pub type SampleBox = [(f64, f64); 5];

/// Why the inverse nets could not be made.
#[derive(Debug, Error)]
pub enum InverseError {
    /// The sample box is empty or not finite in one coordinate.
    #[error("inverse-net sample box: coordinate {index} ({name}) has range [{min}, {max}]")]
    EmptyBox {
        /// Coordinate index in `[u, α, β, α̇, β̇]`.
        index: usize,
        /// Its name.
        name: &'static str,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// The identified model produced unusable samples.
    #[error("inverse-net samples for {net}: {source}")]
    Samples {
        /// `n_u` or `n_CR`.
        net: &'static str,
        /// The problem.
        source: SamplesError,
    },
    /// Training refused to start.
    #[error("training {net}: {source}")]
    Train {
        /// `n_u` or `n_CR`.
        net: &'static str,
        /// The problem.
        source: TrainError,
    },
    /// The exported model file does not decode as the firmware's net.
    #[error("model file of {net}: {message}")]
    Export {
        /// `n_u` or `n_CR`.
        net: &'static str,
        /// What failed.
        message: String,
    },
}

const BOX_NAMES: [&str; 5] = ["torque", "alpha", "beta", "alpha_rate", "beta_rate"];

/// Training and validation samples of both nets.
#[derive(Clone, Debug, PartialEq)]
pub struct InverseSamples {
    /// `n_u` training set.
    pub n_u: Samples,
    /// `n_u` validation set.
    pub n_u_validation: Samples,
    /// `n_CR` training set.
    pub n_cr: Samples,
    /// `n_CR` validation set.
    pub n_cr_validation: Samples,
}

/// Draw `count` training and `count / 4` validation samples from `model` inside `sample_box`.
pub fn inverse_samples(
    model: &impl AccelerationModel,
    sample_box: &SampleBox,
    count: usize,
    seed: u64,
) -> Result<InverseSamples, InverseError> {
    for (index, &(min, max)) in sample_box.iter().enumerate() {
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(InverseError::EmptyBox {
                index,
                name: BOX_NAMES[index],
                min,
                max,
            });
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draw = |n: usize| -> Result<(Samples, Samples), InverseError> {
        let mut u_in = DMatrix::zeros(n, 5);
        let mut u_out = DMatrix::zeros(n, 1);
        let mut cr_in = DMatrix::zeros(n, 5);
        let mut cr_out = DMatrix::zeros(n, 1);
        for k in 0..n {
            let v: [f64; 5] = core::array::from_fn(|i| {
                let (lo, hi) = sample_box[i];
                rng.random_range(lo..hi)
            });
            let x = [v[1], v[2], v[3], v[4]];
            let [arm_accel, pendulum_accel] = model.accelerations(&x, v[0]);
            for (j, s) in x.iter().enumerate() {
                u_in[(k, j + 1)] = *s;
                cr_in[(k, j + 1)] = *s;
            }
            u_in[(k, 0)] = arm_accel;
            u_out[(k, 0)] = v[0];
            cr_in[(k, 0)] = pendulum_accel;
            cr_out[(k, 0)] = arm_accel;
        }
        let samples =
            |net, i, o| Samples::new(i, o).map_err(|source| InverseError::Samples { net, source });
        Ok((
            samples("n_u", u_in, u_out)?,
            samples("n_CR", cr_in, cr_out)?,
        ))
    };
    let (n_u, n_cr) = draw(count)?;
    let (n_u_validation, n_cr_validation) = draw((count / 4).max(1))?;
    Ok(InverseSamples {
        n_u,
        n_u_validation,
        n_cr,
        n_cr_validation,
    })
}

/// A trained inverse net with its training record.
#[derive(Clone, Debug)]
pub struct TrainedInverse {
    /// The f64 net (envelope = training ranges).
    pub net: ReferenceMlp,
    /// The trainer's report.
    pub report: TrainReport,
}

/// Train one 5-20-1 net on `train_set` with `options` (LM by default).
pub fn train_inverse(
    name: &'static str,
    train_set: &Samples,
    validation: &Samples,
    options: &TrainOptions,
) -> Result<TrainedInverse, InverseError> {
    let mut net = ReferenceMlp::zeros(5, HIDDEN, 1, Activation::Tanh, true);
    let report = train(&mut net, train_set, Some(validation), options)
        .map_err(|source| InverseError::Train { net: name, source })?;
    Ok(TrainedInverse { net, report })
}

/// The firmware's net for a model file (encoded and decoded as the MCU would).
pub fn to_firmware(name: &'static str, file: &ModelFile) -> Result<InverseNet, InverseError> {
    let export = |message: String| InverseError::Export { net: name, message };
    let bytes = file.to_bytes().map_err(|e| export(e.to_string()))?;
    let view = decode(&bytes).map_err(|e| export(e.to_string()))?;
    InverseNet::from_model(&view).map_err(|e| export(e.to_string()))
}

/// Symmetric limit inside a training range: `0.95 · min(|lo|, |hi|)`.
pub fn symmetric_limit(range: (f64, f64)) -> f64 {
    0.95 * range.0.abs().min(range.1.abs())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `α̈ = 2u − α̇`, `β̈ = 10 sin β − u cos β`.
    fn toy(x: &[f64; 4], u: f64) -> [f64; 2] {
        [2.0 * u - x[2], 10.0 * x[1].sin() - u * x[1].cos()]
    }

    const BOX: SampleBox = [
        (-1.0, 1.0),
        (-1.0, 1.0),
        (-0.5, 0.5),
        (-2.0, 2.0),
        (-2.0, 2.0),
    ];

    #[test]
    fn samples_are_consistent_with_the_model() {
        let s = inverse_samples(&toy, &BOX, 50, 3).unwrap();
        for k in 0..50 {
            let x = [
                s.n_u.inputs[(k, 1)],
                s.n_u.inputs[(k, 2)],
                s.n_u.inputs[(k, 3)],
                s.n_u.inputs[(k, 4)],
            ];
            let u = s.n_u.targets[(k, 0)];
            let [aa, bb] = toy(&x, u);
            assert_eq!(s.n_u.inputs[(k, 0)], aa);
            assert_eq!(s.n_cr.inputs[(k, 0)], bb);
            assert_eq!(s.n_cr.targets[(k, 0)], aa);
        }
        assert_eq!(s.n_u_validation.len(), 12);
    }

    #[test]
    fn empty_box_is_named() {
        let mut b = BOX;
        b[3] = (1.0, 1.0);
        let err = inverse_samples(&toy, &b, 10, 1).unwrap_err();
        assert!(err.to_string().contains("alpha_rate"), "{err}");
    }

    #[test]
    fn trained_n_u_inverts_the_toy_model() {
        let s = inverse_samples(&toy, &BOX, 400, 5).unwrap();
        let options = TrainOptions {
            max_epochs: 60,
            ..TrainOptions::default()
        };
        let t = train_inverse("n_u", &s.n_u, &s.n_u_validation, &options).unwrap();
        let fw = to_firmware("n_u", &t.net.to_model_file("n_u", "test")).unwrap();
        // u = (α̈ + α̇)/2 at α̈ = 0.5, α̇ = 0.3 → 0.4.
        let u = fw
            .predict(&nalgebra::SVector::<f32, 5>::from([
                0.5, 0.0, 0.1, 0.3, 0.0,
            ]))
            .x;
        assert!((u - 0.4).abs() < 0.02, "{u}");
    }
}
