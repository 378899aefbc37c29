//! Fixed-step fourth-order Runge–Kutta, sampled at the data rate.
//!
//! The input is held constant over one sample period (zero-order hold, as a digital
//! controller or a logged data set applies it). One call of [`Integrator::step`] advances
//! one sample period in `substeps` equal RK4 steps, so the internal step is configurable
//! while the trajectory is always sampled exactly at the data rate. The arithmetic is a
//! fixed sequence of `+ - * /` on `f64` (no `mul_add`), so results are bit-identical across
//! targets for the same [`Dynamics`].

use core::fmt;

/// A continuous-time plant `ẋ = f(x, u)` with `N` states and one scalar input.
pub trait Dynamics<const N: usize> {
    /// The state derivative at state `x` under input `u`.
    fn derivative(&self, x: &[f64; N], u: f64) -> [f64; N];
}

/// A reference to dynamics is the same dynamics, so a `&dyn Dynamics<N>` goes where sized
/// dynamics are asked for (the integrators and the closed loops take `D: Dynamics<N>`).
impl<const N: usize, D: Dynamics<N> + ?Sized> Dynamics<N> for &D {
    fn derivative(&self, x: &[f64; N], u: f64) -> [f64; N] {
        (**self).derivative(x, u)
    }
}

/// Why an integrator cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum StepError {
    /// The sample period is zero, negative or not finite.
    SamplePeriod,
    /// The number of internal steps per sample is zero.
    Substeps,
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SamplePeriod => f.write_str("sample_period must be positive and finite"),
            Self::Substeps => f.write_str("substeps must be at least 1"),
        }
    }
}

impl core::error::Error for StepError {}

/// RK4 with `substeps` internal steps per sample period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Integrator {
    sample_period: f64,
    substeps: u32,
    internal_step: f64,
}

impl Integrator {
    /// The thesis' data rate (10 ms) with a 1 ms internal step.
    pub const DEFAULT: Self = Self {
        sample_period: super::SAMPLE_PERIOD,
        substeps: 10,
        internal_step: super::SAMPLE_PERIOD / 10.0,
    };

    /// An integrator advancing `sample_period` seconds per [`Self::step`] in `substeps` steps.
    pub fn new(sample_period: f64, substeps: u32) -> Result<Self, StepError> {
        if !(sample_period.is_finite() && sample_period > 0.0) {
            return Err(StepError::SamplePeriod);
        }
        if substeps == 0 {
            return Err(StepError::Substeps);
        }
        Ok(Self {
            sample_period,
            substeps,
            internal_step: sample_period / substeps as f64,
        })
    }

    /// Seconds per sample.
    pub fn sample_period(&self) -> f64 {
        self.sample_period
    }

    /// Internal RK4 steps per sample.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// The internal step in seconds.
    pub fn internal_step(&self) -> f64 {
        self.internal_step
    }

    /// Advance `x` by one sample period with the input `u` held constant.
    pub fn step<const N: usize, D: Dynamics<N>>(
        &self,
        plant: &D,
        x: &[f64; N],
        u: f64,
    ) -> [f64; N] {
        let mut state = *x;
        for _ in 0..self.substeps {
            state = rk4_step(plant, &state, u, self.internal_step);
        }
        state
    }
}

impl Default for Integrator {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// One classical RK4 step of length `h`.
pub fn rk4_step<const N: usize, D: Dynamics<N>>(
    plant: &D,
    x: &[f64; N],
    u: f64,
    h: f64,
) -> [f64; N] {
    let half = 0.5 * h;
    let k1 = plant.derivative(x, u);
    let k2 = plant.derivative(&offset(x, &k1, half), u);
    let k3 = plant.derivative(&offset(x, &k2, half), u);
    let k4 = plant.derivative(&offset(x, &k3, h), u);
    let sixth = h / 6.0;
    let mut out = *x;
    for (i, value) in out.iter_mut().enumerate() {
        let slope = k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i];
        *value += sixth * slope;
    }
    out
}

fn offset<const N: usize>(x: &[f64; N], k: &[f64; N], h: f64) -> [f64; N] {
    let mut out = *x;
    for (value, slope) in out.iter_mut().zip(k) {
        *value += h * slope;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Decay;
    impl Dynamics<1> for Decay {
        fn derivative(&self, x: &[f64; 1], _u: f64) -> [f64; 1] {
            [-x[0]]
        }
    }

    #[test]
    fn rk4_matches_the_exponential_to_fourth_order() {
        let coarse = Integrator::new(0.1, 1).unwrap();
        let fine = Integrator::new(0.1, 2).unwrap();
        let (mut a, mut b) = ([1.0], [1.0]);
        for _ in 0..10 {
            a = coarse.step(&Decay, &a, 0.0);
            b = fine.step(&Decay, &b, 0.0);
        }
        let exact = libm::exp(-1.0);
        let (ea, eb) = ((a[0] - exact).abs(), (b[0] - exact).abs());
        assert!(ea < 1e-6, "coarse error {ea}");
        // Halving the step divides a fourth-order error by about 16.
        let ratio = ea / eb;
        assert!((12.0..20.0).contains(&ratio), "error ratio {ratio}");
    }

    #[test]
    fn bad_steps_are_refused() {
        assert_eq!(Integrator::new(0.0, 1), Err(StepError::SamplePeriod));
        assert_eq!(Integrator::new(-0.01, 1), Err(StepError::SamplePeriod));
        assert_eq!(Integrator::new(f64::NAN, 1), Err(StepError::SamplePeriod));
        assert_eq!(Integrator::new(0.01, 0), Err(StepError::Substeps));
    }
}
