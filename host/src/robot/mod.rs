//! The robot-arm toolchain: kinematics checks, learned and adaptive inverse kinematics, head
//! stabilisation, motion planning, movement primitives and the chain that joins them, one
//! `neurocan demo NAME` each.
//!
//! The parts are the product's own: kinematics from `neurocan_shared::kinematics`, nets
//! trained by [`crate::train`] on [`crate::reference::ReferenceMlp`] and exported to model
//! files, then run as the firmware's `Mlp`; movement primitives learned here and exported as
//! `movement-primitive` model files, then rolled out by the firmware's
//! `robot::dmp::MovementPrimitive`; the adaptive loop is the firmware's
//! `robot::differential_ik`, which the QEMU image also runs.
//!
//! - [`config`]: every tunable, with the full and the quick (`cargo xtask train`) values.
//! - [`kinematics`], [`learned_ik`], [`adaptive_ik`], [`head`], [`plan`], [`dmp`],
//!   [`chain`]: one demo each, each with a `run` that returns its figures (tests check them
//!   against stated bounds) and a `demo` that writes the report section and PNGs.
//! - [`plot`]: heat maps and workspace drawings.
//!
//! Every random choice derives from the demo's seed; the figures a demo prints are measured,
//! its planning and training times are wall-clock and vary.

pub mod adaptive_ik;
pub mod chain;
pub mod config;
pub mod dmp;
pub mod head;
pub mod kinematics;
pub mod learned_ik;
pub mod plan;
pub mod plot;

use std::path::Path;
use std::time::{Duration, Instant};

use neurocan_firmware::nn::Mlp;
use neurocan_shared::model::{decode, Activation, ModelFile};

use crate::demo::DemoError;
use crate::reference::ReferenceMlp;
use crate::train::{self, Init, Samples, TrainOptions, TrainReport};

/// A demo failure at `step`, with its cause.
pub(crate) fn failure(step: &str, cause: impl std::fmt::Display) -> DemoError {
    DemoError::Failed(format!("{step}: {cause}"))
}

/// The firmware net for a model file, encoded and decoded as the device would.
pub fn firmware_mlp<const I: usize, const H: usize, const O: usize>(
    file: &ModelFile,
) -> Result<Mlp<I, H, O>, String> {
    let bytes = file.to_bytes().map_err(|e| e.to_string())?;
    let view = decode(&bytes).map_err(|e| e.to_string())?;
    Mlp::from_model(&view).map_err(|e| e.to_string())
}

/// A net trained by [`train_split`].
#[derive(Clone, Debug)]
pub struct Trained {
    /// The f64 net.
    pub net: ReferenceMlp,
    /// The trainer's report.
    pub report: TrainReport,
    /// Wall time of the training.
    pub time: Duration,
}

/// Train an `I-hidden-O` tanh MLP with an output bias by Levenberg–Marquardt
/// (Nguyen–Widrow start, early stopping after 10 epochs without a better validation loss)
/// on `samples`, the last `validation_share` of them held out. `what` names the net in an
/// error.
pub fn train_split(
    what: &str,
    samples: &Samples,
    validation_share: f64,
    hidden: usize,
    max_epochs: usize,
    restarts: usize,
    seed: u64,
) -> Result<Trained, DemoError> {
    let validation = ((samples.len() as f64) * validation_share).round() as usize;
    let train_count = samples.len().saturating_sub(validation);
    let mut net = ReferenceMlp::zeros(
        samples.inputs.ncols(),
        hidden,
        samples.targets.ncols(),
        Activation::Tanh,
        true,
    );
    let options = TrainOptions {
        init: Init::NguyenWidrow,
        max_epochs,
        max_validation_fails: 10,
        restarts,
        seed,
        ..TrainOptions::default()
    };
    let started = Instant::now();
    let report = train::train(
        &mut net,
        &samples.rows(0, train_count),
        Some(&samples.rows(train_count, validation)),
        &options,
    )
    .map_err(|e| failure(&format!("{what}: training"), e))?;
    Ok(Trained {
        net,
        report,
        time: started.elapsed(),
    })
}

/// Write `file` as `dir/name`.
pub(crate) fn write_model(dir: &Path, name: &str, file: &ModelFile) -> Result<(), DemoError> {
    let path = dir.join(name);
    let bytes = file
        .to_bytes()
        .map_err(|e| failure(&format!("encode {name}"), e))?;
    crate::fs::write_atomic(&path, &bytes).map_err(|source| DemoError::Io { path, source })
}

/// Mean, maximum and 95th percentile of `values` (zeros for none).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    /// Mean.
    pub mean: f64,
    /// Largest value.
    pub max: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    /// Root mean square.
    pub rms: f64,
}

impl Spread {
    /// The spread of `values`.
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self {
                mean: 0.0,
                max: 0.0,
                p95: 0.0,
                rms: 0.0,
            };
        }
        let n = values.len() as f64;
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let rank = ((0.95 * n).ceil() as usize).clamp(1, sorted.len()) - 1;
        Self {
            mean: values.iter().sum::<f64>() / n,
            max: sorted[sorted.len() - 1],
            p95: sorted[rank],
            rms: (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_a_known_list() {
        let values: Vec<f64> = (1..=20).map(f64::from).collect();
        let s = Spread::of(&values);
        assert_eq!(s.mean, 10.5);
        assert_eq!(s.max, 20.0);
        assert_eq!(s.p95, 19.0);
        assert!((s.rms - (2870.0f64 / 20.0).sqrt()).abs() < 1e-12);
        assert_eq!(Spread::of(&[]).max, 0.0);
    }
}
