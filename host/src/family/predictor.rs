//! The lecture's online signal predictor: "a single neuron receiving as input current and
//! past values `x(t) … x(t − d)`", forecasting `d = 10` steps ahead while it learns, with no
//! a-priori knowledge of the signal.
//!
//! The device runs `neurocan_firmware::nn::OnlinePredictor<11, 32>`: 11 taps, NLMS from
//! zero weights, learning from each forecast's window when its target arrives. The host
//! runs the same rule in f64 ([`Nlms`]) as a reference, and the least-squares (Wiener)
//! predictor of each stationary segment as the floor no linear predictor of these taps can
//! beat. The test signal is two sinusoids in white noise whose periods change half-way.
//!
//! The bound the test holds the device to: in steady state NLMS reaches the Wiener error
//! `J_min` plus its excess `M · J_min`, `M ≈ μ / (2 − μ)` (Haykin, *Adaptive Filter Theory*,
//! 4th ed., §6.5, the NLMS misadjustment), averaged over the last third of each segment.

use nalgebra::{DMatrix, DVector};
use neurocan_firmware::nn::OnlinePredictor;
use neurocan_shared::model::kinds::LinearNeuronParams;
use neurocan_shared::model::{Activation, ModelFile, NetworkKind};

use super::data::{Rng, TwoTones};
use super::{failed, identity_file, layer, png, save_model};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self, Panel, Series};
use crate::report::{num, Section};

/// Taps `x(t) … x(t − 10)`.
pub const TAPS: usize = 11;
/// Samples the device keeps (taps + horizon fit).
pub const HISTORY: usize = 32;

/// The demo's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Forecast horizon `d`.
    pub horizon: usize,
    /// NLMS step `μ`.
    pub mu: f64,
    /// NLMS regularisation `ε`.
    pub epsilon: f64,
    /// Samples.
    pub len: usize,
    /// The signal.
    pub signal: TwoTones,
}

impl Config {
    /// Quick or full.
    pub fn new(quick: bool) -> Self {
        let len = if quick { 20_000 } else { 60_000 };
        Self {
            horizon: 10,
            mu: 0.2,
            epsilon: 1e-3,
            len,
            signal: TwoTones {
                before: (40.0, 13.0),
                after: (20.0, 9.0),
                switch: len / 2,
                noise: 0.05,
            },
        }
    }
}

/// NLMS in f64 with the device's conventions (bias input 1 counted in the norm).
#[derive(Clone, Debug, PartialEq)]
pub struct Nlms {
    /// Weights of the taps.
    pub w: Vec<f64>,
    /// Bias.
    pub b: f64,
    mu: f64,
    epsilon: f64,
}

impl Nlms {
    /// Zero weights for `taps` inputs.
    pub fn new(taps: usize, mu: f64, epsilon: f64) -> Self {
        Self {
            w: vec![0.0; taps],
            b: 0.0,
            mu,
            epsilon,
        }
    }

    /// The output for window `x`.
    pub fn predict(&self, x: &[f64]) -> f64 {
        self.b + self.w.iter().zip(x).map(|(w, v)| w * v).sum::<f64>()
    }

    /// One NLMS step towards target `t`.
    pub fn learn(&mut self, x: &[f64], t: f64) {
        let e = t - self.predict(x);
        let norm = self.epsilon + 1.0 + x.iter().map(|v| v * v).sum::<f64>();
        let step = self.mu * e / norm;
        for (w, v) in self.w.iter_mut().zip(x) {
            *w += step * v;
        }
        self.b += step;
    }
}

/// The window `x(t) … x(t − taps + 1)` of `signal` (`t ≥ taps − 1`).
fn window(signal: &[f64], t: usize, taps: usize) -> Vec<f64> {
    (0..taps).map(|k| signal[t - k]).collect()
}

/// The least-squares (Wiener) `horizon`-step predictor's mean squared error over samples
/// `range` of `signal` (forecast times `t`, targets `t + horizon`).
pub fn wiener_error(
    signal: &[f64],
    range: std::ops::Range<usize>,
    taps: usize,
    horizon: usize,
) -> f64 {
    let times: Vec<usize> = range
        .filter(|&t| t + 1 >= taps && t + horizon < signal.len())
        .collect();
    let a = DMatrix::from_fn(times.len(), taps + 1, |r, c| {
        if c == taps {
            1.0
        } else {
            signal[times[r] - c]
        }
    });
    let y = DVector::from_iterator(times.len(), times.iter().map(|&t| signal[t + horizon]));
    let Ok(w) = a.clone().svd(true, true).solve(&y, 1e-12) else {
        return f64::NAN;
    };
    (&a * w - y).norm_squared() / times.len().max(1) as f64
}

