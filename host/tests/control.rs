//! Closed-loop tests of the firmware controllers against the shared Furuta plant, and the
//! LQR design against the plant's linearisation.
//!
//! The inverse nets here are trained on samples of the plant itself (the true model stands in
//! for the identified one, so the tests do not depend on the identification run); the
//! pipeline trains them on the identified net.

use nalgebra::{DMatrix, SMatrix, SVector};
use neurocan_firmware::control::{Controller, Lqr, Nctc, Pd, PendulumState, Reference, SafeLaw};
use neurocan_host::control::design::{
    feedback_linearised, linearise, lqr_gains, nctc_arm_gains, nctc_gains, nctc_integral_gains,
    pd_gains, ErrorPoles, NctcLimits,
};
use neurocan_host::control::experiment::{Case, Experiment, ExperimentSettings, Plant};
use neurocan_host::control::inverse::{
    inverse_samples, symmetric_limit, to_firmware, train_inverse, SampleBox,
};
use neurocan_host::control::metrics::{metrics, Metrics};
use neurocan_host::control::sim::run_closed_loop;
use neurocan_host::train::TrainOptions;
use neurocan_shared::plant::furuta::{QUBE_SERVO_2, THESIS_LAB};
use neurocan_shared::plant::FurutaPendulum;

const PERIOD: f64 = 0.01;
const LIMIT: f64 = 30.0;

fn plant_model(p: &FurutaPendulum) -> impl Fn(&[f64; 4], f64) -> [f64; 2] + '_ {
    |x, u| p.accelerations(x, u)
}

fn run(
    c: &mut impl Controller,
    plant: &Plant,
    experiment: Experiment,
    s: &ExperimentSettings,
) -> Metrics {
    let scenario = experiment.scenario(s, &Case::nominal());
    let trace = run_closed_loop(c, &plant.pendulum, &plant.integrator, &scenario).unwrap();
    metrics(&trace)
}

