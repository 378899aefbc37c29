//! The thesis' identifier `q̈ = n(u, q, q̇)`: a two-layer net with inputs `[u, α, β, α̇, β̇]`
//! and outputs `[α̈, β̈]`, trained as a prediction (series-parallel) model on measured
//! states (optionally refined, or trained from the start, as a simulation model:
//! [`simulation_data`] and [`crate::train::simulation`]), and evaluated two ways:
//!
//! - **one-step**: the net's accelerations against the measured ones, sample by sample;
//! - **simulation (parallel) model**: from the plant's initial state, the net's
//!   accelerations are integrated twice (the same RK4 and sample rate as the plant) over a
//!   held-out input, feeding back its own `q, q̇`, and compared with the plant.
//!
//! The rule a caller relies on: evaluation goes through the **firmware's f32 `Mlp`** built
//! from the model file bytes ([`FirmwareIdentifier`]), so what is validated is what runs.
//! The exact (`libm`) kernel is used, independent of the `fast-math` feature.

use nalgebra::{DMatrix, SVector};
use neurocan_firmware::nn::activation::Exact;
use neurocan_firmware::nn::Mlp;
use neurocan_shared::model::{decode, Activation, ModelFile};
use neurocan_shared::plant::{Dynamics, Integrator};
use thiserror::Error;

use crate::data::{self, Trajectory};
use crate::reference::ReferenceMlp;
use crate::train::simulation::{Fitted, ModelOrder, SimulationData};

/// Inputs of the identifier: `u, α, β, α̇, β̇`.
pub const INPUTS: usize = 5;
/// Outputs of the identifier: `α̈, β̈`.
pub const OUTPUTS: usize = 2;
/// Input names in order, for reports.
pub const INPUT_NAMES: [&str; INPUTS] = ["u", "alpha", "beta", "alpha_rate", "beta_rate"];

/// A fresh (zero) identifier net with `hidden` tanh units.
pub fn new_identifier(hidden: usize, output_bias: bool) -> ReferenceMlp {
    ReferenceMlp::zeros(INPUTS, hidden, OUTPUTS, Activation::Tanh, output_bias)
}

/// Something that predicts the accelerations from the input and the state.
pub trait AccelerationModel {
    /// `[α̈, β̈]` for input `u` at state `x = [α, β, α̇, β̇]`.
    fn accelerations(&self, u: f64, x: &[f64; 4]) -> [f64; 2];
}

impl AccelerationModel for ReferenceMlp {
    fn accelerations(&self, u: f64, x: &[f64; 4]) -> [f64; 2] {
        let y = self.predict(&[u, x[0], x[1], x[2], x[3]]);
        [y[0], y[1]]
    }
}

/// Hidden sizes the firmware identifier is built for.
pub const FIRMWARE_HIDDEN_SIZES: [usize; 4] = [5, 20, 40, 100];

// The variants differ in size by design (one per built network size); boxing would only
// add an indirection to every evaluation.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
enum FirmwareNet {
    H5(Mlp<5, 5, 2>),
    H20(Mlp<5, 20, 2>),
    H40(Mlp<5, 40, 2>),
    H100(Mlp<5, 100, 2>),
}

/// The identifier as the firmware runs it: model file bytes → `decode` → `Mlp::from_model`.
#[derive(Clone, Debug)]
pub struct FirmwareIdentifier {
    net: FirmwareNet,
    /// The model file's CRC-32.
    pub crc: u32,
}

/// Why a model cannot be run as the firmware identifier.
#[derive(Debug, Error)]
pub enum FirmwareError {
    /// The bytes do not decode.
    #[error("model file does not decode: {0}")]
    Decode(neurocan_shared::model::DecodeError),
    /// The firmware refuses the model.
    #[error("firmware Mlp refuses the model: {0}")]
    Mlp(neurocan_firmware::nn::mlp::MlpError),
    /// No firmware build for this hidden size.
    #[error("no firmware identifier with {0} hidden units (built: 5, 20, 40, 100)")]
    Size(usize),
    /// The model file could not be encoded.
    #[error("model file cannot be encoded: {0}")]
    Encode(String),
}

