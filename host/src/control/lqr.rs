//! Discrete LQR design for the firmware's four-state feedback.
//!
//! The continuous linearisation `ẋ = A·x + B·u` is discretised with a zero-order hold at
//! the control period (matrix exponential of the augmented matrix), the discrete Riccati
//! equation is iterated to convergence, and the design is refused unless the closed loop
//! `Φ − Γ·K` has every eigenvalue strictly inside the unit circle.

use nalgebra::{SMatrix, SVector};
use thiserror::Error;

/// A continuous-time linear model `ẋ = A·x + B·u` with `N` states and one input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearModel<const N: usize> {
    /// State matrix.
    pub a: SMatrix<f64, N, N>,
    /// Input matrix (one input).
    pub b: SVector<f64, N>,
}

/// The same model discretised with a zero-order hold: `x[k+1] = Φ·x[k] + Γ·u[k]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiscreteModel<const N: usize> {
    /// State transition `Φ = e^{A·T}`.
    pub phi: SMatrix<f64, N, N>,
    /// Input matrix `Γ = ∫₀ᵀ e^{A·s} ds · B`.
    pub gamma: SVector<f64, N>,
    /// Sample period `T` (s).
    pub period: f64,
}

/// Why an LQR design failed.
#[derive(Debug, Error, PartialEq)]
pub enum LqrError {
    /// The period is not positive and finite.
    #[error("LQR: sample period {0} s must be positive and finite")]
    Period(f64),
    /// The Riccati iteration did not converge.
    #[error("LQR: Riccati iteration did not converge in {iterations} iterations (last relative change {change:.3e})")]
    NoConvergence {
        /// Iterations run.
        iterations: usize,
        /// Relative change of `P` in the last iteration.
        change: f64,
    },
    /// `R + Γᵀ·P·Γ` was not positive.
    #[error("LQR: R + ΓᵀPΓ = {0} is not positive (R must be positive)")]
    NotPositive(f64),
    /// The designed loop is not stable.
    #[error("LQR: closed-loop spectral radius {0:.6} is not below 1")]
    Unstable(f64),
}

/// The LQR result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LqrDesign<const N: usize> {
    /// Gains for `u = −K·x`.
    pub gains: SVector<f64, N>,
    /// The Riccati solution `P`.
    pub riccati: SMatrix<f64, N, N>,
    /// Largest closed-loop eigenvalue modulus of `Φ − Γ·K`.
    pub spectral_radius: f64,
    /// Riccati iterations to convergence.
    pub iterations: usize,
}

impl<const N: usize> LinearModel<N> {
    /// Zero-order-hold discretisation at `period`.
    pub fn discretise(&self, period: f64) -> Result<DiscreteModel<N>, LqrError> {
        if !(period.is_finite() && period > 0.0) {
            return Err(LqrError::Period(period));
        }
        // exp([[A, B], [0, 0]]·T) = [[Φ, Γ], [0, 1]].
        let mut m = nalgebra::DMatrix::<f64>::zeros(N + 1, N + 1);
        m.view_mut((0, 0), (N, N)).copy_from(&(self.a * period));
        m.view_mut((0, N), (N, 1)).copy_from(&(self.b * period));
        let e = m.exp();
        Ok(DiscreteModel {
            phi: SMatrix::from_fn(|i, j| e[(i, j)]),
            gamma: SVector::from_fn(|i, _| e[(i, N)]),
            period,
        })
    }
}

/// Spectral radius of a square matrix.
pub fn spectral_radius<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    nalgebra::DMatrix::from_fn(N, N, |i, j| m[(i, j)])
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// The coefficients `[c_0, …, c_{N−1}]` of the characteristic polynomial
/// `det(zI − M) = z^N + c_{N−1} z^{N−1} + … + c_0`, by the Faddeev–LeVerrier recursion
/// (exact arithmetic up to rounding; fine for the 4 × 4 loops here).
pub fn characteristic_polynomial<const N: usize>(m: &SMatrix<f64, N, N>) -> SVector<f64, N> {
    let mut coefficients = SVector::<f64, N>::zeros();
    let mut acc = SMatrix::<f64, N, N>::zeros();
    let mut c_prev = 1.0;
    for k in 1..=N {
        acc = m * acc + SMatrix::<f64, N, N>::identity() * c_prev;
        let c = -(m * acc).trace() / k as f64;
        coefficients[N - k] = c;
        c_prev = c;
    }
    coefficients
}

impl<const N: usize> DiscreteModel<N> {
    /// State feedback `u = −K·x` that gives the loop `Φ − Γ·K` the characteristic polynomial
    /// `poly` (coefficients as [`characteristic_polynomial`] returns them), by Ackermann's
    /// formula `K = e_Nᵀ · C⁻¹ · p(Φ)` with the controllability matrix `C = [Γ ΦΓ … Φ^{N−1}Γ]`.
    /// `None` if the model is not controllable.
    pub fn place(&self, poly: &SVector<f64, N>) -> Option<SVector<f64, N>> {
        let mut controllability = SMatrix::<f64, N, N>::zeros();
        let mut column = self.gamma;
        for j in 0..N {
            controllability.set_column(j, &column);
            column = self.phi * column;
        }
        let inverse = controllability.try_inverse()?;
        // p(Φ) = Φ^N + c_{N−1} Φ^{N−1} + … + c_0 I, by Horner's rule.
        let mut p = SMatrix::<f64, N, N>::identity();
        for k in (0..N).rev() {
            p = p * self.phi + SMatrix::<f64, N, N>::identity() * poly[k];
        }
        let last = inverse.row(N - 1);
        let gains = (last * p).transpose();
        gains.iter().all(|g| g.is_finite()).then_some(gains)
    }

