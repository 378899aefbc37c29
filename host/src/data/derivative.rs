//! Rates and accelerations from measured angles: the filter a rig's log needs, since a rig
//! measures angles only (the thesis obtains `q̇` by filtering `q`).
//!
//! [`DerivativeFilter::SavitzkyGolay`] fits a polynomial `q(t) ≈ Σ c_i (t − t_k)^i` of degree
//! `p` by least squares to the `2m + 1` samples around each sample `k` (a window shifted
//! inside the record at its ends) and takes `q̇_k = c_1`, `q̈_k = 2 c_2`: the Savitzky–Golay
//! smoothing differentiator (Savitzky & Golay 1964), written for any sample spacing. The
//! default is degree 4 over 31 samples (±150 ms at 100 Hz), the best of the filters `neurocan
//! study` compares on a quantised, noisy record of the default plant (section 7 of the study
//! report gives the table). The window trades noise for bias: a degree-`p` fit is exact for
//! polynomial motion up to degree `p`, and white measurement noise of σ on the angle reaches
//! the rate of a quadratic fit as `σ·√(3/(m(m+1)(2m+1)))/T` (T the sample period) instead of
//! central differences' `σ/(√2·T)` (a test checks both). [`DerivativeFilter::CentralDifference`]
//! is the unfiltered reference.
//!
//! **The held input.** The input is held from each sample to the next, so `q̈` jumps at every
//! sample with the input, and a symmetric estimate at `t_k` sees the mean of the two sides,
//! `(f(x_k, u_{k−1}) + f(x_k, u_k))/2`, not the sample's `f(x_k, u_k)` (on the default plant
//! under the thesis torque the jump alone is 17 % of α̈'s RMS). For a plant affine in its
//! input, as the pendulum is (torque, or voltage through the motor model), that mean is
//! exactly `f(x_k, ū_k)` with `ū_k = (u_{k−1} + u_k)/2`; so a trajectory whose accelerations
//! were derived says so ([`super::Trajectory::derived`]) and its identifier samples pair
//! them with `ū_k`. Measured against that target, the default filter's error on clean angles
//! is about 1 % of the RMS (study section 7).
//!
//! Rule a caller relies on: both return one value per sample, finite for finite input with
//! strictly increasing times; fewer than 3 samples give `None`.

use serde::{Deserialize, Serialize};

/// How derivatives are estimated from sampled angles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind", deny_unknown_fields)]
pub enum DerivativeFilter {
    /// Central differences (one-sided at the ends); the accelerations differentiate the
    /// rates again.
    CentralDifference,
    /// Savitzky–Golay: a polynomial of degree `order` fitted over `2·half_window + 1`
    /// samples.
    SavitzkyGolay {
        /// Samples on each side of the one estimated (at least 1).
        half_window: usize,
        /// Degree of the local polynomial (2 to 6, and below the window's width; default 4).
        #[serde(default = "default_order")]
        order: usize,
    },
}

fn default_order() -> usize {
    4
}

impl Default for DerivativeFilter {
    /// Savitzky–Golay, degree 4 over 31 samples (±150 ms at 100 Hz).
    fn default() -> Self {
        Self::SavitzkyGolay {
            half_window: 15,
            order: 4,
        }
    }
}

impl DerivativeFilter {
    /// Check the window; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            Self::SavitzkyGolay { half_window: 0, .. } => {
                Err("filter field `half_window` must be at least 1".into())
            }
            Self::SavitzkyGolay { half_window, .. } if *half_window > 1000 => {
                Err("filter field `half_window` must be at most 1000".into())
            }
            Self::SavitzkyGolay { order, .. } if !(2..=6).contains(order) => Err(format!(
                "filter field `order` = {order} must be 2 to 6 (the fit needs a second derivative)"
            )),
            Self::SavitzkyGolay { half_window, order } if *order > 2 * half_window => Err(format!(
                "filter field `order` = {order} needs more than {} samples: raise `half_window`",
                2 * half_window + 1
            )),
            _ => Ok(()),
        }
    }

    /// `(rate, acceleration)` of `values` sampled at `time`.
    pub fn apply(&self, time: &[f64], values: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
        if time.len() != values.len() || time.len() < 3 {
            return None;
        }
        match *self {
            Self::CentralDifference => {
                let rate = central_difference(time, values);
                let accel = central_difference(time, &rate);
                Some((rate, accel))
            }
            Self::SavitzkyGolay { half_window, order } => {
                Some(savitzky_golay(time, values, half_window, order))
            }
        }
    }
}

