//! The state-variable filter: every signal of an acceleration regression filtered by one
//! low-pass kernel, so that the regression the identifier learns is the plant's own.
//!
//! Why: an identifier learns `[α̈, β̈] = f(u, α, β, α̇, β̇)` from pairs of state, input and
//! acceleration. From angle-only logs the accelerations must be estimated, and any estimate
//! smooths over several samples. A Savitzky–Golay window of ±15 samples smooths the
//! acceleration over 0.3 s while the input beside it is one raw sample. When the input moves
//! faster than that window, as under a state feedback plus an excitation held for 2 to 10
//! samples, the smoothed acceleration no longer follows the raw input. The regression then
//! gives the input far too small an effect and a feedback's share of it to the state. On a
//! QUBE's closed-loop records this took the input's gain from 41 to 1.5 (rad/s²)/V and
//! flipped the sign of the pendulum angle's.
//!
//! The remedy is the classical one of continuous-time identification (Young's state-variable
//! filter). Filter every signal of the equation with the same kernel `g`. For a linear plant
//! `α̈ = a·β + b·u` it follows that `g''∗α = a·(g∗β) + b·(g∗u)` exactly. Near upright the
//! plant is close to linear over the kernel's few samples. Here `g` is a Gaussian of
//! standard deviation `σ`, cut at ±4σ and normalised so that it passes constants, lines and
//! parabolas with their derivatives exact. The angles are sampled, so `g∗q`, `g'∗q` and
//! `g''∗q` are sums over the samples. The input is held from each sample to the next, so
//! `g∗u` is exact for it: sample `j` weighs `∫` of `g` over its hold interval (differences of
//! the Gaussian's CDF).
//!
//! The rule a caller relies on: [`filter`] returns a trajectory whose every sample holds
//! filtered angles, rates, accelerations *and* input, all centred on that sample's time. It
//! is meant for one-step acceleration training only: the input is no longer the one that
//! was applied, so never simulate the plant under it. The first and last `⌈4σ⌉ + 1` samples
//! of a record are dropped, because the kernel does not fit there.

use thiserror::Error;

use super::Trajectory;

/// Why a record cannot be filtered.
#[derive(Debug, Error, PartialEq)]
pub enum StateVariableError {
    /// `sigma` is not a positive number of samples of at most 20.
    #[error("the state-variable filter's sigma = {0} must be above 0 and at most 20 samples")]
    Sigma(f64),
    /// The record's samples are not evenly spaced.
    #[error(
        "sample {index}: the time step is {step} s where the record's first is {period} s; \
         the state-variable filter needs evenly spaced samples (a gap splits a record)"
    )]
    Uneven {
        /// The sample after the step.
        index: usize,
        /// That step (s).
        step: f64,
        /// The record's first step (s).
        period: f64,
    },
}

/// The Gaussian's cumulative distribution at `t` for standard deviation `sigma`.
fn cdf(t: f64, sigma: f64) -> f64 {
    0.5 * libm::erfc(-t / (sigma * std::f64::consts::SQRT_2))
}

/// The sampled kernel and its two derivatives on `τ = j·dt`, `j = −h..=h`, normalised by the
/// moment conditions: `Σ g·dt = 1`, `Σ τ·g'·dt = −1`, `Σ τ²/2·g''·dt = 1` (a constant, a line
/// and a parabola pass with their derivatives exact).
fn kernels(h: usize, dt: f64, sigma: f64) -> [Vec<f64>; 3] {
    let taus: Vec<f64> = (0..=2 * h).map(|i| (i as f64 - h as f64) * dt).collect();
    let g: Vec<f64> = taus
        .iter()
        .map(|t| (-t * t / (2.0 * sigma * sigma)).exp())
        .collect();
    let g1: Vec<f64> = taus
        .iter()
        .zip(&g)
        .map(|(t, g)| -t / (sigma * sigma) * g)
        .collect();
    let g2: Vec<f64> = taus
        .iter()
        .zip(&g)
        .map(|(t, g)| (t * t / sigma.powi(4) - 1.0 / (sigma * sigma)) * g)
        .collect();
    let scale = |k: Vec<f64>, moment: f64| -> Vec<f64> { k.iter().map(|v| v / moment).collect() };
    let m0: f64 = g.iter().sum::<f64>() * dt;
    let g = scale(g, m0);
    let m1: f64 = -taus.iter().zip(&g1).map(|(t, v)| t * v).sum::<f64>() * dt;
    // The odd moments of g and g'' and the even ones of g' vanish by symmetry; the sampled
    // g'' still has a small zeroth moment, which would add a multiple of the angle itself
    // to the acceleration: take it out with g.
    let z: f64 = g2.iter().sum::<f64>() * dt;
    let g2: Vec<f64> = g2.iter().zip(&g).map(|(v, g)| v - z * g).collect();
    let m2: f64 = taus
        .iter()
        .zip(&g2)
        .map(|(t, v)| 0.5 * t * t * v)
        .sum::<f64>()
        * dt;
    [g, scale(g1, m1), scale(g2, m2)]
}

