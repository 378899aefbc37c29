//! Gain design for the firmware controllers from a model of the accelerations.
//!
//! A model is anything that gives `[α̈, β̈]` for a state `[α, β, α̇, β̇]` and a torque: the
//! identified net (the thesis' route) or the plant. [`linearise`] takes central differences
//! around the upright equilibrium; the PD and NCTC gains place the pendulum-error poles at
//! `ω_n, ζ` (so the two compare on equal terms), the LQR gains come from
//! [`super::lqr`] at the control period, and the NCTC arm-state gains from an LQR on the
//! feedback-linearised model, whose input is the wanted pendulum acceleration `a`
//! (`β̈ = a`, `α̈ = ∂n_CR/∂a · a + ∂n_CR/∂x · x`).

use nalgebra::{SMatrix, SVector};
use neurocan_firmware::control::{EnvelopePolicy, LqrConfig, NctcConfig, PdConfig, SafeLaw};

use super::lqr::{LinearModel, LqrDesign, LqrError};

/// Accelerations `[α̈, β̈]` of a model at state `x` under torque `u`.
pub trait AccelerationModel {
    /// `[α̈, β̈]`.
    fn accelerations(&self, x: &[f64; 4], u: f64) -> [f64; 2];
}

impl<F: Fn(&[f64; 4], f64) -> [f64; 2]> AccelerationModel for F {
    fn accelerations(&self, x: &[f64; 4], u: f64) -> [f64; 2] {
        self(x, u)
    }
}

/// Linearise `model` at `x = 0, u = 0` by central differences of step `h` into
/// `ẋ = A·x + B·u` on `[α, β, α̇, β̇]`; the offset `model(0, 0)` is returned too (an exact
/// model gives zero there, a net a small bias: the thesis' "offset").
pub fn linearise(model: &impl AccelerationModel, h: f64) -> (LinearModel<4>, [f64; 2]) {
    let zero = [0.0; 4];
    let mut a = SMatrix::<f64, 4, 4>::zeros();
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    for j in 0..4 {
        let mut plus = zero;
        let mut minus = zero;
        plus[j] = h;
        minus[j] = -h;
        let (p, m) = (
            model.accelerations(&plus, 0.0),
            model.accelerations(&minus, 0.0),
        );
        a[(2, j)] = (p[0] - m[0]) / (2.0 * h);
        a[(3, j)] = (p[1] - m[1]) / (2.0 * h);
    }
    let (p, m) = (
        model.accelerations(&zero, h),
        model.accelerations(&zero, -h),
    );
    let b = SVector::<f64, 4>::new(
        0.0,
        0.0,
        (p[0] - m[0]) / (2.0 * h),
        (p[1] - m[1]) / (2.0 * h),
    );
    (LinearModel { a, b }, model.accelerations(&zero, 0.0))
}

/// Wanted pole pair of the pendulum-angle error: `s² + 2ζω_n s + ω_n²`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorPoles {
    /// Natural frequency (rad/s).
    pub omega: f64,
    /// Damping ratio.
    pub zeta: f64,
}

/// PD gains placing the linearised pendulum loop `β̈ = a_β·β + d_β·β̇ + b_β·u` at `poles`
/// (the arm coupling is left out, as a PD on `β` cannot act on it). Signed gains.
pub fn pd_gains(
    model: &LinearModel<4>,
    poles: ErrorPoles,
    period: f64,
    torque_limit: f64,
) -> PdConfig {
    let (a_beta, d_beta, b_beta) = (model.a[(3, 1)], model.a[(3, 3)], model.b[3]);
    // u = kp·(−β) + kd·(−β̇): β̈ = (a − b kp) β + (d − b kd) β̇ = −ω² β − 2ζω β̇.
    let kp = (a_beta + poles.omega * poles.omega) / b_beta;
    let kd = (d_beta + 2.0 * poles.zeta * poles.omega) / b_beta;
    PdConfig {
        kp: kp as f32,
        kd: kd as f32,
        period: period as f32,
        torque_limit: torque_limit as f32,
    }
}

/// Limits of the NCTC that come from the inverse nets' training ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NctcLimits {
    /// `|a|` the computed-reference net was trained on (rad/s²).
    pub pendulum_accel: f64,
    /// `|α̈|` the inverse-dynamics net was trained on (rad/s²).
    pub arm_accel: f64,
    /// Clamp on `|∫e|` (rad·s).
    pub integral: f64,
}

