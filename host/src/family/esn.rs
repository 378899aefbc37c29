//! Echo state networks (Jaeger 2001) in the lecture's configuration, trained offline: input
//! dimension 5, a reservoir of 75 units with spectral radius 0.7, no feedback connections,
//! a linear read-out "that minimizes the MSE" (ridge regression).
//!
//! The reservoir is sparse and seeded: each unit takes `connectivity` inputs from distinct
//! random units, weights uniform on `[−1, 1]`, the matrix then scaled to the target spectral
//! radius (eigenvalues from nalgebra's real Schur form). Input weights are uniform on
//! `[−s, s]`, biases on `[−0.2, 0.2]`. Every weight is rounded to f32 *before* the read-out
//! is trained, so the read-out fits the reservoir the device runs; the model file's
//! `spectral_radius` is the radius of that rounded matrix, measured in f64.
//!
//! The demo predicts the Mackey–Glass series (τ = 17, one sample per time unit) from the
//! taps `x(n), x(n−6), …, x(n−24)`, directly at the horizons 1, 6, 12, 24, 48 and 84 (six
//! outputs), and reports the NRMSE `sqrt(mean((ŷ − x)²) / var(x))` of each on a held-out
//! stretch, for the f64 net and for the firmware's f32 `EchoState<5, 75, 6, 10>`.

use nalgebra::{DMatrix, DVector, SVector};
use neurocan_firmware::nn::{EchoState, Exact};
use neurocan_shared::model::kinds::EchoStateParams;
use neurocan_shared::model::{Activation, ModelFile, ModelView, NetworkKind};

use super::data::{MackeyGlass, Rng};
use super::rbf::{output_scaling, range_of};
use super::{failed, identity_file, layer, png, save_model};
use crate::demo::{DemoContext, DemoError};
use crate::reference::{interval, Scaling};
use crate::report::plot::{self, Panel, Series};
use crate::report::{num, Section};

/// Inputs: the taps of [`TAP_DELAYS`].
pub const INPUTS: usize = 5;
/// Reservoir units.
pub const UNITS: usize = 75;
/// Forecast horizons, one output each.
pub const HORIZONS: [usize; 6] = [1, 6, 12, 24, 48, 84];
/// Outputs.
pub const OUTPUTS: usize = HORIZONS.len();
/// Connections per reservoir unit (the firmware type's capacity).
pub const CONNECTIVITY: usize = 10;
/// Delays of the input taps.
pub const TAP_DELAYS: [usize; INPUTS] = [0, 6, 12, 18, 24];

/// The firmware type the demo runs.
pub type DeviceEsn = EchoState<INPUTS, UNITS, OUTPUTS, CONNECTIVITY>;

/// The demo's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Target spectral radius.
    pub spectral_radius: f64,
    /// Leak rate `a`.
    pub leak_rate: f64,
    /// Input weights uniform on `[−s, s]`.
    pub input_scaling: f64,
    /// Ridge regularisation `λ` of the read-out (normalised units).
    pub ridge: f64,
    /// Steps discarded after the zero state.
    pub washout: usize,
    /// Training steps after the washout.
    pub train: usize,
    /// Test steps after training.
    pub test: usize,
}

impl Config {
    /// Quick or full.
    pub fn new(quick: bool) -> Self {
        Self {
            spectral_radius: 0.7,
            leak_rate: 1.0,
            input_scaling: 0.5,
            ridge: 1e-6,
            washout: 100,
            train: if quick { 1500 } else { 4000 },
            test: if quick { 500 } else { 1000 },
        }
    }
}

/// The largest eigenvalue modulus of a square matrix (`NaN` if the Schur iteration fails).
pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    nalgebra::linalg::Schur::try_new(m.clone(), 1e-13, 100_000).map_or(f64::NAN, |s| {
        s.complex_eigenvalues()
            .iter()
            .map(|c| c.norm())
            .fold(0.0, f64::max)
    })
}

