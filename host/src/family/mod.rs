//! The lecture's network family on the host: training in f64, the one rounding to a model
//! file, and a demo per kind that shows it working on the problem the lecture uses it for.
//!
//! Each kind is a module that owns its configuration, its training, its model file writer
//! and its report section (`demo`), and lists the bounds its tests hold it to:
//!
//! - [`perceptron`]: Rosenblatt's rule on a separable set (Novikoff's mistake bound) and on
//!   XOR (no convergence); the device learns the same set.
//! - [`predictor`]: the lecture's online signal predictor, a linear neuron learning by NLMS
//!   on the device while it forecasts 10 steps ahead.
//! - [`rbf`]: k-means centres, a stated width rule, least-squares output weights; function
//!   approximation and a comparison with the MLP on the Appendix E plant.
//! - [`esn`]: the lecture's echo state network (5 inputs, 75 units, spectral radius 0.7) on
//!   the Mackey–Glass series.
//! - [`competitive`], [`som`]: winner-take-all and Kohonen maps (1-D and 2-D) learning online
//!   on the device; quantisation and topographic error.
//! - [`gng`]: Fritzke's growing neural gas learning a distribution's topology.
//! - [`backprop`]: the MLP's back-propagation with momentum on XOR and a function.
//!
//! The rule every module keeps: f64 training, then `to_model_file`, the only place a trained
//! value becomes an `f32`; the file is decoded again and built into the firmware type before
//! a demo reports it (`save_model`), and device runs use the firmware types themselves.

pub mod backprop;
pub mod competitive;
pub mod data;
pub mod esn;
pub mod gng;
pub mod perceptron;
pub mod predictor;
pub mod rbf;
pub mod som;

use std::path::PathBuf;

use neurocan_shared::model::kinds::Decay;
use neurocan_shared::model::{
    decode, Activation, Affine, Interval, Layer, ModelFile, ModelView, NetworkKind,
};

use crate::demo::{DemoContext, DemoError};
use crate::report::plot::PlotError;

/// A demo step failed: `step` names it.
pub(crate) fn failed(step: &str, error: impl std::fmt::Display) -> DemoError {
    DemoError::Failed(format!("{step}: {error}"))
}

impl From<PlotError> for DemoError {
    fn from(e: PlotError) -> Self {
        DemoError::Failed(e.to_string())
    }
}

/// The path of a demo's PNG `demo-NAME-WHAT.png`, and its file name for the report.
pub(crate) fn png(ctx: &DemoContext, name: &str, what: &str) -> (PathBuf, String) {
    let file = format!("demo-{name}-{what}.png");
    (ctx.out_dir.join(&file), file)
}

/// A model file as written and checked by `save_model`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SavedModel {
    /// File name in the output folder.
    pub file: String,
    /// Bytes.
    pub len: usize,
    /// CRC-32, the model's identity.
    pub crc: u32,
}

/// Encode `model`, decode the bytes again, check them with `build` (the firmware type's
/// `from_model`), and write them as `demo-NAME.ncan`.
pub(crate) fn save_model<T, E: std::fmt::Display>(
    ctx: &DemoContext,
    name: &str,
    model: &ModelFile,
    build: impl FnOnce(&ModelView<'_>) -> Result<T, E>,
) -> Result<(SavedModel, T), DemoError> {
    let bytes = model
        .to_bytes()
        .map_err(|e| failed(&format!("{name}: model file"), e))?;
    let view = decode(&bytes).map_err(|e| failed(&format!("{name}: decode"), e))?;
    let built = build(&view).map_err(|e| failed(&format!("{name}: firmware build"), e))?;
    let file = format!("demo-{name}.ncan");
    let path = ctx.out_dir.join(&file);
    crate::fs::write_atomic(&path, &bytes).map_err(|source| DemoError::Io { path, source })?;
    Ok((
        SavedModel {
            file,
            len: bytes.len(),
            crc: view.crc,
        },
        built,
    ))
}

/// A layer of a model file.
pub(crate) fn layer(inputs: usize, outputs: usize, activation: Activation, bias: bool) -> Layer {
    Layer {
        inputs: inputs as u16,
        outputs: outputs as u16,
        activation,
        bias,
    }
}

/// A model file of `kind` with identity input and output maps and the envelope `[lo, hi]`
/// on every input; the weights are already rounded (each kind's `to_model_file` does it).
pub(crate) fn identity_file(
    kind: NetworkKind,
    name: &str,
    provenance: &str,
    layers: Vec<Layer>,
    envelope: (f32, f32),
    params: &[f32],
    weights: Vec<f32>,
) -> ModelFile {
    let inputs = layers.first().map_or(0, |l| usize::from(l.inputs));
    let outputs = layers.last().map_or(0, |l| usize::from(l.outputs));
    ModelFile {
        format_version: neurocan_shared::model::FORMAT_VERSION,
        kind,
        name: name.to_owned(),
        provenance: provenance.to_owned(),
        layers,
        input_norm: vec![Affine::IDENTITY; inputs],
        output_denorm: vec![Affine::IDENTITY; outputs],
        envelope: vec![
            Interval {
                min: envelope.0,
                max: envelope.1,
            };
            inputs
        ],
        params: params.to_vec(),
        input_signals: String::new(),
        output_signals: String::new(),
        weights,
    }
}

/// Mean Euclidean distance from each point to its nearest prototype (the quantisation error).
pub fn quantisation_error(points: &[(f64, f64)], prototypes: &[(f64, f64)]) -> f64 {
    let sum: f64 = points
        .iter()
        .map(|&p| {
            prototypes
                .iter()
                .map(|&w| distance(p, w))
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    sum / points.len().max(1) as f64
}

/// The decaying schedule of the device (`neurocan_firmware::nn::prototypes::Schedule`) in
/// f64: `initial · (final/initial)^(t/steps)` for `t < steps`, then `final`.
pub fn decay(schedule: Decay, steps: u32, t: u32) -> f64 {
    let (a, b) = (f64::from(schedule.initial), f64::from(schedule.final_value));
    if t >= steps {
        b
    } else {
        a * (b / a).powf(f64::from(t) / f64::from(steps.max(1)))
    }
}

/// Euclidean distance in the plane.
pub fn distance(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// The mean distance from a uniform point of a unit square to its centre,
/// `(√2 + ln(1 + √2)) / 6 ≈ 0.3826`: the quantisation error of the square-lattice quantiser
/// with one cell of side 1 (scale by the side for other cells).
pub fn square_cell_mean_distance() -> f64 {
    let root2 = std::f64::consts::SQRT_2;
    (root2 + (1.0 + root2).ln()) / 6.0
}

/// Additional description of a family model for `neurocan model inspect` (derived figures
/// such as the reservoir's measured spectral radius), or `None` for other kinds.
pub fn describe(view: &ModelView<'_>) -> Option<String> {
    match view.header.kind {
        NetworkKind::EchoState => esn::describe(view),
        NetworkKind::GrowingNeuralGas => gng::describe(view),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_cell_constant_matches_a_numerical_mean() {
        // Midpoint rule over the unit square: the closed form must agree to 1e-6.
        let n = 1000;
        let mut sum = 0.0;
        for i in 0..n {
            for j in 0..n {
                let x = (i as f64 + 0.5) / n as f64 - 0.5;
                let y = (j as f64 + 0.5) / n as f64 - 0.5;
                sum += x.hypot(y);
            }
        }
        let numeric = sum / (n * n) as f64;
        assert!(
            (numeric - square_cell_mean_distance()).abs() < 1e-6,
            "{numeric}"
        );
    }
}