/// Central differences, one-sided at the ends.
pub fn central_difference(time: &[f64], values: &[f64]) -> Vec<f64> {
    let n = values.len();
    (0..n)
        .map(|k| {
            let (a, b) = match k {
                0 => (0, 1.min(n - 1)),
                _ if k == n - 1 => (n - 2, n - 1),
                _ => (k - 1, k + 1),
            };
            (values[b] - values[a]) / (time[b] - time[a])
        })
        .collect()
}

/// The least-squares polynomial fit of the module doc, at every sample.
fn savitzky_golay(
    time: &[f64],
    values: &[f64],
    half_window: usize,
    order: usize,
) -> (Vec<f64>, Vec<f64>) {
    let n = values.len();
    let width = (2 * half_window + 1).min(n);
    let terms = (order + 1).min(width);
    let mut rate = Vec::with_capacity(n);
    let mut accel = Vec::with_capacity(n);
    let mut normal = nalgebra::DMatrix::<f64>::zeros(terms, terms);
    let mut rhs = nalgebra::DVector::<f64>::zeros(terms);
    let mut moments = vec![0.0f64; 2 * terms - 1];
    for k in 0..n {
        let start = k.saturating_sub(half_window).min(n - width);
        let (t0, y0) = (time[k], values[k]);
        // Normal equations of y − y0 ≈ Σ c_i s^i with s = (t − t_k)/span (centred and scaled
        // for conditioning): sums of s^0..s^(2·order) and of y·s^0..s^order.
        let span = (time[start + width - 1] - time[start]).max(f64::MIN_POSITIVE);
        moments.fill(0.0);
        rhs.fill(0.0);
        for j in start..start + width {
            let d = (time[j] - t0) / span;
            let y = values[j] - y0;
            let mut p = 1.0;
            for (i, m) in moments.iter_mut().enumerate() {
                *m += p;
                if i < terms {
                    rhs[i] += y * p;
                }
                p *= d;
            }
        }
        for r in 0..terms {
            for c in 0..terms {
                normal[(r, c)] = moments[r + c];
            }
        }
        let coef = normal
            .clone()
            .lu()
            .solve(&rhs)
            .unwrap_or_else(|| nalgebra::DVector::zeros(terms));
        let c = |i: usize| if i < terms { coef[i] } else { 0.0 };
        rate.push(c(1) / span);
        accel.push(2.0 * c(2) / (span * span));
    }
    (rate, accel)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quadratic_is_differentiated_exactly() {
        let time: Vec<f64> = (0..50).map(|k| 0.01 * k as f64).collect();
        let q: Vec<f64> = time.iter().map(|t| 1.0 + 2.0 * t - 3.0 * t * t).collect();
        let (rate, accel) = DerivativeFilter::default().apply(&time, &q).unwrap();
        for (k, t) in time.iter().enumerate() {
            assert!((rate[k] - (2.0 - 6.0 * t)).abs() < 1e-9, "{k}: {}", rate[k]);
            assert!((accel[k] + 6.0).abs() < 1e-7, "{k}: {}", accel[k]);
        }
    }

    #[test]
    fn the_window_reduces_white_noise_as_stated() {
        // σ = 1e-3 rad of white noise at T = 10 ms; the rate noise of central differences is
        // σ/(√2 T) ≈ 0.0707 rad/s, of an 11-sample quadratic fit σ·√(3/(5·6·11))/T ≈ 0.00953.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 20_000;
        let time: Vec<f64> = (0..n).map(|k| 0.01 * k as f64).collect();
        let q: Vec<f64> = (0..n)
            .map(|_| 1e-3 * (rng.random::<f64>() - 0.5) * 12f64.sqrt())
            .collect();
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let (cd, _) = DerivativeFilter::CentralDifference
            .apply(&time, &q)
            .unwrap();
        let quadratic = DerivativeFilter::SavitzkyGolay {
            half_window: 5,
            order: 2,
        };
        let (sg, _) = quadratic.apply(&time, &q).unwrap();
        let (cd, sg) = (rms(&cd[10..n - 10]), rms(&sg[10..n - 10]));
        assert!((cd - 0.0707).abs() < 0.05 * 0.0707, "{cd}");
        assert!((sg - 0.00953).abs() < 0.05 * 0.00953, "{sg}");
        for (half_window, order) in [(0, 2), (5, 1), (5, 7), (2, 5)] {
            assert!(DerivativeFilter::SavitzkyGolay { half_window, order }
                .validate()
                .is_err());
        }
    }
}