/// An echo state network in f64 (weights already rounded to f32 values where stated).
#[derive(Clone, Debug, PartialEq)]
pub struct EsnNet {
    /// Input weights `N × I`.
    pub w_in: DMatrix<f64>,
    /// Input biases.
    pub b_in: DVector<f64>,
    /// Reservoir `N × N`.
    pub w: DMatrix<f64>,
    /// Read-out `O × N`.
    pub w_out: DMatrix<f64>,
    /// Read-out biases.
    pub b_out: DVector<f64>,
    /// Leak rate.
    pub leak_rate: f64,
    /// The spectral radius of `w`, measured.
    pub spectral_radius: f64,
    /// Input scaling the weights were drawn with.
    pub input_scaling: f64,
    /// Washout.
    pub washout: usize,
    /// Input normalisation.
    pub input_norm: Vec<Scaling>,
    /// Output de-normalisation.
    pub output_denorm: Vec<Scaling>,
    /// Training envelope.
    pub envelope: Vec<(f64, f64)>,
}

fn round32(v: f64) -> f64 {
    f64::from(v as f32)
}

impl EsnNet {
    /// A seeded reservoir of the configured radius with an untrained (zero) read-out, every
    /// weight rounded to an f32 value.
    pub fn reservoir(config: &Config, rng: &mut Rng) -> Self {
        let mut w = DMatrix::zeros(UNITS, UNITS);
        for row in 0..UNITS {
            let columns = rng.permutation(UNITS);
            for &c in columns.iter().take(CONNECTIVITY) {
                w[(row, c)] = rng.uniform(-1.0, 1.0);
            }
        }
        let raw = spectral_radius(&w);
        let w = (w * (config.spectral_radius / raw)).map(round32);
        let w_in = DMatrix::from_fn(UNITS, INPUTS, |_, _| {
            round32(rng.uniform(-config.input_scaling, config.input_scaling))
        });
        let b_in = DVector::from_fn(UNITS, |_, _| round32(rng.uniform(-0.2, 0.2)));
        Self {
            spectral_radius: spectral_radius(&w),
            w_in,
            b_in,
            w,
            w_out: DMatrix::zeros(OUTPUTS, UNITS),
            b_out: DVector::zeros(OUTPUTS),
            leak_rate: round32(config.leak_rate),
            input_scaling: config.input_scaling,
            washout: config.washout,
            input_norm: vec![Scaling::IDENTITY; INPUTS],
            output_denorm: vec![Scaling::IDENTITY; OUTPUTS],
            envelope: vec![(f64::from(f32::MIN), f64::from(f32::MAX)); INPUTS],
        }
    }

    /// The next state from state `x` and raw input `u`.
    pub fn next_state(&self, x: &DVector<f64>, u: &[f64]) -> DVector<f64> {
        let un = DVector::from_iterator(
            u.len(),
            u.iter()
                .zip(&self.input_norm)
                .map(|(v, s)| (v - s.offset) * s.scale),
        );
        let pre = &self.w_in * un + &self.b_in + &self.w * x;
        let a = self.leak_rate;
        x * (1.0 - a) + pre.map(f64::tanh) * a
    }

    /// Raw outputs for state `x`.
    pub fn output(&self, x: &DVector<f64>) -> Vec<f64> {
        let yn = &self.w_out * x + &self.b_out;
        yn.iter()
            .zip(&self.output_denorm)
            .map(|(y, s)| y * s.scale + s.offset)
            .collect()
    }

    /// The states for an input sequence from the zero state.
    pub fn states(&self, inputs: &[[f64; INPUTS]]) -> Vec<DVector<f64>> {
        let mut x = DVector::zeros(UNITS);
        inputs
            .iter()
            .map(|u| {
                x = self.next_state(&x, u);
                x.clone()
            })
            .collect()
    }