impl FirmwareIdentifier {
    /// Build from model file bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, FirmwareError> {
        let view = decode(bytes).map_err(FirmwareError::Decode)?;
        let hidden = view.header.layers.first().map_or(0, |l| l.outputs as usize);
        let net = match hidden {
            5 => FirmwareNet::H5(Mlp::from_model(&view).map_err(FirmwareError::Mlp)?),
            20 => FirmwareNet::H20(Mlp::from_model(&view).map_err(FirmwareError::Mlp)?),
            40 => FirmwareNet::H40(Mlp::from_model(&view).map_err(FirmwareError::Mlp)?),
            100 => FirmwareNet::H100(Mlp::from_model(&view).map_err(FirmwareError::Mlp)?),
            other => return Err(FirmwareError::Size(other)),
        };
        Ok(Self { net, crc: view.crc })
    }

    /// Export `net` to a model file (its signals named: `u` in `input_unit`, the state, the
    /// accelerations) and build the firmware net from those bytes.
    pub fn from_reference(
        net: &ReferenceMlp,
        (name, provenance): (&str, &str),
        input_unit: &str,
    ) -> Result<(Self, Vec<u8>), FirmwareError> {
        let bytes = identifier_file(net, name, provenance, input_unit)
            .to_bytes()
            .map_err(|e| FirmwareError::Encode(e.to_string()))?;
        Ok((Self::from_bytes(&bytes)?, bytes))
    }
}

/// An identifier's model file: `q̈ = n(u, α, β, α̇, β̇)` with its signals named, `u` in
/// `input_unit` (N·m or V).
pub fn identifier_file(
    net: &ReferenceMlp,
    name: &str,
    provenance: &str,
    input_unit: &str,
) -> ModelFile {
    use neurocan_shared::plant::furuta::{with_state, ACCELERATION_SIGNALS};
    net.to_model_file(name, provenance)
        .with_signals(&with_state(("u", input_unit)), &ACCELERATION_SIGNALS)
}

impl AccelerationModel for FirmwareIdentifier {
    fn accelerations(&self, u: f64, x: &[f64; 4]) -> [f64; 2] {
        let input =
            SVector::<f32, 5>::from([u as f32, x[0] as f32, x[1] as f32, x[2] as f32, x[3] as f32]);
        let y = match &self.net {
            FirmwareNet::H5(n) => n.forward_with::<Exact>(&input).output,
            FirmwareNet::H20(n) => n.forward_with::<Exact>(&input).output,
            FirmwareNet::H40(n) => n.forward_with::<Exact>(&input).output,
            FirmwareNet::H100(n) => n.forward_with::<Exact>(&input).output,
        };
        [f64::from(y[0]), f64::from(y[1])]
    }
}

/// The simulation model: `ẋ = [α̇, β̇, n(u, x)]`.
pub struct SimulationModel<'a, M: AccelerationModel + ?Sized>(pub &'a M);

impl<M: AccelerationModel + ?Sized> Dynamics<4> for SimulationModel<'_, M> {
    fn derivative(&self, x: &[f64; 4], u: f64) -> [f64; 4] {
        let [a, b] = self.0.accelerations(u, x);
        [x[2], x[3], a, b]
    }
}

/// A trajectory as data for training the identifier as a simulation model
/// ([`crate::train::simulation`]): second order, from the trajectory's first state,
/// comparing `fitted` (its accelerations or its angles), with `integrator` as the model's
/// integrator.
pub fn simulation_data(t: &Trajectory, integrator: &Integrator, fitted: Fitted) -> SimulationData {
    SimulationData {
        order: ModelOrder::Second,
        input: t.input.clone(),
        initial_state: if t.is_empty() {
            Vec::new()
        } else {
            t.state(0).to_vec()
        },
        fitted,
        targets: DMatrix::from_fn(t.len(), 2, |k, c| match fitted {
            Fitted::Derivatives => t.qdd[k][c],
            Fitted::Positions => t.q[k][c],
        }),
        integrator: *integrator,
    }
}

/// Root-mean-square error and fit per output.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Fit {
    /// RMS error per coordinate (units of the signal).
    pub rms: [f64; 2],
    /// `100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)` per coordinate (MATLAB's `compare` fit, %; 100 is
    /// perfect, 0 is as good as the mean, negative is worse).
    pub fit_percent: [f64; 2],
}