/// Everything the demo measures.
#[derive(Clone, Debug, PartialEq)]
pub struct Results {
    /// The signal.
    pub signal: Vec<f64>,
    /// The device's forecasts of `x(t + d)`, made at `t` (NaN before the taps fill).
    pub device: Vec<f64>,
    /// The f64 NLMS reference's forecasts.
    pub reference: Vec<f64>,
    /// Per segment (before, after the switch): device MSE over its last third, Wiener
    /// error there, and the persistence forecast's MSE `x̂(t + d) = x(t)`.
    pub segments: [(f64, f64, f64); 2],
    /// Largest `|device − reference|` over the run.
    pub max_deviation: f64,
    /// The signal's variance.
    pub variance: f64,
}

/// The model file of a zero-weight predictor neuron.
pub fn to_model_file(config: &Config, name: &str, provenance: &str) -> ModelFile {
    let params = LinearNeuronParams {
        learning_rate: config.mu as f32,
        normalised: true,
        regularisation: config.epsilon as f32,
        horizon: config.horizon as u32,
    };
    identity_file(
        NetworkKind::LinearNeuron,
        name,
        provenance,
        vec![layer(TAPS, 1, Activation::Linear, true)],
        (-2.0, 2.0),
        &params.to_params(),
        vec![0.0; TAPS + 1],
    )
}

/// Run the experiment on a device predictor built from `model`.
pub fn run(config: &Config, model: &OnlinePredictor<TAPS, HISTORY>, seed: u64) -> Results {
    let mut rng = Rng::new(seed, 20);
    let signal = config.signal.samples(&mut rng, config.len);
    let d = config.horizon;
    let mut device_predictor = model.clone();
    let mut reference = Nlms::new(TAPS, config.mu, config.epsilon);
    let mut device = vec![f64::NAN; signal.len()];
    let mut host = vec![f64::NAN; signal.len()];
    for (t, &x) in signal.iter().enumerate() {
        if let Some(f) = device_predictor.step(x as f32).value {
            device[t] = f64::from(f);
        }
        if t + 1 >= TAPS + d {
            reference.learn(&window(&signal, t - d, TAPS), x);
        }
        if t + 1 >= TAPS {
            host[t] = reference.predict(&window(&signal, t, TAPS));
        }
    }
    let switch = config.signal.switch;
    let segment = |range: std::ops::Range<usize>| {
        let tail = range.start + 2 * (range.end - range.start) / 3..range.end.saturating_sub(d);
        let mse = |f: &dyn Fn(usize) -> f64| {
            tail.clone()
                .map(|t| (signal[t + d] - f(t)).powi(2))
                .sum::<f64>()
                / tail.len().max(1) as f64
        };
        (
            mse(&|t| device[t]),
            wiener_error(&signal, tail.clone(), TAPS, d),
            mse(&|t| signal[t]),
        )
    };
    let max_deviation = device
        .iter()
        .zip(&host)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let mean = signal.iter().sum::<f64>() / signal.len() as f64;
    let variance = signal.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / signal.len() as f64;
    Results {
        segments: [segment(0..switch), segment(switch..signal.len())],
        signal,
        device,
        reference: host,
        max_deviation,
        variance,
    }
}

/// The NLMS misadjustment `μ / (2 − μ)`.
pub fn misadjustment(mu: f64) -> f64 {
    mu / (2.0 - mu)
}

