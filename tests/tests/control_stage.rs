//! System test of the controller stage: design from a model, the files it writes, and the
//! firmware controller rebuilt from those files alone driving the plant exactly as in the
//! stage's own experiment.
//!
//! The true plant stands in for the identified model here (the pipeline uses the upright
//! identifier), with small tuning grids to keep the test quick.

use neurocan_firmware::control::{InverseNet, Nctc};
use neurocan_host::control::experiment::{Case, ControllerId, Plant, Scenario};
use neurocan_host::control::metrics::metrics;
use neurocan_host::control::report::write_control_outputs;
use neurocan_host::control::stage::{run_stage, StageSettings};
use neurocan_shared::model::decode;
use neurocan_shared::plant::furuta::THESIS_LAB;
use neurocan_shared::plant::FurutaPendulum;

#[test]
fn stage_files_rebuild_the_controller_that_ran() {
    let pendulum = FurutaPendulum::new(THESIS_LAB).unwrap();
    let model = |x: &[f64; 4], u: f64| pendulum.accelerations(x, u);
    let settings = StageSettings {
        omega_grid: vec![30.0, 100.0],
        lqr_grid: vec![([1.0, 10.0, 0.1, 1.0], 1.0)],
        arm_grid: vec![([1.0, 100.0, 1.0, 1.0], 1e-3)],
        ..StageSettings::default()
    };
    let stage = run_stage(&model, None, &THESIS_LAB, &settings).unwrap();
    let dir = std::env::temp_dir().join(format!("neurocan-control-stage-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let section = write_control_outputs(&stage, &dir, 0.0).unwrap();
    assert!(section
        .body
        .contains("| setpoint | nominal | NCTC+LQR-arm |"));
    for file in [
        "control_setpoint.png",
        "control_servo.png",
        "controllers.json",
    ] {
        assert!(
            std::fs::metadata(dir.join(file)).unwrap().len() > 100,
            "{file}"
        );
    }
    let json = std::fs::read_to_string(dir.join("controllers.json")).unwrap();
    for key in [
        "\"pd\"",
        "\"lqr\"",
        "\"nctc\"",
        "\"nctc_integral\"",
        "\"nctc_arm\"",
    ] {
        assert!(json.contains(key), "{key} in {json}");
    }

    // The firmware nets from the files alone.
    let load = |name: &str| {
        let bytes = std::fs::read(dir.join(name)).unwrap();
        InverseNet::from_model(&decode(&bytes).unwrap()).unwrap()
    };
    let (n_u, n_cr) = (load("n_u.ncan"), load("n_cr.ncan"));
    assert_eq!(n_u.model_crc(), stage.set.n_u.model_crc());
    assert_eq!(n_cr.model_crc(), stage.set.n_cr.model_crc());

    // Rebuilt from the files, the NCTC+LQR-arm reproduces the stage's nominal setpoint run.
    let mut set = stage.set.clone();
    set.n_u = n_u;
    set.n_cr = n_cr;
    let plant = Plant::new(
        THESIS_LAB,
        settings.experiment.period,
        settings.experiment.substeps,
        "nominal",
    )
    .unwrap();
    let trace = set
        .run(
            ControllerId::NctcArm,
            &plant,
            Scenario::Setpoint,
            &Case::nominal(),
            &settings.experiment,
        )
        .unwrap();
    let (_, _, original) = stage
        .traces
        .iter()
        .find(|(s, id, _)| *s == Scenario::Setpoint && *id == ControllerId::NctcArm)
        .unwrap();
    assert_eq!(&trace, original);
    // The firmware type the node runs accepts the same configuration.
    assert!(Nctc::new(set.nctc_arm, set.n_cr.clone(), set.n_u.clone()).is_ok());

    // What the stage found: the arm feedback keeps the pendulum up and the arm near rest,
    // plain NCTC keeps it up with the arm turning.
    let m = metrics(original);
    assert!(m.stayed_up && m.inside_envelope, "{m:?}");
    let plain = stage
        .rows
        .iter()
        .find(|r| {
            r.scenario == Scenario::Setpoint
                && r.case == "nominal"
                && r.controller == ControllerId::Nctc
        })
        .unwrap();
    assert!(plain.metrics.stayed_up, "{:?}", plain.metrics);
    assert!(
        m.arm_drift < 0.2 * plain.metrics.arm_drift,
        "{m:?} vs {:?}",
        plain.metrics
    );
    std::fs::remove_dir_all(&dir).ok();
}