fn fit(reference: &[[f64; 2]], estimate: &[[f64; 2]]) -> Fit {
    let n = reference.len().min(estimate.len()).max(1) as f64;
    let mut rms = [0.0; 2];
    let mut fit_percent = [0.0; 2];
    for c in 0..2 {
        let mean = reference.iter().map(|r| r[c]).sum::<f64>() / n;
        let (mut err, mut spread) = (0.0, 0.0);
        for (r, e) in reference.iter().zip(estimate) {
            err += (r[c] - e[c]) * (r[c] - e[c]);
            spread += (r[c] - mean) * (r[c] - mean);
        }
        rms[c] = (err / n).sqrt();
        fit_percent[c] = if spread > 0.0 {
            100.0 * (1.0 - (err / spread).sqrt())
        } else {
            f64::NAN
        };
    }
    Fit { rms, fit_percent }
}

/// One-step (prediction) accuracy of the accelerations on `data`, each sample paired with
/// the input its acceleration answers ([`Trajectory::paired_input`]), as in training.
pub fn one_step<M: AccelerationModel + ?Sized>(model: &M, data: &Trajectory) -> Fit {
    let predicted: Vec<[f64; 2]> = (0..data.len())
        .map(|k| model.accelerations(data.paired_input(k), &data.state(k)))
        .collect();
    fit(&data.qdd, &predicted)
}

/// Residual tests of a one-step model on a record: the sample auto-correlation of each
/// acceleration residual at lags `1..=lags` and its cross-correlation with the input at lags
/// `0..=lags` (the input leading), with the 95 % bound `1.96/√N` a white residual
/// uncorrelated with the input stays inside at 95 % of the lags (Ljung, *System
/// Identification*, 16.6).
#[derive(Clone, Debug, PartialEq)]
pub struct ResidualTests {
    /// Samples.
    pub samples: usize,
    /// `r_εε(τ)`, τ = 1..=lags, per coordinate.
    pub auto: [Vec<f64>; 2],
    /// `r_εu(τ)`, τ = 0..=lags, per coordinate.
    pub cross: [Vec<f64>; 2],
    /// `1.96/√N`.
    pub bound: f64,
}

impl ResidualTests {
    /// The fraction of auto- and cross-correlation lags outside the bound, per coordinate.
    pub fn outside(&self) -> [(f64, f64); 2] {
        let frac = |v: &[f64]| {
            v.iter().filter(|r| r.abs() > self.bound).count() as f64 / v.len().max(1) as f64
        };
        [0, 1].map(|c| (frac(&self.auto[c]), frac(&self.cross[c])))
    }
}

/// [`ResidualTests`] of `model` on `data` up to `lags`.
pub fn residual_tests<M: AccelerationModel + ?Sized>(
    model: &M,
    data: &Trajectory,
    lags: usize,
) -> ResidualTests {
    let n = data.len();
    let u: Vec<f64> = (0..n).map(|k| data.paired_input(k)).collect();
    let residual = |c: usize| -> Vec<f64> {
        (0..n)
            .map(|k| data.qdd[k][c] - model.accelerations(u[k], &data.state(k))[c])
            .collect()
    };
    let centred = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        v.iter().map(|x| x - mean).collect::<Vec<_>>()
    };
    let correlation = |a: &[f64], b: &[f64], lag: usize| {
        let (na, nb) = (
            a.iter().map(|x| x * x).sum::<f64>().sqrt(),
            b.iter().map(|x| x * x).sum::<f64>().sqrt(),
        );
        // r(τ) = Σ a[k] b[k−τ] / (‖a‖‖b‖): `b` leads `a` by τ samples.
        let sum: f64 = (lag..a.len()).map(|k| a[k] * b[k - lag]).sum();
        if na * nb > 0.0 {
            sum / (na * nb)
        } else {
            0.0
        }
    };
    let u = centred(&u);
    let residuals = [centred(&residual(0)), centred(&residual(1))];
    let lags = lags.min(n.saturating_sub(1));
    ResidualTests {
        samples: n,
        auto: [0, 1].map(|c| {
            (1..=lags)
                .map(|t| correlation(&residuals[c], &residuals[c], t))
                .collect()
        }),
        cross: [0, 1].map(|c| {
            (0..=lags)
                .map(|t| correlation(&residuals[c], &u, t))
                .collect()
        }),
        bound: 1.96 / (n.max(1) as f64).sqrt(),
    }
}