/// `record` through the state-variable filter of standard deviation `sigma_samples` sample
/// periods (see the module doc). Records too short for the kernel give an empty trajectory.
pub fn filter(record: &Trajectory, sigma_samples: f64) -> Result<Trajectory, StateVariableError> {
    if !(sigma_samples.is_finite() && sigma_samples > 0.0 && sigma_samples <= 20.0) {
        return Err(StateVariableError::Sigma(sigma_samples));
    }
    let n = record.len();
    let h = (4.0 * sigma_samples).ceil() as usize;
    let mut out = record.slice(0, 0);
    out.derived = false;
    if n < 2 * h + 3 {
        return Ok(out);
    }
    let dt = record.time[1] - record.time[0];
    for (index, w) in record.time.windows(2).enumerate() {
        let step = w[1] - w[0];
        if !(step > 0.0 && (step - dt).abs() <= 1e-3 * dt) {
            return Err(StateVariableError::Uneven {
                index: index + 1,
                step,
                period: dt,
            });
        }
    }
    let sigma = sigma_samples * dt;
    let [g0, g1, g2] = kernels(h, dt, sigma);
    // The held input: sample j (held over [t_j, t_j + dt)) weighs ∫ g(t_k − s) ds over its
    // interval; with m = k − j that is cdf(m·dt) − cdf((m − 1)·dt), m = −h..=h + 1.
    let hold: Vec<f64> = (0..=2 * h + 1)
        .map(|i| {
            let m = i as f64 - h as f64;
            cdf(m * dt, sigma) - cdf((m - 1.0) * dt, sigma)
        })
        .collect();
    // Sample k needs angles k − h..=k + h and inputs k − h − 1..=k + h.
    for k in h + 1..n - h {
        let conv = |kernel: &[f64], c: usize| -> f64 {
            // (g ∗ q)(t_k) = Σ_j g(τ_j)·q(t_k − τ_j)·dt, τ_j = (i − h)·dt.
            kernel
                .iter()
                .enumerate()
                .map(|(i, g)| g * record.q[k + h - i][c])
                .sum::<f64>()
                * dt
        };
        let input: f64 = hold
            .iter()
            .enumerate()
            .map(|(i, w)| w * record.input[k + h - i])
            .sum();
        out.time.push(record.time[k]);
        out.input.push(input);
        out.q.push([conv(&g0, 0), conv(&g0, 1)]);
        out.qd.push([conv(&g1, 0), conv(&g1, 1)]);
        out.qdd.push([conv(&g2, 0), conv(&g2, 1)]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::InputUnit;

    /// A record of `α(t)`, `β(t)` sampled at `dt` under the held input `u`.
    fn record(
        n: usize,
        dt: f64,
        q: impl Fn(f64) -> [f64; 2],
        u: impl Fn(usize) -> f64,
    ) -> Trajectory {
        let time: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
        Trajectory {
            q: time.iter().map(|&t| q(t)).collect(),
            qd: vec![[0.0; 2]; n],
            qdd: vec![[0.0; 2]; n],
            input: (0..n).map(u).collect(),
            input_unit: InputUnit::Torque,
            time,
            derived: true,
        }
    }

    #[test]
    fn a_parabola_passes_with_its_derivatives_exact() {
        let t = record(60, 0.01, |t| [3.0 * t * t - t + 0.5, -2.0 * t * t], |_| 1.5);
        let f = filter(&t, 2.0).unwrap();
        assert_eq!(f.len(), 60 - 2 * 8 - 1);
        for k in 0..f.len() {
            let s = f.time[k];
            // Smoothing a parabola adds q''·σ²/2 (σ = 0.02 s).
            assert!(
                (f.q[k][0] - (3.0 * s * s - s + 0.5 + 3.0 * 0.02f64.powi(2))).abs() < 1e-5,
                "{k}"
            );
            assert!((f.qd[k][0] - (6.0 * s - 1.0)).abs() < 1e-6, "{k}");
            assert!((f.qdd[k][0] - 6.0).abs() < 1e-6, "{k}");
            assert!((f.qdd[k][1] + 4.0).abs() < 1e-6, "{k}");
            assert!(
                (f.input[k] - 1.5).abs() < 1e-4,
                "a held constant passes: {}",
                f.input[k]
            );
            assert!(!f.derived);
        }
    }

    /// The property the filter exists for: a linear plant `α̈ = a·β + b·u` under a fast,
    /// held input keeps its equation through the filter; the raw input does not.
    #[test]
    fn a_linear_plant_keeps_its_equation_under_a_fast_held_input() {
        let (a, b, dt) = (-3.0, 40.0, 0.01);
        // β is a slow known signal, u switches every 3 samples; integrate α exactly per hold.
        let n = 200;
        let u = |k: usize| if (k / 3) % 2 == 0 { 1.0 } else { -0.7 };
        let beta = |t: f64| 0.1 * (2.0 * t).sin();
        let mut alpha = vec![0.0f64; n];
        let (mut x, mut v) = (0.0f64, 0.0f64);
        for (k, alpha) in alpha.iter_mut().enumerate() {
            *alpha = x;
            // Fine steps within the hold, exact for the acceleration a·β(t) + b·u_k held
            // over each.
            let steps = 1000;
            let h = dt / steps as f64;
            for s in 0..steps {
                let t = k as f64 * dt + s as f64 * h;
                let acc = a * beta(t) + b * u(k);
                x += v * h + 0.5 * acc * h * h;
                v += acc * h;
            }
        }
        let mut t = record(n, dt, |t| [0.0, beta(t)], u);
        for (q, alpha) in t.q.iter_mut().zip(&alpha) {
            q[0] = *alpha;
        }
        let f = filter(&t, 2.0).unwrap();
        let worst = (0..f.len())
            .map(|k| (f.qdd[k][0] - (a * f.q[k][1] + b * f.input[k])).abs())
            .fold(0.0, f64::max);
        // Against |b·u| up to 40 rad/s²: the equation holds to 0.125 % of the input's term.
        assert!(worst < 0.05, "filtered equation residual {worst}");
        // The raw input beside the filtered acceleration misses by the input's swing.
        let raw = (0..f.len())
            .map(|k| (f.qdd[k][0] - (a * f.q[k][1] + b * t.input[k + 9])).abs())
            .fold(0.0, f64::max);
        assert!(raw > 10.0, "raw input residual {raw}");
    }

    #[test]
    fn bad_settings_and_uneven_records_are_refused_by_name() {
        let t = record(60, 0.01, |_| [0.0; 2], |_| 0.0);
        assert_eq!(filter(&t, 0.0), Err(StateVariableError::Sigma(0.0)));
        assert!(filter(&t, f64::NAN).is_err());
        let mut gap = t.clone();
        gap.time[30] += 0.005;
        let err = filter(&gap, 2.0).unwrap_err();
        assert!(
            matches!(err, StateVariableError::Uneven { index: 30, .. }),
            "{err}"
        );
        assert!(filter(&t.slice(0, 10), 2.0).unwrap().is_empty());
    }
}