    /// Ridge regression of the read-out on `states[rows]` against `targets[rows]` (raw
    /// units, normalised here): `[W_out b_out] = Y Xᵀ (X Xᵀ + λ I)⁻¹`, `X` the states with a
    /// row of ones.
    pub fn fit_readout(
        &mut self,
        states: &[DVector<f64>],
        targets: &[[f64; OUTPUTS]],
        rows: std::ops::Range<usize>,
        ridge: f64,
    ) -> Result<(), String> {
        let n = rows.len();
        let x = DMatrix::from_fn(UNITS + 1, n, |r, c| {
            if r == UNITS {
                1.0
            } else {
                states[rows.start + c][r]
            }
        });
        let y = DMatrix::from_fn(OUTPUTS, n, |r, c| {
            let s = self.output_denorm[r];
            (targets[rows.start + c][r] - s.offset) / s.scale
        });
        let gram = &x * x.transpose() + DMatrix::identity(UNITS + 1, UNITS + 1) * ridge;
        let chol = gram.cholesky().ok_or_else(|| {
            "the read-out's normal equations are not positive definite".to_owned()
        })?;
        let solution = chol.solve(&(&x * y.transpose())).transpose();
        self.w_out = solution.columns(0, UNITS).map(round32);
        self.b_out = solution.column(UNITS).map(round32);
        Ok(())
    }

    /// The model file (every value rounded to f32 here; the reservoir already is).
    pub fn to_model_file(&self, name: &str, provenance: &str) -> ModelFile {
        let rows = |m: &DMatrix<f64>| -> Vec<f32> {
            m.row_iter()
                .flat_map(|r| r.iter().map(|&v| v as f32).collect::<Vec<_>>())
                .collect()
        };
        let mut weights = rows(&self.w_in);
        weights.extend(self.b_in.iter().map(|&v| v as f32));
        weights.extend(rows(&self.w));
        weights.extend(rows(&self.w_out));
        weights.extend(self.b_out.iter().map(|&v| v as f32));
        let params = EchoStateParams {
            spectral_radius: self.spectral_radius as f32,
            leak_rate: self.leak_rate as f32,
            input_scaling: self.input_scaling as f32,
            connectivity: CONNECTIVITY as u16,
            washout: self.washout as u32,
        };
        ModelFile {
            input_norm: self.input_norm.iter().map(Scaling::to_affine).collect(),
            output_denorm: self.output_denorm.iter().map(Scaling::to_affine).collect(),
            envelope: self.envelope.iter().copied().map(interval).collect(),
            ..identity_file(
                NetworkKind::EchoState,
                name,
                provenance,
                vec![
                    layer(INPUTS, UNITS, Activation::Linear, true),
                    layer(UNITS, UNITS, Activation::Tanh, false),
                    layer(UNITS, OUTPUTS, Activation::Linear, true),
                ],
                (0.0, 0.0),
                &params.to_params(),
                weights,
            )
        }
    }
}

/// The input taps and the targets at every horizon, for each time `n` that has both.
pub fn embed(series: &[f64]) -> (Vec<[f64; INPUTS]>, Vec<[f64; OUTPUTS]>) {
    let first = TAP_DELAYS[INPUTS - 1];
    let last_horizon = HORIZONS[OUTPUTS - 1];
    let mut inputs = Vec::new();
    let mut targets = Vec::new();
    for n in first..series.len().saturating_sub(last_horizon) {
        inputs.push(TAP_DELAYS.map(|d| series[n - d]));
        targets.push(HORIZONS.map(|h| series[n + h]));
    }
    (inputs, targets)
}

/// `sqrt(mean((ŷ − y)²) / var(y))` per output over `rows`.
pub fn nrmse(
    predicted: &[[f64; OUTPUTS]],
    targets: &[[f64; OUTPUTS]],
    rows: std::ops::Range<usize>,
) -> [f64; OUTPUTS] {
    let n = rows.len().max(1) as f64;
    let mut out = [0.0; OUTPUTS];
    for (k, slot) in out.iter_mut().enumerate() {
        let mean = rows.clone().map(|r| targets[r][k]).sum::<f64>() / n;
        let var = rows
            .clone()
            .map(|r| (targets[r][k] - mean).powi(2))
            .sum::<f64>()
            / n;
        let mse = rows
            .clone()
            .map(|r| (predicted[r][k] - targets[r][k]).powi(2))
            .sum::<f64>()
            / n;
        *slot = (mse / var).sqrt();
    }
    out
}

