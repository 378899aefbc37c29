//! Pendulum data sets: time, input, `q = [α, β]`, `q̇`, `q̈` per sample, made by simulating a
//! plant or read from a rig's log, with contiguous train/validation/test splits, optional
//! measurement noise and encoder quantisation.
//!
//! - [`csv_file`]: the documented CSV format, both ways.
//! - [`candump`]: a `candump -L` log of the CAN loop (`neurocan record`) as a trajectory.
//! - [`derivative`]: rates and accelerations from measured angles (Savitzky–Golay).
//! - [`recorded`]: a config's recorded data source, read as training records.

pub mod candump;
pub mod csv_file;
pub mod derivative;
pub mod recorded;
pub mod state_variable;

pub use csv_file::{
    hold_input, read_csv, read_csv_with, read_input_csv, write_csv, CsvError, Derive, HEADER,
};
pub use derivative::DerivativeFilter;

use nalgebra::DMatrix;
use neurocan_shared::plant::{Dynamics, FurutaPendulum, Integrator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::train::Samples;

/// What the input column means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputUnit {
    /// Torque on the arm (N·m).
    Torque,
    /// Motor voltage (V).
    Voltage,
}

impl From<neurocan_shared::plant::furuta::Actuation> for InputUnit {
    /// The input a plant of this actuation takes.
    fn from(actuation: neurocan_shared::plant::furuta::Actuation) -> Self {
        match actuation {
            neurocan_shared::plant::furuta::Actuation::Torque => Self::Torque,
            neurocan_shared::plant::furuta::Actuation::Voltage => Self::Voltage,
        }
    }
}

impl InputUnit {
    /// The unit as written in the CSV header.
    pub fn header_unit(self) -> &'static str {
        match self {
            Self::Torque => "N*m",
            Self::Voltage => "V",
        }
    }
}

/// A sampled pendulum trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Sample times (s), strictly increasing.
    pub time: Vec<f64>,
    /// Input applied from this sample to the next (zero-order hold).
    pub input: Vec<f64>,
    /// What the input is.
    pub input_unit: InputUnit,
    /// `[α, β]` (rad).
    pub q: Vec<[f64; 2]>,
    /// `[α̇, β̇]` (rad/s).
    pub qd: Vec<[f64; 2]>,
    /// `[α̈, β̈]` (rad/s²).
    pub qdd: Vec<[f64; 2]>,
    /// Whether the accelerations were derived from the angles by a symmetric filter: then
    /// sample `k`'s acceleration is the mean of both sides of the input step at `t_k`, and
    /// [`Self::identifier_samples`] pairs it with the mean input `(u_{k−1} + u_k)/2` (see
    /// [`derivative`]). False for simulated and fully logged data.
    pub derived: bool,
}

/// The three contiguous blocks of a data set.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    /// First block: training.
    pub train: Trajectory,
    /// Second block: validation (early stopping).
    pub validation: Trajectory,
    /// The rest: test.
    pub test: Trajectory,
}

/// Why a split is impossible.
#[derive(Debug, Error, PartialEq)]
#[error("cannot split {available} samples into {train} training + {validation} validation + at least 1 test")]
pub struct SplitError {
    /// Samples in the set.
    pub available: usize,
    /// Training samples asked for.
    pub train: usize,
    /// Validation samples asked for.
    pub validation: usize,
}

impl Trajectory {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// The state `[α, β, α̇, β̇]` of sample `k`.
    pub fn state(&self, k: usize) -> [f64; 4] {
        [self.q[k][0], self.q[k][1], self.qd[k][0], self.qd[k][1]]
    }

    /// The record of a loop with `d` samples of sensor delay, re-paired so that each state is
    /// beside the input that moves it: sample `k` keeps its state and gets the input logged at
    /// `k − d` (the first `d` samples, whose input is not in the log, are dropped).
    pub fn delay_input(&self, d: usize) -> Trajectory {
        if d == 0 {
            return self.clone();
        }
        let n = self.len().saturating_sub(d);
        let mut shifted = self.slice(d, n);
        shifted.input = self.input[..n].to_vec();
        shifted
    }