/// The outcome of running the simulation model against the plant.
#[derive(Clone, Debug, PartialEq)]
pub struct SimulationTest {
    /// The net's trajectory (cut at divergence).
    pub net: Trajectory,
    /// Fit of `α, β` over the samples before divergence.
    pub angles: Fit,
    /// First sample at which the net's state left `±1e6` or became non-finite.
    pub diverged_at: Option<usize>,
}

impl SimulationTest {
    /// The score cycles are ranked by ([`best_simulating`]): the worse of the two angles'
    /// fits (%), or `−∞` when the simulation diverged or a fit is not a number (a model
    /// that leaves the state space or cannot be scored is never preferred).
    pub fn worst_angle_fit(&self) -> f64 {
        worst_angle_fit(self.angles.fit_percent, self.diverged_at.is_some())
    }
}

/// The worse of two angle fits (%), `−∞` if `diverged` or either is NaN.
pub fn worst_angle_fit(fit_percent: [f64; 2], diverged: bool) -> f64 {
    if diverged || fit_percent.iter().any(|f| f.is_nan()) {
        f64::NEG_INFINITY
    } else {
        fit_percent[0].min(fit_percent[1])
    }
}

/// The index of the best-simulating model among `scores` (each a
/// [`SimulationTest::worst_angle_fit`]): the highest worst-angle fit, a tie going to the
/// later model (trained on more of the excitation, so with the wider envelope). `None` for
/// no scores; if every score is `−∞` the last model is returned.
pub fn best_simulating(scores: &[f64]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (k, &s) in scores.iter().enumerate() {
        match best {
            Some(b) if s < scores[b] => {}
            _ => best = Some(k),
        }
    }
    best
}