/// Plain NCTC: `L0 = ω_n²`, `L1 = 2ζω_n`.
pub fn nctc_gains(
    poles: ErrorPoles,
    limits: NctcLimits,
    period: f64,
    torque_limit: f64,
    fallback: SafeLaw,
) -> NctcConfig {
    NctcConfig {
        l0: (poles.omega * poles.omega) as f32,
        l1: (2.0 * poles.zeta * poles.omega) as f32,
        ki: 0.0,
        integral_limit: limits.integral as f32,
        arm_gains: [0.0, 0.0],
        pendulum_accel_limit: limits.pendulum_accel as f32,
        arm_accel_limit: limits.arm_accel as f32,
        period: period as f32,
        torque_limit: torque_limit as f32,
        fallback,
        envelope_policy: EnvelopePolicy::Fallback,
    }
}

/// NCTC with integral action: the error obeys `s³ + L1 s² + L0 s + K_i` with the pole pair
/// `poles` and a real pole at `−ω_n`.
pub fn nctc_integral_gains(
    poles: ErrorPoles,
    limits: NctcLimits,
    period: f64,
    torque_limit: f64,
    fallback: SafeLaw,
) -> NctcConfig {
    let (w, z) = (poles.omega, poles.zeta);
    let p = w;
    NctcConfig {
        l0: (w * w + 2.0 * z * w * p) as f32,
        l1: (2.0 * z * w + p) as f32,
        ki: (p * w * w) as f32,
        ..nctc_gains(poles, limits, period, torque_limit, fallback)
    }
}

/// The feedback-linearised model with the wanted pendulum acceleration `a` as input, from
/// the computed-reference map `α̈ = n_CR(a, x)` linearised as `α̈ = c_a·a + c·x`.
pub fn feedback_linearised(c_a: f64, c_x: [f64; 4]) -> LinearModel<4> {
    let mut a = SMatrix::<f64, 4, 4>::zeros();
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    for (j, c) in c_x.iter().enumerate() {
        a[(2, j)] = *c;
    }
    LinearModel {
        a,
        b: SVector::<f64, 4>::new(0.0, 0.0, c_a, 1.0),
    }
}

/// NCTC with arm-state feedback: `a = −K_v·x̃` with `K_v` from an LQR on
/// [`feedback_linearised`], so `L0 = K_v[β]`, `L1 = K_v[β̇]` and the arm gains are
/// `K_v[α], K_v[α̇]`.
pub fn nctc_arm_gains(
    virtual_model: &LinearModel<4>,
    q: &SMatrix<f64, 4, 4>,
    r: f64,
    limits: NctcLimits,
    period: f64,
    torque_limit: f64,
    fallback: SafeLaw,
) -> Result<(NctcConfig, LqrDesign<4>), LqrError> {
    let design = virtual_model.discretise(period)?.lqr(q, r)?;
    let k = design.gains;
    let config = NctcConfig {
        l0: k[1] as f32,
        l1: k[3] as f32,
        ki: 0.0,
        integral_limit: limits.integral as f32,
        arm_gains: [k[0] as f32, k[2] as f32],
        pendulum_accel_limit: limits.pendulum_accel as f32,
        arm_accel_limit: limits.arm_accel as f32,
        period: period as f32,
        torque_limit: torque_limit as f32,
        fallback,
        envelope_policy: EnvelopePolicy::Fallback,
    };
    Ok((config, design))
}

/// NCTC with arm-state feedback whose feedback-linearised loop has the characteristic
/// polynomial `poly` (see [`super::lqr::characteristic_polynomial`]): typically the closed
/// loop of the torque LQR, raised to the power `speed` (`z → z^speed` on its poles, so 2
/// halves every time constant). `None` if the feedback-linearised model is not controllable.
pub fn nctc_placed_gains(
    virtual_model: &LinearModel<4>,
    poles: &[nalgebra::Complex<f64>],
    speed: f64,
    limits: NctcLimits,
    period: f64,
    torque_limit: f64,
    fallback: SafeLaw,
) -> Option<NctcConfig> {
    let moved: Vec<nalgebra::Complex<f64>> = poles.iter().map(|z| z.powf(speed)).collect();
    let poly = polynomial_from_roots(&moved)?;
    let k = virtual_model.discretise(period).ok()?.place(&poly)?;
    Some(NctcConfig {
        l0: k[1] as f32,
        l1: k[3] as f32,
        ki: 0.0,
        integral_limit: limits.integral as f32,
        arm_gains: [k[0] as f32, k[2] as f32],
        pendulum_accel_limit: limits.pendulum_accel as f32,
        arm_accel_limit: limits.arm_accel as f32,
        period: period as f32,
        torque_limit: torque_limit as f32,
        fallback,
        envelope_policy: EnvelopePolicy::Fallback,
    })
}