    /// Samples `start..start + len` (clamped).
    pub fn slice(&self, start: usize, len: usize) -> Trajectory {
        let start = start.min(self.len());
        let end = (start + len).min(self.len());
        Trajectory {
            time: self.time[start..end].to_vec(),
            input: self.input[start..end].to_vec(),
            input_unit: self.input_unit,
            q: self.q[start..end].to_vec(),
            qd: self.qd[start..end].to_vec(),
            qdd: self.qdd[start..end].to_vec(),
            derived: self.derived,
        }
    }

    /// Contiguous blocks: the first `train` samples, the next `validation`, the rest as test.
    pub fn split(&self, train: usize, validation: usize) -> Result<Split, SplitError> {
        if train == 0 || train + validation >= self.len() {
            return Err(SplitError {
                available: self.len(),
                train,
                validation,
            });
        }
        Ok(Split {
            train: self.slice(0, train),
            validation: self.slice(train, validation),
            test: self.slice(train + validation, self.len()),
        })
    }

    /// The identifier's samples: inputs `[u, α, β, α̇, β̇]`, targets `[α̈, β̈]`. With
    /// [`Self::derived`] accelerations, `u` is the mean of the input before and after the
    /// sample (the first sample keeps its own): the input the derived acceleration saw.
    pub fn identifier_samples(&self) -> Samples {
        let n = self.len();
        let inputs = DMatrix::from_fn(n, 5, |k, c| match c {
            0 => self.paired_input(k),
            1 | 2 => self.q[k][c - 1],
            _ => self.qd[k][c - 3],
        });
        let targets = DMatrix::from_fn(n, 2, |k, c| self.qdd[k][c]);
        Samples { inputs, targets }
    }

    /// A trajectory from its channels, one value per sample each: `[α, β]`, their rates and
    /// accelerations.
    #[allow(clippy::too_many_arguments)]
    pub fn from_channels(
        time: Vec<f64>,
        input: Vec<f64>,
        input_unit: InputUnit,
        angles: [&[f64]; 2],
        rates: [&[f64]; 2],
        accelerations: [&[f64]; 2],
        derived: bool,
    ) -> Self {
        let pair = |[a, b]: [&[f64]; 2]| a.iter().zip(b).map(|(x, y)| [*x, *y]).collect();
        Self {
            q: pair(angles),
            qd: pair(rates),
            qdd: pair(accelerations),
            time,
            input,
            input_unit,
            derived,
        }
    }

    /// The input sample `k`'s acceleration answers: `u_k`, or for [`Self::derived`]
    /// accelerations the mean `(u_{k−1} + u_k)/2` (the first sample keeps its own).
    pub fn paired_input(&self, k: usize) -> f64 {
        if self.derived && k > 0 {
            0.5 * (self.input[k - 1] + self.input[k])
        } else {
            self.input[k]
        }
    }

    /// Largest `|value|` per channel: `[u, α, β, α̇, β̇, α̈, β̈]`, for reports.
    pub fn peaks(&self) -> [f64; 7] {
        let mut p = [0.0f64; 7];
        for k in 0..self.len() {
            let row = [
                self.input[k],
                self.q[k][0],
                self.q[k][1],
                self.qd[k][0],
                self.qd[k][1],
                self.qdd[k][0],
                self.qdd[k][1],
            ];
            for (m, v) in p.iter_mut().zip(row) {
                *m = m.max(v.abs());
            }
        }
        p
    }
}

/// Simulate `dynamics` from `x0` under `inputs` (one per sample, zero-order hold):
/// sample `k` holds the state at `t = k·dt` and the accelerations `f(x_k, u_k)`.
pub fn simulate<D: Dynamics<4>>(
    dynamics: &D,
    integrator: &Integrator,
    x0: [f64; 4],
    inputs: &[f64],
    input_unit: InputUnit,
) -> Trajectory {
    let n = inputs.len();
    let dt = integrator.sample_period();
    let mut t = Trajectory {
        time: Vec::with_capacity(n),
        input: inputs.to_vec(),
        input_unit,
        q: Vec::with_capacity(n),
        qd: Vec::with_capacity(n),
        qdd: Vec::with_capacity(n),
        derived: false,
    };
    let mut x = x0;
    for (k, &u) in inputs.iter().enumerate() {
        let f = dynamics.derivative(&x, u);
        t.time.push(k as f64 * dt);
        t.q.push([x[0], x[1]]);
        t.qd.push([x[2], x[3]]);
        t.qdd.push([f[2], f[3]]);
        x = integrator.step(dynamics, &x, u);
    }
    t
}