    /// The closed loop `Φ − Γ·K` for `u = −K·x`.
    pub fn closed_loop(&self, gains: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.phi - self.gamma * gains.transpose()
    }

    /// Solve the discrete Riccati equation for weights `q` (states) and `r` (input) by
    /// fixed-point iteration until the relative change of `P` is below `1e-10`, and check
    /// that the loop is stable.
    pub fn lqr(&self, q: &SMatrix<f64, N, N>, r: f64) -> Result<LqrDesign<N>, LqrError> {
        const MAX_ITERATIONS: usize = 100_000;
        const TOLERANCE: f64 = 1e-10;
        let (phi, gamma) = (&self.phi, &self.gamma);
        let mut p = *q;
        let mut change = f64::INFINITY;
        for iteration in 1..=MAX_ITERATIONS {
            let s = r + (gamma.transpose() * p * gamma).x;
            if s.is_nan() || s <= 0.0 {
                return Err(LqrError::NotPositive(s));
            }
            let pg = p * gamma;
            let next =
                q + phi.transpose() * p * phi - phi.transpose() * pg * pg.transpose() * phi / s;
            let next = 0.5 * (next + next.transpose());
            change = (next - p).norm() / next.norm().max(f64::MIN_POSITIVE);
            p = next;
            if change < TOLERANCE {
                let s = r + (gamma.transpose() * p * gamma).x;
                let gains = (gamma.transpose() * p * phi).transpose() / s;
                let radius = spectral_radius(&self.closed_loop(&gains));
                if radius.is_nan() || radius >= 1.0 {
                    return Err(LqrError::Unstable(radius));
                }
                return Ok(LqrDesign {
                    gains,
                    riccati: p,
                    spectral_radius: radius,
                    iterations: iteration,
                });
            }
            if !change.is_finite() {
                break;
            }
        }
        Err(LqrError::NoConvergence {
            iterations: MAX_ITERATIONS,
            change,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placement_gives_the_wanted_characteristic_polynomial() {
        let model = LinearModel::<4> {
            a: SMatrix::<f64, 4, 4>::new(
                0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -3.0, -16.0, 0.2, 0.0, 26.0, 12.0,
                -1.4,
            ),
            b: SVector::<f64, 4>::new(0.0, 0.0, 8.0, -6.0),
        };
        let d = model.discretise(0.01).unwrap();
        // Poles at 0.9, 0.95 and 0.8 ± 0.1i.
        let poly = |roots: &[(f64, f64)]| {
            // Multiply (z − r) for real roots and (z² − 2a z + a² + b²) for pairs.
            let mut c = vec![1.0];
            for &(re, im) in roots {
                let factor: Vec<f64> = if im == 0.0 {
                    vec![-re, 1.0]
                } else {
                    vec![re * re + im * im, -2.0 * re, 1.0]
                };
                let mut out = vec![0.0; c.len() + factor.len() - 1];
                for (i, a) in c.iter().enumerate() {
                    for (j, b) in factor.iter().enumerate() {
                        out[i + j] += a * b;
                    }
                }
                c = out;
            }
            SVector::<f64, 4>::from_iterator(c.into_iter().take(4))
        };
        let want = poly(&[(0.9, 0.0), (0.95, 0.0), (0.8, 0.1)]);
        let k = d.place(&want).unwrap();
        let got = characteristic_polynomial(&d.closed_loop(&k));
        assert!((got - want).norm() < 1e-9, "{got} vs {want}");
    }

    /// Double integrator: ZOH has a closed form, and the open loop is marginally stable.
    #[test]
    fn double_integrator_discretisation_and_lqr() {
        let model = LinearModel::<2> {
            a: SMatrix::<f64, 2, 2>::new(0.0, 1.0, 0.0, 0.0),
            b: SVector::<f64, 2>::new(0.0, 1.0),
        };
        let t = 0.01;
        let d = model.discretise(t).unwrap();
        assert!((d.phi - SMatrix::<f64, 2, 2>::new(1.0, t, 0.0, 1.0)).norm() < 1e-12);
        assert!((d.gamma - SVector::<f64, 2>::new(0.5 * t * t, t)).norm() < 1e-12);
        let design = d.lqr(&SMatrix::<f64, 2, 2>::identity(), 1.0).unwrap();
        assert!(design.spectral_radius < 1.0);
        // The continuous LQR of a double integrator with Q = I, R = 1 has K = [1, √3];
        // the discrete one at 10 ms is close.
        assert!((design.gains.x - 1.0).abs() < 0.02, "{}", design.gains);
        assert!(
            (design.gains.y - 3f64.sqrt()).abs() < 0.02,
            "{}",
            design.gains
        );
        // P solves the DARE.
        let p = design.riccati;
        let s = 1.0 + (d.gamma.transpose() * p * d.gamma).x;
        let residual = SMatrix::<f64, 2, 2>::identity() + d.phi.transpose() * p * d.phi
            - d.phi.transpose() * p * d.gamma * d.gamma.transpose() * p * d.phi / s
            - p;
        assert!(residual.norm() < 1e-6 * p.norm(), "{residual}");
    }

    #[test]
    fn bad_period_is_refused() {
        let model = LinearModel::<1> {
            a: SMatrix::<f64, 1, 1>::new(1.0),
            b: SVector::<f64, 1>::new(1.0),
        };
        assert_eq!(model.discretise(0.0), Err(LqrError::Period(0.0)));
    }
}