/// The monic polynomial with roots `roots` (4 of them, complex ones in conjugate pairs) as
/// `[c_0, …, c_3]`; `None` for another count or a complex result.
pub fn polynomial_from_roots(roots: &[nalgebra::Complex<f64>]) -> Option<SVector<f64, 4>> {
    if roots.len() != 4 {
        return None;
    }
    let mut c = vec![nalgebra::Complex::new(1.0, 0.0)];
    for r in roots {
        let mut out = vec![nalgebra::Complex::new(0.0, 0.0); c.len() + 1];
        for (i, a) in c.iter().enumerate() {
            out[i + 1] += a;
            out[i] -= a * r;
        }
        c = out;
    }
    if c.iter().any(|z| z.im.abs() > 1e-9 * z.norm().max(1.0)) {
        return None;
    }
    Some(SVector::<f64, 4>::from_iterator(
        c.iter().take(4).map(|z| z.re),
    ))
}

/// The eigenvalues of a 4 × 4 loop matrix.
pub fn poles(m: &SMatrix<f64, 4, 4>) -> Vec<nalgebra::Complex<f64>> {
    nalgebra::DMatrix::from_fn(4, 4, |i, j| m[(i, j)])
        .complex_eigenvalues()
        .iter()
        .copied()
        .collect()
}

/// Four-state LQR gains for the firmware from the torque-input linearisation.
pub fn lqr_gains(
    model: &LinearModel<4>,
    q: &SMatrix<f64, 4, 4>,
    r: f64,
    period: f64,
    torque_limit: f64,
) -> Result<(LqrConfig, LqrDesign<4>), LqrError> {
    let design = model.discretise(period)?.lqr(q, r)?;
    let k = design.gains;
    Ok((
        LqrConfig {
            gains: [k[0] as f32, k[1] as f32, k[2] as f32, k[3] as f32],
            period: period as f32,
            torque_limit: torque_limit as f32,
        },
        design,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `α̈ = u − α̇`, `β̈ = 20 β − 10 u` (an upright pendulum driven through the arm).
    fn toy(x: &[f64; 4], u: f64) -> [f64; 2] {
        [u - x[2], 20.0 * x[1] - 10.0 * u]
    }

    #[test]
    fn linearisation_recovers_a_linear_model() {
        let (m, offset) = linearise(&toy, 1e-4);
        assert_eq!(offset, [0.0, 0.0]);
        assert!((m.a[(2, 2)] + 1.0).abs() < 1e-9);
        assert!((m.a[(3, 1)] - 20.0).abs() < 1e-9);
        assert!((m.b[3] + 10.0).abs() < 1e-9);
        assert!((m.a[(0, 2)] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn pd_gains_place_the_pendulum_poles() {
        let (m, _) = linearise(&toy, 1e-4);
        let pd = pd_gains(
            &m,
            ErrorPoles {
                omega: 6.0,
                zeta: 0.8,
            },
            0.01,
            10.0,
        );
        // β̈ = 20β − 10(−kp β − kd β̇) must be −36 β − 9.6 β̇.
        assert!((20.0 + 10.0 * f64::from(pd.kp) + 36.0).abs() < 1e-4);
        assert!((10.0 * f64::from(pd.kd) + 9.6).abs() < 1e-4);
    }

    #[test]
    fn lqr_gains_stabilise_the_toy_linearisation() {
        let (m, _) = linearise(&toy, 1e-4);
        let (_, design) =
            lqr_gains(&m, &SMatrix::<f64, 4, 4>::identity(), 1.0, 0.01, 10.0).unwrap();
        assert!(design.spectral_radius < 1.0);
    }
}