/// Run the simulation model from the plant's first state over the plant's input.
pub fn simulation_test<M: AccelerationModel + ?Sized>(
    model: &M,
    plant: &Trajectory,
    integrator: &Integrator,
) -> SimulationTest {
    let mut net = data::simulate(
        &SimulationModel(model),
        integrator,
        plant.state(0),
        &plant.input,
        plant.input_unit,
    );
    let diverged_at = (0..net.len()).find(|&k| {
        let s = net.state(k);
        !s.iter().all(|v| v.is_finite() && v.abs() < 1e6)
    });
    if let Some(k) = diverged_at {
        net = net.slice(0, k);
    }
    let angles = fit(&plant.q[..net.len()], &net.q);
    SimulationTest {
        net,
        angles,
        diverged_at,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::InputUnit;
    use crate::train::{initialise, Init};

    #[test]
    fn the_kept_model_is_the_one_whose_worse_angle_fits_best() {
        // Made-up per-cycle held-out fits: cycle 2 (index 1) is best on its worse angle
        // although cycle 4 has the best single angle and cycle 5 is the last.
        let fits = [
            ([86.7, 84.2], false),
            ([94.2, 93.7], false),
            ([95.0, 91.0], false),
            ([99.0, 60.0], false),
            ([23.0, 70.0], false),
        ];
        let scores: Vec<f64> = fits.iter().map(|(f, d)| worst_angle_fit(*f, *d)).collect();
        assert_eq!(scores[3], 60.0);
        assert_eq!(best_simulating(&scores), Some(1));
        // A diverged simulation never wins, whatever its fit before diverging.
        let scores = [
            worst_angle_fit([80.0, 80.0], false),
            worst_angle_fit([99.0, 99.0], true),
        ];
        assert_eq!(best_simulating(&scores), Some(0));
        // Nor does an unscorable one.
        let scores = [
            worst_angle_fit([f64::NAN, 99.0], false),
            worst_angle_fit([-50.0, 10.0], false),
        ];
        assert_eq!(best_simulating(&scores), Some(1));
        // A tie goes to the later cycle; all diverged: the last; none: none.
        assert_eq!(best_simulating(&[90.0, 90.0, 89.0]), Some(1));
        let lost = worst_angle_fit([1.0, 1.0], true);
        assert_eq!(best_simulating(&[lost, lost]), Some(1));
        assert_eq!(best_simulating(&[]), None);
    }

    #[test]
    fn residual_tests_see_a_missed_input_and_pass_a_white_residual() {
        use rand::{Rng, SeedableRng};
        // α̈ = 2u + white noise, β̈ = white noise, with a white input: the exact model leaves
        // a white residual; a model without the input term leaves 2u in α̈'s residual.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let n = 2000;
        let mut white = || rng.random_range(-1.0..1.0);
        let input: Vec<f64> = (0..n).map(|_| white()).collect();
        let qdd: Vec<[f64; 2]> = input
            .iter()
            .map(|u| [2.0 * u + 0.3 * white(), white()])
            .collect();
        let t = Trajectory {
            time: (0..n).map(|k| k as f64 * 0.01).collect(),
            input,
            input_unit: InputUnit::Torque,
            q: vec![[0.0; 2]; n],
            qd: vec![[0.0; 2]; n],
            qdd,
            derived: false,
        };
        struct Gain(f64);
        impl AccelerationModel for Gain {
            fn accelerations(&self, u: f64, _: &[f64; 4]) -> [f64; 2] {
                [self.0 * u, 0.0]
            }
        }
        let good = residual_tests(&Gain(2.0), &t, 20);
        let bad = residual_tests(&Gain(0.0), &t, 20);
        assert!((good.bound - 1.96 / (n as f64).sqrt()).abs() < 1e-15);
        for c in 0..2 {
            // About 5 % of lags of a white residual fall outside; 20 % would be a failure.
            let (auto, cross) = good.outside()[c];
            assert!(auto <= 0.2 && cross <= 0.2, "{:?}", good.outside());
        }
        // The missed input: α̈'s residual correlates with u at lag 0 far beyond the bound.
        assert!(bad.cross[0][0] > 0.9, "{}", bad.cross[0][0]);
        assert!(bad.outside()[0].1 > 0.0);
    }
    use neurocan_shared::plant::furuta::THESIS_LAB;
    use neurocan_shared::plant::FurutaPendulum;

    #[test]
    fn firmware_identifier_matches_the_reference_to_f32_precision() {
        let plant = FurutaPendulum::new(THESIS_LAB).unwrap();
        let inputs: Vec<f64> = (0..300).map(|k| 3.0 * (k as f64 * 0.03).sin()).collect();
        let t = data::simulate_plant(&plant, &Integrator::DEFAULT, [0.0, 3.0, 0.0, 0.0], &inputs);
        let mut net = new_identifier(40, false);
        initialise(&mut net, &t.identifier_samples(), Init::NguyenWidrow, 2);
        let (fw, bytes) = FirmwareIdentifier::from_reference(&net, ("id", "test"), "N·m").unwrap();
        assert_eq!(fw.crc, decode(&bytes).unwrap().crc);
        for k in (0..t.len()).step_by(7) {
            let a = net.accelerations(t.input[k], &t.state(k));
            let b = fw.accelerations(t.input[k], &t.state(k));
            for c in 0..2 {
                let scale = net.output_denorm[c].scale.abs().max(1.0);
                assert!((a[c] - b[c]).abs() < 1e-4 * scale, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn the_plant_itself_fits_perfectly() {
        struct Exactly(FurutaPendulum);
        impl AccelerationModel for Exactly {
            fn accelerations(&self, u: f64, x: &[f64; 4]) -> [f64; 2] {
                self.0.accelerations(x, u)
            }
        }
        let plant = FurutaPendulum::new(THESIS_LAB).unwrap();
        let inputs: Vec<f64> = (0..200).map(|k| (k as f64 * 0.05).sin()).collect();
        let t = data::simulate_plant(&plant, &Integrator::DEFAULT, [0.0, 3.0, 0.0, 0.0], &inputs);
        let one = one_step(&Exactly(plant), &t);
        assert!(one.fit_percent.iter().all(|f| (*f - 100.0).abs() < 1e-9));
        let sim = simulation_test(&Exactly(plant), &t, &Integrator::DEFAULT);
        assert_eq!(sim.diverged_at, None);
        assert_eq!(sim.net, t);
    }
}