/// The least-squares linear predictor of the same taps (plus a constant), per horizon,
/// trained on `train` rows: the baseline a reservoir has to beat.
pub fn linear_baseline(
    inputs: &[[f64; INPUTS]],
    targets: &[[f64; OUTPUTS]],
    train: std::ops::Range<usize>,
) -> Vec<[f64; OUTPUTS]> {
    let a = DMatrix::from_fn(train.len(), INPUTS + 1, |r, c| {
        if c == INPUTS {
            1.0
        } else {
            inputs[train.start + r][c]
        }
    });
    let y = DMatrix::from_fn(train.len(), OUTPUTS, |r, c| targets[train.start + r][c]);
    let svd = a.svd(true, true);
    let w = svd
        .solve(&y, 1e-12)
        .unwrap_or_else(|_| DMatrix::zeros(INPUTS + 1, OUTPUTS));
    inputs
        .iter()
        .map(|u| {
            let mut row = [0.0; OUTPUTS];
            for (k, slot) in row.iter_mut().enumerate() {
                *slot = w[(INPUTS, k)] + (0..INPUTS).map(|i| w[(i, k)] * u[i]).sum::<f64>();
            }
            row
        })
        .collect()
}

/// Everything the demo measures.
#[derive(Clone, Debug, PartialEq)]
pub struct Results {
    /// The trained net.
    pub net: EsnNet,
    /// The inputs and targets of every time step.
    pub inputs: Vec<[f64; INPUTS]>,
    /// Targets.
    pub targets: Vec<[f64; OUTPUTS]>,
    /// The f64 net's outputs.
    pub host: Vec<[f64; OUTPUTS]>,
    /// The firmware's f32 outputs, from the model file.
    pub device: Vec<[f64; OUTPUTS]>,
    /// Test rows.
    pub test: std::ops::Range<usize>,
    /// NRMSE on the test rows: f64 net, firmware, linear taps, persistence.
    pub nrmse: [[f64; OUTPUTS]; 4],
    /// The model file.
    pub file: ModelFile,
}

/// Build a firmware ESN from a model file.
pub fn device(file: &ModelFile) -> Result<DeviceEsn, String> {
    let bytes = file.to_bytes().map_err(|e| e.to_string())?;
    let view = neurocan_shared::model::decode(&bytes).map_err(|e| e.to_string())?;
    DeviceEsn::from_model(&view).map_err(|e| e.to_string())
}

/// Train on the Mackey–Glass series and evaluate (no files).
pub fn run(config: &Config, seed: u64) -> Result<Results, String> {
    let len = TAP_DELAYS[INPUTS - 1] + config.washout + config.train + config.test + 84 + 1;
    let series = MackeyGlass::default().series(len);
    let (inputs, targets) = embed(&series);
    let train = config.washout..config.washout + config.train;
    let test = train.end..(train.end + config.test).min(inputs.len());
    let mut net = EsnNet::reservoir(config, &mut Rng::new(seed, 40));
    let (lo, hi) = range_of(series.iter().copied());
    net.input_norm = vec![Scaling::to_unit_range(lo, hi); INPUTS];
    net.output_denorm = vec![output_scaling(lo, hi); OUTPUTS];
    net.envelope = vec![(lo, hi); INPUTS];
    let states = net.states(&inputs);
    net.fit_readout(&states, &targets, train.clone(), config.ridge)?;
    let host: Vec<[f64; OUTPUTS]> = states
        .iter()
        .map(|x| {
            let y = net.output(x);
            std::array::from_fn(|k| y[k])
        })
        .collect();
    let file = net.to_model_file(
        "mackey-glass-esn-5-75-6",
        &format!(
            "neurocan demo esn: Mackey-Glass tau 17, taps {TAP_DELAYS:?}, horizons \
             {HORIZONS:?}; reservoir seed {seed}, {CONNECTIVITY} connections per unit, \
             ridge {}, {} training steps after a washout of {}",
            config.ridge, config.train, config.washout
        ),
    );
    let mut esn = device(&file)?;
    let device: Vec<[f64; OUTPUTS]> = inputs
        .iter()
        .map(|u| {
            let y = esn.step_with::<Exact>(&SVector::from(u.map(|v| v as f32)));
            std::array::from_fn(|k| f64::from(y[k]))
        })
        .collect();
    let linear = linear_baseline(&inputs, &targets, train);
    let persistence: Vec<[f64; OUTPUTS]> = inputs.iter().map(|u| [u[0]; OUTPUTS]).collect();
    let nrmse = [
        nrmse(&host, &targets, test.clone()),
        nrmse(&device, &targets, test.clone()),
        nrmse(&linear, &targets, test.clone()),
        nrmse(&persistence, &targets, test.clone()),
    ];
    Ok(Results {
        net,
        inputs,
        targets,
        host,
        device,
        test,
        nrmse,
        file,
    })
}