/// Simulate a Furuta pendulum (the input unit follows its actuation).
pub fn simulate_plant(
    plant: &FurutaPendulum,
    integrator: &Integrator,
    x0: [f64; 4],
    inputs: &[f64],
) -> Trajectory {
    simulate(plant, integrator, x0, inputs, plant.actuation().into())
}

/// Measurement imperfections added to a clean trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Measurement {
    /// Encoder resolution; angles are rounded to whole counts (none: no quantisation).
    pub encoder_counts_per_rev: Option<u32>,
    /// Standard deviation of Gaussian noise on the angles (rad), after quantisation.
    pub angle_noise: f64,
    /// Standard deviation of the noise on the rates (rad/s).
    pub rate_noise: f64,
    /// Standard deviation of the noise on the accelerations (rad/s²).
    pub accel_noise: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for Measurement {
    fn default() -> Self {
        Self {
            encoder_counts_per_rev: None,
            angle_noise: 0.0,
            rate_noise: 0.0,
            accel_noise: 0.0,
            seed: 0,
        }
    }
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller; u1 in (0, 1] so the logarithm is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

impl Measurement {
    /// Whether this adds nothing.
    pub fn is_clean(&self) -> bool {
        self.encoder_counts_per_rev.is_none()
            && self.angle_noise == 0.0
            && self.rate_noise == 0.0
            && self.accel_noise == 0.0
    }

    /// Check the fields; the error names the bad one.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("angle_noise", self.angle_noise),
            ("rate_noise", self.rate_noise),
            ("accel_noise", self.accel_noise),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "measurement field `{name}` must be finite and >= 0"
                ));
            }
        }
        if self.encoder_counts_per_rev == Some(0) {
            return Err("measurement field `encoder_counts_per_rev` must be at least 1".into());
        }
        Ok(())
    }

    /// The trajectory as this measurement chain would report it.
    pub fn apply(&self, clean: &Trajectory) -> Trajectory {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut t = clean.clone();
        let quantum = self
            .encoder_counts_per_rev
            .map(|c| 2.0 * std::f64::consts::PI / f64::from(c));
        for k in 0..t.len() {
            for c in 0..2 {
                let mut a = t.q[k][c];
                if let Some(step) = quantum {
                    a = (a / step).round() * step;
                }
                t.q[k][c] = a + self.angle_noise * gaussian(&mut rng);
                t.qd[k][c] += self.rate_noise * gaussian(&mut rng);
                t.qdd[k][c] += self.accel_noise * gaussian(&mut rng);
            }
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use neurocan_shared::plant::furuta::THESIS_LAB;

    #[test]
    fn a_delayed_loops_record_pairs_each_state_with_the_input_that_moved_it() {
        // A plant with one sample of sensor delay: the logged state of sample k is x_{k-1},
        // so the input that moves it to sample k + 1 is the one logged at k - 1.
        let t = sample_trajectory();
        let shifted = t.delay_input(1);
        assert_eq!(shifted.len(), t.len() - 1);
        assert_eq!(shifted.time[0], t.time[1]);
        assert_eq!(shifted.q[0], t.q[1]);
        assert_eq!(shifted.input[0], t.input[0]);
        // Sample j of the result is the log's sample j + 1.
        assert_eq!(shifted.q[10], t.q[11]);
        assert_eq!(shifted.input[10], t.input[10]);
        assert_eq!(t.delay_input(0), t);
        assert!(t.slice(0, 1).delay_input(3).is_empty());
    }

    fn sample_trajectory() -> Trajectory {
        let plant = FurutaPendulum::new(THESIS_LAB).unwrap();
        let inputs: Vec<f64> = (0..200).map(|k| (k as f64 * 0.05).sin()).collect();
        simulate_plant(
            &plant,
            &Integrator::DEFAULT,
            [0.0, std::f64::consts::PI, 0.0, 0.0],
            &inputs,
        )
    }

    fn read(text: &str) -> Result<Trajectory, CsvError> {
        read_csv(text.as_bytes())
    }

    #[test]
    fn csv_round_trips_exactly() {
        let t = sample_trajectory();
        let mut bytes = Vec::new();
        write_csv(&t, &mut bytes).unwrap();
        assert_eq!(read(std::str::from_utf8(&bytes).unwrap()).unwrap(), t);
    }

    #[test]
    fn missing_rates_are_derived_from_angles() {
        let t = sample_trajectory();
        let mut text = String::from("time[s],u[N*m],alpha[rad],beta[rad]\n");
        for k in 0..t.len() {
            text += &format!("{},{},{},{}\n", t.time[k], t.input[k], t.q[k][0], t.q[k][1]);
        }
        let r = read(&text).unwrap();
        for k in 1..t.len() - 1 {
            assert!((r.qd[k][1] - t.qd[k][1]).abs() < 0.02 * (1.0 + t.qd[k][1].abs()));
        }
    }

    #[test]
    fn bad_csv_errors_name_line_and_column() {
        let head = "time[s],u[N*m],alpha[rad],beta[rad]\n";
        let e = read("time[s],u[N*m],alpha[rad]\n0,0,0\n").unwrap_err();
        assert_eq!(
            e,
            CsvError::MissingColumn {
                line: 1,
                name: "beta"
            }
        );
        let e = read("# c\ntime[s],u[N*m],alpha[deg],beta[rad]\n").unwrap_err();
        assert!(
            matches!(
                e,
                CsvError::WrongUnit {
                    line: 2,
                    column: 3,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("[deg]"));
        let e = read(&format!("{head}\n# a note, \"quoted\"\n0,0,0\n")).unwrap_err();
        assert_eq!(
            e,
            CsvError::RowLength {
                line: 4,
                expected: 4,
                found: 3
            }
        );
        let e = read(&format!("{head}0,0,0,0\n0.01,0,NaN,0\n")).unwrap_err();
        assert_eq!(
            e,
            CsvError::NonFinite {
                line: 3,
                column: 3,
                name: "alpha".into()
            }
        );
        let e = read(&format!("{head}0,0,0,0\n0.01,0,0,0\n0.01,0,0,0\n")).unwrap_err();
        assert!(
            matches!(
                e,
                CsvError::NonMonotonicTime {
                    line: 4,
                    column: 1,
                    ..
                }
            ),
            "{e}"
        );
        let e = read(&format!("{head}0,0,x,0\n")).unwrap_err();
        assert!(e.to_string().starts_with("line 2 column 3 (alpha)"), "{e}");
        let e = read(&format!("{head}0,0,0\n")).unwrap_err();
        assert_eq!(
            e,
            CsvError::RowLength {
                line: 2,
                expected: 4,
                found: 3
            }
        );
        // Finite angles whose difference over the time step is not (issue 14: every
        // non-finite result is an error naming where it appeared).
        let e = read(&format!(
            "{head}0,0,1e308,0\n0.01,0,-1e308,0\n0.02,0,1e308,0\n0.03,0,0,0\n"
        ))
        .unwrap_err();
        assert_eq!(
            e,
            CsvError::DerivedNonFinite {
                row: 0,
                name: "alpha_rate"
            }
        );
    }

    #[test]
    fn splits_are_contiguous_blocks() {
        let t = sample_trajectory();
        let s = t.split(120, 40).unwrap();
        assert_eq!(s.train.len(), 120);
        assert_eq!(s.validation.time[0], t.time[120]);
        assert_eq!(s.test.time[0], t.time[160]);
        assert_eq!(s.test.len(), 40);
        assert!(t.split(150, 50).is_err());
    }

    #[test]
    fn quantisation_rounds_to_counts_and_noise_is_seeded() {
        let t = sample_trajectory();
        let m = Measurement {
            encoder_counts_per_rev: Some(2048),
            ..Measurement::default()
        };
        let q = m.apply(&t);
        let step = 2.0 * std::f64::consts::PI / 2048.0;
        for k in 0..q.len() {
            let counts = q.q[k][1] / step;
            assert!((counts - counts.round()).abs() < 1e-9);
            assert!((q.q[k][1] - t.q[k][1]).abs() <= 0.5 * step + 1e-12);
        }
        let noisy = Measurement {
            rate_noise: 0.1,
            seed: 4,
            ..Measurement::default()
        };
        assert_eq!(noisy.apply(&t), noisy.apply(&t));
        assert_ne!(noisy.apply(&t), t);
    }
}
