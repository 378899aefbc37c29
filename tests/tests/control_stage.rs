//! System test of the controller stage: design from a model, the files it writes, and every
//! designed controller deployed from those files alone on the firmware node over the
//! in-process bus, giving exactly the report's row.
//!
//! The true plant stands in for the identified model here (the pipeline uses the upright
//! identifier), with small tuning grids to keep the test quick.

use std::time::Duration;

use neurocan_firmware::node::NodeConfig;
use neurocan_host::can::bus::Bus;
use neurocan_host::can::sim::{deploy, recoverable_angle, run_scenario, spawn_node, trace_of};
use neurocan_host::control::deploy::{Deployment, PlantEntry, Producer};
use neurocan_host::control::experiment::{ControllerId, Experiment};
use neurocan_host::control::metrics::metrics;
use neurocan_host::control::report::{write_control_outputs, OutputContext};
use neurocan_host::control::stage::{run_stage, StageSettings};
use neurocan_host::report::plot::FigureFormat;
use neurocan_shared::can::{ModelRole, NodeId};
use neurocan_shared::plant::furuta::{Actuation, THESIS_LAB};
use neurocan_shared::plant::FurutaPendulum;

#[test]
fn every_deployed_controller_runs_the_report_row_on_the_node() {
    let pendulum = FurutaPendulum::new(THESIS_LAB).unwrap();
    let model = |x: &[f64; 4], u: f64| pendulum.accelerations(x, u);
    let settings = StageSettings {
        omega_grid: vec![30.0, 100.0],
        lqr_grid: vec![([1.0, 10.0, 0.1, 1.0], 1.0)],
        arm_grid: vec![([1.0, 100.0, 1.0, 1.0], 1e-3)],
        ..StageSettings::default()
    };
    let stage = run_stage(&model, None, None, &pendulum, &settings).unwrap();
    let dir = std::env::temp_dir().join(format!("neurocan-control-stage-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let context = OutputContext {
        producer: Producer {
            tool: "test".into(),
            binary_crc: String::new(),
            config: "test".into(),
        },
        plant: PlantEntry {
            description: "thesis-lab".into(),
            params: THESIS_LAB,
            actuation: Actuation::Torque,
        },
        figures: FigureFormat::Png,
    };
    let section =
        write_control_outputs(&stage, None, &settings.experiment, &context, &dir, 0.0).unwrap();
    assert!(section
        .body
        .contains("| setpoint | nominal | NCTC+LQR-arm |"));
    assert!(section.body.contains("`controller-nctc-arm.ncan`"));
    for file in [
        "control_setpoint.png",
        "control_servo.png",
        "deployment.json",
    ] {
        assert!(
            std::fs::metadata(dir.join(file)).unwrap().len() > 100,
            "{file}"
        );
    }

    // The folder alone: every controller deployed on the node, every experiment in lockstep
    // against the deployment's plant, gives the report's metrics exactly.
    let deployment = Deployment::load(&dir).unwrap();
    assert_eq!(deployment.controllers.len(), ControllerId::ALL.len());
    let plant = deployment.plant().unwrap();
    let node_id = NodeId::new(1).unwrap();
    for entry in &deployment.controllers {
        let deployed = deployment.controller(&dir, entry.law).unwrap();
        for experiment in Experiment::ALL {
            let bus = Bus::new(11);
            let node = spawn_node(bus.endpoint(), NodeConfig::new(node_id)).unwrap();
            let mut host = bus.endpoint();
            deploy(&mut host, node_id, &deployed).unwrap();
            let scenario = deployment.scenario(experiment);
            let run = run_scenario(
                &mut host,
                node_id,
                entry.law,
                &plant.pendulum,
                &plant.integrator,
                &scenario,
                None,
                Duration::from_millis(200),
            )
            .unwrap()
            .0;
            let node = node.stop();
            assert_eq!(
                node.active_crc(ModelRole::Controller)
                    .map(|c| format!("{c:#010x}")),
                Some(entry.file.crc.clone())
            );
            let on_node = metrics(&trace_of(&run, &scenario, plant.integrator.sample_period()));
            let row = entry
                .nominal
                .iter()
                .find(|r| r.experiment == experiment)
                .unwrap();
            assert_eq!(
                on_node,
                row.metrics,
                "{} {}: node vs report",
                entry.law.label(),
                experiment.name()
            );
            // And the report's row is the stage's own table row.
            let table = stage
                .rows
                .iter()
                .find(|r| {
                    r.case == "nominal" && r.controller == entry.law && r.experiment == experiment
                })
                .unwrap();
            assert_eq!(table.metrics, row.metrics);
        }

        // The largest recoverable angle over the bus (`neurocan scenario --recoverable`)
        // is the report's, found by the twin loop: the same scan, the same runs.
        let bus = Bus::new(12);
        let node = spawn_node(bus.endpoint(), NodeConfig::new(node_id)).unwrap();
        let mut host = bus.endpoint();
        deploy(&mut host, node_id, &deployed).unwrap();
        let on_bus = recoverable_angle(
            &mut host,
            node_id,
            entry.law,
            &plant.pendulum,
            &plant.integrator,
            &deployment.settings,
            None,
            Duration::from_millis(200),
        )
        .unwrap();
        node.stop();
        let in_report = stage
            .recoverable
            .iter()
            .find(|(id, _)| *id == entry.law)
            .map(|(_, a)| *a);
        assert_eq!(
            Some(on_bus),
            in_report,
            "{}: recoverable angle over the bus vs the report",
            entry.law.label()
        );
    }

    // What the stage found: the arm feedback keeps the pendulum up and the arm near rest,
    // plain NCTC keeps it up with the arm turning.
    let row = |id| {
        stage
            .rows
            .iter()
            .find(|r| {
                r.experiment == Experiment::Setpoint && r.case == "nominal" && r.controller == id
            })
            .unwrap()
            .metrics
    };
    let (arm, plain) = (row(ControllerId::NctcArm), row(ControllerId::Nctc));
    assert!(arm.stayed_up && arm.inside_envelope, "{arm:?}");
    assert!(plain.stayed_up, "{plain:?}");
    assert!(
        arm.arm_drift < 0.2 * plain.arm_drift,
        "{arm:?} vs {plain:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The design reads the identified model only: the same model designed against two
/// evaluation plants (the nominal thesis-lab and one with a 30 % heavier pendulum and twice
/// the arm friction) gives the same gains and the same nets, bit for bit, while the
/// evaluation on the two plants differs.
#[test]
fn the_design_does_not_read_the_evaluation_plant() {
    let pendulum = FurutaPendulum::new(THESIS_LAB).unwrap();
    let model = |x: &[f64; 4], u: f64| pendulum.accelerations(x, u);
    let heavy = FurutaPendulum::new(neurocan_shared::plant::FurutaParams {
        pendulum_mass: THESIS_LAB.pendulum_mass * 1.3,
        arm_damping: THESIS_LAB.arm_damping * 2.0,
        ..THESIS_LAB
    })
    .unwrap();
    let settings = StageSettings {
        omega_grid: vec![30.0, 100.0],
        lqr_grid: vec![([1.0, 10.0, 0.1, 1.0], 1.0), ([10.0, 100.0, 1.0, 1.0], 0.1)],
        arm_grid: vec![([1.0, 100.0, 1.0, 1.0], 1e-3)],
        pole_speeds: vec![1.0, 1.5],
        samples: 300,
        ..StageSettings::default()
    };
    let on_nominal = run_stage(&model, None, None, &pendulum, &settings).unwrap();
    let on_heavy = run_stage(&model, None, None, &heavy, &settings).unwrap();
    for id in ControllerId::ALL {
        assert_eq!(
            on_nominal.set.law(id),
            on_heavy.set.law(id),
            "{} gains depend on the evaluation plant",
            id.label()
        );
    }
    assert_eq!(
        on_nominal.n_u_file.to_bytes().unwrap(),
        on_heavy.n_u_file.to_bytes().unwrap()
    );
    assert_eq!(
        on_nominal.n_cr_file.to_bytes().unwrap(),
        on_heavy.n_cr_file.to_bytes().unwrap()
    );
    assert_eq!(
        on_nominal.tuning, on_heavy.tuning,
        "tuning ran on the model"
    );
    assert_ne!(
        on_nominal.rows, on_heavy.rows,
        "the evaluation itself runs on the plant it is given"
    );
}