/// What `neurocan model inspect` adds for an echo state file: the stored reservoir's
/// connections and its spectral radius measured in f64.
pub fn describe(view: &ModelView<'_>) -> Option<String> {
    let layer = view.header.layers.get(1)?;
    let n = usize::from(layer.inputs);
    let (w, _) = view.layer_weights(1)?;
    let m = DMatrix::from_row_iterator(n, n, w.iter().map(f64::from));
    let connections = m.iter().filter(|v| **v != 0.0).count();
    let params = EchoStateParams::from_params(&view.header.params).ok()?;
    Some(format!(
        "reservoir:   {n} units, {connections} connections ({} per unit at most), spectral \
         radius of the stored matrix {:.6} (param {:.6})\n",
        params.connectivity,
        spectral_radius(&m),
        params.spectral_radius
    ))
}

/// `neurocan demo esn`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = Config::new(ctx.quick);
    let r = run(&config, ctx.seed).map_err(|e| failed("esn", e))?;
    let (saved, esn) = save_model(ctx, "esn", &r.file, DeviceEsn::from_model)?;
    let mut s = Section::new("Echo state network (Mackey–Glass τ = 17)");
    let measured = format!("{:.6}", r.net.spectral_radius);
    s.paragraph(format!(
        "The lecture's configuration: {INPUTS} inputs (the taps x(n − d), d ∈ {TAP_DELAYS:?}), \
         {UNITS} reservoir units, spectral radius {} (measured on the f32 matrix: {}), {} of \
         {} possible connections ({CONNECTIVITY} per unit), leak rate {}, input weights on \
         [−{}, {}], no feedback. Read-out by ridge regression (λ = {}) on {} steps after a \
         washout of {}; tested on the next {} steps. Outputs: x(n + h) for h ∈ {HORIZONS:?}. \
         NRMSE = sqrt(MSE / var).",
        config.spectral_radius,
        measured,
        esn.connections(),
        UNITS * UNITS,
        config.leak_rate,
        config.input_scaling,
        config.input_scaling,
        config.ridge,
        config.train,
        config.washout,
        r.test.len(),
    ));
    let names = [
        "ESN (f64)",
        "ESN firmware `EchoState<5,75,6,10>` (f32)",
        "linear, same taps",
        "persistence x(n)",
    ];
    let rows: Vec<Vec<String>> = names
        .iter()
        .zip(&r.nrmse)
        .map(|(name, errors)| {
            std::iter::once(name.to_string())
                .chain(errors.iter().map(|e| num(*e)))
                .collect()
        })
        .collect();
    let header: Vec<String> = std::iter::once("NRMSE at horizon".to_string())
        .chain(HORIZONS.iter().map(|h| h.to_string()))
        .collect();
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    s.table(&header, &rows);
    s.paragraph(format!(
        "Model file `{}`: {} bytes (the reservoir stored densely, {} weights), CRC {:#010x}.",
        saved.file,
        saved.len,
        r.file.weights.len(),
        saved.crc
    ));
    let test: Vec<usize> = r.test.clone().take(300).collect();
    let t: Vec<f64> = test.iter().map(|&n| n as f64).collect();
    let series =
        |k: usize, v: &[[f64; OUTPUTS]]| -> Vec<f64> { test.iter().map(|&n| v[n][k]).collect() };
    let last = OUTPUTS - 1;
    let horizons: Vec<f64> = HORIZONS.iter().map(|&h| h as f64).collect();
    let errors: Vec<Vec<f64>> = r.nrmse.iter().map(|e| e.to_vec()).collect();
    let (path, file) = png(ctx, "esn", "mackey-glass");
    let (truth1, dev1) = (series(0, &r.targets), series(0, &r.device));
    let (truth84, dev84) = (series(last, &r.targets), series(last, &r.device));
    plot::draw(
        &path,
        &[
            Panel {
                title: "test stretch: x(n + 1) and the device's forecast".into(),
                x_label: "n".into(),
                y_label: "x".into(),
                log_y: false,
                series: vec![
                    Series::solid("x(n + 1)", &t, &truth1),
                    Series::dashed("ESN, f32", &t, &dev1),
                ],
            },
            Panel {
                title: "test stretch: x(n + 84) and the device's forecast".into(),
                x_label: "n".into(),
                y_label: "x".into(),
                log_y: false,
                series: vec![
                    Series::solid("x(n + 84)", &t, &truth84),
                    Series::dashed("ESN, f32", &t, &dev84),
                ],
            },
            Panel {
                title: "NRMSE over the prediction horizon".into(),
                x_label: "horizon h".into(),
                y_label: "NRMSE".into(),
                log_y: true,
                series: names
                    .iter()
                    .zip(&errors)
                    .map(|(n, e)| Series::solid(n.replace('`', ""), &horizons, e))
                    .collect(),
            },
        ],
        900,
        300,
    )?;
    s.figure(
        file,
        "ESN on Mackey–Glass: forecasts at h = 1 and 84, NRMSE against the horizon",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bounds from first principles and the brief: every horizon better than persistence and
    /// than predicting the mean (NRMSE < 1); horizon 1 below 0.05; from h = 12 on better than
    /// the least-squares linear predictor of the same taps (Mackey–Glass is nonlinear, a
    /// linear map of the taps cannot follow it that far). The f32 firmware within 1 % of the
    /// f64 NRMSE at each horizon. The stored reservoir has the configured spectral radius.
    #[test]
    fn esn_predicts_mackey_glass_within_the_bounds() {
        let config = Config::new(true);
        let r = run(&config, 1).unwrap();
        let [host, device, linear, persistence] = r.nrmse;
        for k in 0..OUTPUTS {
            assert!(
                host[k] < persistence[k] && host[k] < 1.0,
                "h {}: {}",
                HORIZONS[k],
                host[k]
            );
            assert!(
                (device[k] - host[k]).abs() <= 0.01 * host[k] + 1e-6,
                "h {}",
                HORIZONS[k]
            );
            if HORIZONS[k] >= 12 {
                assert!(
                    host[k] < linear[k],
                    "h {}: {} vs linear {}",
                    HORIZONS[k],
                    host[k],
                    linear[k]
                );
            }
        }
        assert!(host[0] < 0.05, "{}", host[0]);
        assert!(
            (r.net.spectral_radius - 0.7).abs() < 1e-6,
            "{}",
            r.net.spectral_radius
        );
    }

    #[test]
    fn spectral_radius_of_known_matrices() {
        // A rotation by 90 degrees scaled by 0.5 has eigenvalues ±0.5i.
        let m = DMatrix::from_row_slice(2, 2, &[0.0, -0.5, 0.5, 0.0]);
        assert!((spectral_radius(&m) - 0.5).abs() < 1e-12);
        let d = DMatrix::from_diagonal(&DVector::from_vec(vec![0.1, -0.9, 0.3]));
        assert!((spectral_radius(&d) - 0.9).abs() < 1e-12);
    }
}