/// Eigenvalues of `Φ − Γ·K` computed here, independently of the design code's own check.
fn closed_loop_radius(phi: &SMatrix<f64, 4, 4>, gamma: &SVector<f64, 4>, k: &[f32; 4]) -> f64 {
    let k = SVector::<f64, 4>::from(k.map(f64::from));
    let cl = phi - gamma * k.transpose();
    DMatrix::from_fn(4, 4, |i, j| cl[(i, j)])
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

#[test]
fn lqr_gains_stabilise_the_linearisation_of_both_plants() {
    for params in [THESIS_LAB, QUBE_SERVO_2] {
        let pendulum = FurutaPendulum::new(params).unwrap();
        let (linear, offset) = linearise(&plant_model(&pendulum), 1e-4);
        assert!(
            offset.iter().all(|v| v.abs() < 1e-12),
            "upright is an equilibrium"
        );
        let open = linear.discretise(PERIOD).unwrap();
        assert!(
            closed_loop_radius(&open.phi, &open.gamma, &[0.0; 4]) > 1.0,
            "upright is unstable in open loop"
        );
        let q = SMatrix::from_diagonal(&SVector::from([1.0, 10.0, 0.1, 1.0]));
        let (config, design) = lqr_gains(&linear, &q, 1.0, PERIOD, LIMIT).unwrap();
        let radius = closed_loop_radius(&open.phi, &open.gamma, &config.gains);
        assert!(radius < 1.0, "closed-loop spectral radius {radius}");
        assert!((radius - design.spectral_radius).abs() < 1e-4);
    }
}

#[test]
fn lqr_keeps_the_pendulum_up_from_30_degrees() {
    let pendulum = FurutaPendulum::new(THESIS_LAB).unwrap();
    let (linear, _) = linearise(&plant_model(&pendulum), 1e-4);
    let q = SMatrix::from_diagonal(&SVector::from([1.0, 10.0, 0.1, 1.0]));
    let (config, _) = lqr_gains(&linear, &q, 1.0, PERIOD, LIMIT).unwrap();
    let s = ExperimentSettings::default();
    let plant = Plant::new(THESIS_LAB, s.period, s.substeps, "nominal").unwrap();
    let m = run(
        &mut Lqr::new(config).unwrap(),
        &plant,
        Experiment::Setpoint,
        &s,
    );
    assert!(m.stayed_up && m.settling_time.is_some(), "{m:?}");
    assert!(m.arm_drift < 0.5, "LQR also brings the arm to rest: {m:?}");
}

/// The thesis' PD on the pendulum angle, with the pole placement of `design::pd_gains`,
/// holds the thesis-lab pendulum from a small tilt. (From 30° the report shows it falling:
/// the arm friction eats the torque as the arm speeds up; that is a finding the report
/// states, not a requirement, so no test pins it.)
#[test]
fn pd_holds_a_small_tilt() {
    let pendulum = FurutaPendulum::new(THESIS_LAB).unwrap();
    let (linear, _) = linearise(&plant_model(&pendulum), 1e-4);
    let plant = Plant::new(THESIS_LAB, PERIOD, 10, "nominal").unwrap();
    let mut pd = Pd::new(pd_gains(
        &linear,
        ErrorPoles {
            omega: 50.0,
            zeta: 0.9,
        },
        PERIOD,
        LIMIT,
    ))
    .unwrap();
    let small = ExperimentSettings {
        start_deg: 5.0,
        ..ExperimentSettings::default()
    };
    let m = run(&mut pd, &plant, Experiment::Setpoint, &small);
    assert!(
        m.stayed_up && m.settling_time.is_some_and(|t| t < 1.0),
        "{m:?}"
    );
}

struct Nets {
    n_cr: neurocan_firmware::control::InverseNet,
    n_u: neurocan_firmware::control::InverseNet,
    limits: NctcLimits,
}

fn nets_from_the_plant() -> Nets {
    let pendulum = FurutaPendulum::new(THESIS_LAB).unwrap();
    let sample_box: SampleBox = [
        (-LIMIT, LIMIT),
        (-3.4, 3.4),
        (-1.0, 1.0),
        (-25.0, 25.0),
        (-12.0, 12.0),
    ];
    let samples = inverse_samples(&plant_model(&pendulum), &sample_box, 800, 3).unwrap();
    let options = TrainOptions {
        max_epochs: 80,
        ..TrainOptions::default()
    };
    let n_u = train_inverse("n_u", &samples.n_u, &samples.n_u_validation, &options).unwrap();
    let n_cr = train_inverse("n_CR", &samples.n_cr, &samples.n_cr_validation, &options).unwrap();
    Nets {
        limits: NctcLimits {
            pendulum_accel: symmetric_limit(n_cr.net.envelope[0]),
            arm_accel: symmetric_limit(n_u.net.envelope[0]),
            integral: 0.5,
        },
        n_cr: to_firmware("n_CR", &n_cr.net.to_model_file("n_cr", "test")).unwrap(),
        n_u: to_firmware("n_u", &n_u.net.to_model_file("n_u", "test")).unwrap(),
    }
}

#[test]
fn nctc_variants_keep_the_pendulum_up_from_30_degrees() {
    let nets = nets_from_the_plant();
    let s = ExperimentSettings::default();
    let plant = Plant::new(THESIS_LAB, s.period, s.substeps, "nominal").unwrap();
    let poles = ErrorPoles {
        omega: 30.0,
        zeta: 0.9,
    };
    let build = |config| Nctc::new(config, nets.n_cr.clone(), nets.n_u.clone()).unwrap();
    let plain = run(
        &mut build(nctc_gains(
            poles,
            nets.limits,
            PERIOD,
            LIMIT,
            SafeLaw::ZeroTorque,
        )),
        &plant,
        Experiment::Setpoint,
        &s,
    );
    assert!(plain.stayed_up && plain.inside_envelope, "{plain:?}");
    assert!(plain.settling_time.is_some_and(|t| t < 0.5), "{plain:?}");
    let integral = run(
        &mut build(nctc_integral_gains(
            poles,
            nets.limits,
            PERIOD,
            LIMIT,
            SafeLaw::ZeroTorque,
        )),
        &plant,
        Experiment::Setpoint,
        &s,
    );
    assert!(
        integral.stayed_up && integral.inside_envelope,
        "{integral:?}"
    );
    assert!(
        integral.settling_time.is_some_and(|t| t < 0.5),
        "{integral:?}"
    );
    // Arm feedback designed on the feedback-linearised n_CR: the arm comes back to rest.
    let jac = nets
        .n_cr
        .jacobian(&SVector::<f32, 5>::zeros())
        .map(f64::from);
    let virtual_model = feedback_linearised(jac[0], [jac[1], jac[2], jac[3], jac[4]]);
    let q = SMatrix::from_diagonal(&SVector::from([1.0, 100.0, 1.0, 1.0]));
    let (arm, design) = nctc_arm_gains(
        &virtual_model,
        &q,
        1e-3,
        nets.limits,
        PERIOD,
        LIMIT,
        SafeLaw::ZeroTorque,
    )
    .unwrap();
    assert!(design.spectral_radius < 1.0);
    let with_arm = run(&mut build(arm), &plant, Experiment::Setpoint, &s);
    assert!(
        with_arm.stayed_up && with_arm.inside_envelope,
        "{with_arm:?}"
    );
    assert!(with_arm.settling_time.is_some(), "{with_arm:?}");
    assert!(
        with_arm.arm_drift < 0.2 * plain.arm_drift,
        "arm feedback removes the drift: {with_arm:?} vs {plain:?}"
    );
}

#[test]
fn nctc_falls_back_to_lqr_when_the_state_leaves_the_envelope() {
    let nets = nets_from_the_plant();
    let pendulum = FurutaPendulum::new(THESIS_LAB).unwrap();
    let (linear, _) = linearise(&plant_model(&pendulum), 1e-4);
    let q = SMatrix::from_diagonal(&SVector::from([1.0, 10.0, 0.1, 1.0]));
    let (lqr, _) = lqr_gains(&linear, &q, 1.0, PERIOD, LIMIT).unwrap();
    let poles = ErrorPoles {
        omega: 30.0,
        zeta: 0.9,
    };
    let mut c = Nctc::new(
        nctc_gains(poles, nets.limits, PERIOD, LIMIT, SafeLaw::Lqr(lqr)),
        nets.n_cr.clone(),
        nets.n_u.clone(),
    )
    .unwrap();
    // β̇ = 20 rad/s is outside the ±12 rad/s the nets were trained on.
    let state = PendulumState {
        beta: 0.05,
        beta_rate: 20.0,
        ..PendulumState::default()
    };
    let out = c.step(&state, &Reference::default());
    assert!(out.flags.envelope_violation && out.flags.fallback);
    let mut reference_lqr = Lqr::new(lqr).unwrap();
    assert_eq!(
        out.torque,
        reference_lqr.step(&state, &Reference::default()).torque
    );
}