/// `neurocan demo lms-predictor`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = Config::new(ctx.quick);
    let provenance = format!(
        "neurocan demo lms-predictor: NLMS mu {}, eps {}, {TAPS} taps, horizon {}, zero start",
        config.mu, config.epsilon, config.horizon
    );
    let (saved, predictor) = save_model(
        ctx,
        "lms-predictor",
        &to_model_file(&config, "lms-predictor-11", &provenance),
        OnlinePredictor::<TAPS, HISTORY>::from_model,
    )?;
    let r = run(&config, &predictor, ctx.seed);
    if !r.max_deviation.is_finite() {
        return Err(failed(
            "lms-predictor",
            "the device's forecasts are not finite",
        ));
    }
    let m = misadjustment(config.mu);
    let mut s = Section::new("Online signal predictor (linear neuron, NLMS)");
    s.paragraph(format!(
        "The firmware's `OnlinePredictor<{TAPS}, {HISTORY}>` gets one sample at a time of two \
         sinusoids in white noise (σ = {}; periods {:?} then {:?} from sample {}), forecasts \
         x(t + {}) from x(t) … x(t − {}), and learns by NLMS (μ = {}, ε = {}) from zero weights \
         when each target arrives. Signal variance {}. The Wiener error J_min is the \
         least-squares linear predictor of the same taps on the same stretch; NLMS in steady \
         state should reach about (1 + M)·J_min, M = μ/(2 − μ) = {}.",
        config.signal.noise,
        config.signal.before,
        config.signal.after,
        config.signal.switch,
        config.horizon,
        TAPS - 1,
        config.mu,
        config.epsilon,
        num(r.variance),
        num(m),
    ));
    let rows: Vec<Vec<String>> = ["before the switch", "after the switch"]
        .iter()
        .zip(r.segments)
        .map(|(name, (device, wiener, persistence))| {
            vec![
                name.to_string(),
                num(device),
                num(wiener),
                num(device / wiener),
                num(persistence),
            ]
        })
        .collect();
    s.table(
        &[
            "segment (last third)",
            "device MSE",
            "Wiener J_min",
            "device / J_min",
            "persistence x(t) MSE",
        ],
        &rows,
    );
    s.paragraph(format!(
        "The device (f32) and the f64 NLMS reference differ by at most {} over the run. \
         Model file `{}` (the zero-weight start the device learns from): {} bytes, CRC {:#010x}.",
        num(r.max_deviation),
        saved.file,
        saved.len,
        saved.crc
    ));
    let d = config.horizon;
    let around = config.signal.switch.saturating_sub(150)
        ..(config.signal.switch + 350).min(r.signal.len() - d);
    let t: Vec<f64> = around.clone().map(|t| (t + d) as f64).collect();
    let truth: Vec<f64> = around.clone().map(|t| r.signal[t + d]).collect();
    let forecast: Vec<f64> = around.clone().map(|t| r.device[t]).collect();
    let block = 100;
    let blocks: Vec<f64> = (0..r.signal.len() / block)
        .map(|b| ((b + 1) * block) as f64)
        .collect();
    let block_mse: Vec<f64> = (0..blocks.len())
        .map(|b| {
            let range = (b * block).max(TAPS)..((b + 1) * block).min(r.signal.len() - d);
            range
                .clone()
                .map(|t| (r.signal[t + d] - r.device[t]).powi(2))
                .sum::<f64>()
                / range.len().max(1) as f64
        })
        .collect();
    let floor: Vec<f64> = blocks
        .iter()
        .map(|&b| {
            if (b as usize) <= config.signal.switch {
                r.segments[0].1
            } else {
                r.segments[1].1
            }
        })
        .collect();
    let (path, file) = png(ctx, "lms-predictor", "forecast");
    plot::draw(
        &path,
        &[
            Panel {
                title: format!("{d}-step forecast around the switch (device, f32)"),
                x_label: "sample".into(),
                y_label: "x".into(),
                log_y: false,
                series: vec![
                    Series::solid("x(t + 10)", &t, &truth),
                    Series::dashed("forecast", &t, &forecast),
                ],
            },
            Panel {
                title: "squared forecast error, mean per 100 samples".into(),
                x_label: "sample".into(),
                y_label: "MSE".into(),
                log_y: true,
                series: vec![
                    Series::solid("device", &blocks, &block_mse),
                    Series::dashed("Wiener J_min", &blocks, &floor),
                ],
            },
        ],
        900,
        320,
    )?;
    s.figure(
        file,
        "Online predictor: forecast around the switch, and its error while it learns",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn results() -> (Config, Results) {
        let config = Config::new(true);
        let bytes = to_model_file(&config, "t", "").to_bytes().unwrap();
        let view = neurocan_shared::model::decode(&bytes).unwrap();
        let p = OnlinePredictor::<TAPS, HISTORY>::from_model(&view).unwrap();
        let r = run(&config, &p, 1);
        (config, r)
    }

    /// Haykin §6.5: NLMS in steady state has mean squared error J_min (1 + M), M = μ/(2−μ).
    /// Allowed: twice that (the average over a finite stretch, the tracking after the
    /// switch, f32), and far below the persistence forecast.
    #[test]
    fn device_reaches_the_nlms_steady_state_in_both_segments() {
        let (config, r) = results();
        let m = misadjustment(config.mu);
        for (device, wiener, persistence) in r.segments {
            assert!(wiener > 0.0 && wiener.is_finite());
            assert!(
                device <= 2.0 * (1.0 + m) * wiener,
                "{device} vs J_min {wiener}"
            );
            assert!(
                device >= wiener * 0.9,
                "cannot beat the least-squares floor by much"
            );
            assert!(
                device < 0.25 * persistence,
                "{device} vs persistence {persistence}"
            );
        }
    }

    /// The f32 device and the f64 rule track each other: NLMS with μ < 2 contracts the weight
    /// error, so rounding errors do not accumulate; allowed 1e-3 of the signal amplitude
    /// (about 1.5), some 10⁴ times f32's unit roundoff.
    #[test]
    fn device_follows_the_f64_rule() {
        let (_, r) = results();
        assert!(r.max_deviation < 1.5e-3, "{}", r.max_deviation);
        assert!(r.device.iter().skip(TAPS).all(|v| v.is_finite()));
    }
}
