//! The firmware node and the host tools together on the in-process bus, with faults.
use std::time::Duration;

use embedded_can::{Frame, StandardId};
use neurocan_firmware::control::{LawConfig, SafeLaw};
use neurocan_firmware::node::NodeConfig;
use neurocan_firmware::twin;
use neurocan_host::can::bus::{Bus, FaultAction, FaultRule};
use neurocan_host::can::dbc::{default_path, Database};
use neurocan_host::can::log::{format_line, parse};
use neurocan_host::can::nets::linear_inverse_nets;
use neurocan_host::can::sim::spawn_node;
use neurocan_host::can::tools::{self, PlantOptions, PlantRun, ToolError, UploadReport};
use neurocan_host::can::CanLink;
use neurocan_shared::can::*;
use neurocan_shared::model::controller::{ControllerFile, NetCrcs};
use neurocan_shared::model::ModelFile;
use neurocan_shared::plant::{FurutaPendulum, Integrator};

fn node_id() -> NodeId {
    NodeId::new(1).unwrap()
}

fn config() -> NodeConfig {
    let mut c = NodeConfig::new(node_id());
    c.isotp.timeout_us = 100_000;
    c.telemetry_period_us = 20_000;
    c
}

fn plant() -> FurutaPendulum {
    // The plant the node's factory gains are designed for.
    FurutaPendulum::new(twin::PLANT).unwrap()
}

/// NCTC nets from the plant's linearisation.
struct NetFiles {
    n_u: Vec<u8>,
    n_cr: Vec<u8>,
}

fn nets() -> NetFiles {
    let (n_u, n_cr) = linear_inverse_nets(&plant(), twin::PLANT_NAME);
    NetFiles {
        n_u: n_u.to_bytes().unwrap(),
        n_cr: n_cr.to_bytes().unwrap(),
    }
}

fn crc(file: &[u8]) -> u32 {
    u32::from_le_bytes(file[file.len() - 4..].try_into().unwrap())
}

/// What a scenario did.
struct ScenarioRun {
    uploads: Vec<UploadReport>,
    run: PlantRun,
}

/// Upload and commit `nets` if given, arm, run `controller` against the plant in lockstep,
/// stop the node.
fn setpoint_scenario(
    link: &mut impl CanLink,
    node: NodeId,
    plant: &FurutaPendulum,
    controller: ControllerId,
    nets: Option<&NetFiles>,
    options: &PlantOptions,
) -> Result<ScenarioRun, ToolError> {
    let mut uploads = Vec::new();
    if let Some(nets) = nets {
        uploads.push(tools::upload(
            link,
            node,
            ModelRole::InverseDynamics,
            &nets.n_u,
            |_, _| {},
        )?);
        uploads.push(tools::upload(
            link,
            node,
            ModelRole::ComputedReference,
            &nets.n_cr,
            |_, _| {},
        )?);
        tools::commit(link, node)?;
    }
    tools::mode(link, node, ModeCommand::Arm)?;
    tools::mode(link, node, ModeCommand::Run(controller))?;
    let run = tools::run_plant(
        link,
        node,
        plant,
        &Integrator::DEFAULT,
        options,
        |_, _, _| {},
    )?;
    tools::mode(link, node, ModeCommand::Stop)?;
    Ok(ScenarioRun { uploads, run })
}

fn options(steps: u32) -> PlantOptions {
    PlantOptions {
        steps,
        // Generous: other builds share the machine; a late answer is resent, not lost.
        reply_timeout: Duration::from_millis(100),
        ..PlantOptions::default()
    }
}

fn refused(result: Result<impl std::fmt::Debug, ToolError>) -> TransferResult {
    match result {
        Err(ToolError::Refused { result, .. }) => result,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn pd_closed_loop_over_the_bus_matches_the_twin() {
    let bus = Bus::new(1);
    let node = spawn_node(bus.endpoint(), config()).unwrap();
    let mut host = bus.endpoint();
    let result = setpoint_scenario(
        &mut host,
        node_id(),
        &plant(),
        ControllerId::Pd,
        None,
        &options(300),
    )
    .unwrap();
    let node = node.stop();
    let m = result.run.metrics();
    // The same PD law and plant in the twin loop, which models the CAN frames: the same
    // torques, bit for bit.
    let mut pd = neurocan_firmware::control::pd::Pd::new(twin::PD).unwrap();
    let mut twin_torques = Vec::new();
    twin::run(
        &plant(),
        &Integrator::DEFAULT,
        &mut pd,
        &twin::tilt("pd"),
        |row| twin_torques.push(row.torque),
    )
    .unwrap();
    assert_eq!(m.steps, 300);
    assert_eq!(result.run.torques, twin_torques);
    assert!(m.final_abs_beta < 0.02);
    assert_eq!(result.run.lost, 0);
    assert_eq!(node.counters(), Counters::default());
    assert_eq!(node.mode(), NodeMode::Stopped);
    // What a monitor saw is valid against the DBC, line by line.
    let log: String = bus
        .log()
        .iter()
        .map(|(t, f)| format_line(*t, "vcan0", f) + "\n")
        .collect();
    let lines = parse(&log).unwrap();
    assert!(lines.len() > 600);
    let problems = Database::load(default_path()).unwrap().check_log(&lines);
    assert!(problems.is_empty(), "{problems:?}");
}

#[test]
fn nctc_nets_upload_commit_and_run() {
    let bus = Bus::new(2);
    let node = spawn_node(bus.endpoint(), config()).unwrap();
    let mut host = bus.endpoint();
    // NCTC cannot run before its nets are there.
    tools::mode(&mut host, node_id(), ModeCommand::Arm).unwrap();
    match tools::mode(&mut host, node_id(), ModeCommand::Run(ControllerId::Nctc)) {
        Err(ToolError::ModeRefused { faults, .. }) => {
            assert!(FaultFlags(faults).has(FaultFlags::CONTROLLER_UNAVAILABLE))
        }
        other => panic!("NCTC ran without nets: {other:?}"),
    }
    let nets = nets();
    let result = setpoint_scenario(
        &mut host,
        node_id(),
        &plant(),
        ControllerId::Nctc,
        Some(&nets),
        &options(300),
    )
    .unwrap();
    let node = node.stop();
    let m = result.run.metrics();
    assert!(m.final_abs_beta < 0.02, "{m:?}");
    assert!(result
        .run
        .commands
        .iter()
        .all(|c| c.controller == ControllerId::Nctc));
    assert_eq!(
        node.active_crc(ModelRole::InverseDynamics),
        Some(crc(&nets.n_u))
    );
    assert_eq!(
        node.active_crc(ModelRole::ComputedReference),
        Some(crc(&nets.n_cr))
    );
    for upload in &result.uploads {
        assert_eq!(upload.data_frames, isotp::data_frames(upload.bytes));
        assert_eq!(upload.flow_frames, isotp::flow_frames(upload.bytes, 8));
    }
    let report = tools::status(&mut bus.endpoint(), node_id(), Duration::from_millis(10));
    assert!(
        report.is_err(),
        "the node thread is stopped: nobody answers"
    );
}

/// Upload both nets and commit, then run NCTC; returns the node thread and the host link.
fn running_nctc(
    bus: &Bus,
) -> (
    neurocan_host::can::sim::NodeThread,
    neurocan_host::can::bus::Endpoint,
    NetFiles,
) {
    let node = spawn_node(bus.endpoint(), config()).unwrap();
    let mut host = bus.endpoint();
    let nets = nets();
    tools::upload(
        &mut host,
        node_id(),
        ModelRole::InverseDynamics,
        &nets.n_u,
        |_, _| {},
    )
    .unwrap();
    tools::upload(
        &mut host,
        node_id(),
        ModelRole::ComputedReference,
        &nets.n_cr,
        |_, _| {},
    )
    .unwrap();
    tools::commit(&mut host, node_id()).unwrap();
    tools::mode(&mut host, node_id(), ModeCommand::Arm).unwrap();
    tools::mode(&mut host, node_id(), ModeCommand::Run(ControllerId::Nctc)).unwrap();
    (node, host, nets)
}

#[test]
fn corrupted_upload_is_rejected_and_the_old_model_keeps_running() {
    let bus = Bus::new(3);
    let (node, mut host, nets) = running_nctc(&bus);
    let mut other = ModelFile::from_bytes(&nets.n_u).unwrap();
    other.name = "n_u-v2".into();
    let v2 = other.to_bytes().unwrap();
    // Flip a bit in the fifth consecutive frame.
    bus.inject(FaultRule::nth(
        MessageKind::IsoTpData,
        5,
        FaultAction::Corrupt {
            byte: 3,
            mask: 0x10,
        },
    ));
    assert_eq!(
        refused(tools::upload(
            &mut host,
            node_id(),
            ModelRole::InverseDynamics,
            &v2,
            |_, _| {}
        )),
        TransferResult::BadCrc
    );
    // Nothing staged: commit is refused; the loop still runs NCTC with the first nets.
    assert_eq!(
        refused(tools::commit(&mut host, node_id())),
        TransferResult::NoTransfer
    );
    let run = tools::run_plant(
        &mut host,
        node_id(),
        &plant(),
        &Integrator::DEFAULT,
        &options(50),
        |_, _, _| {},
    )
    .unwrap();
    assert!(run
        .commands
        .iter()
        .all(|c| c.controller == ControllerId::Nctc && c.mode == NodeMode::Running));
    let node = node.stop();
    assert_eq!(bus.stats().corrupted, 1);
    assert_eq!(
        node.active_crc(ModelRole::InverseDynamics),
        Some(crc(&nets.n_u))
    );
}

#[test]
fn lost_duplicated_and_stalled_transfer_frames_are_rejected() {
    let bus = Bus::new(4);
    let node = spawn_node(bus.endpoint(), config()).unwrap();
    let mut host = bus.endpoint();
    let file = nets().n_u;
    // A lost consecutive frame: the next one is out of sequence.
    bus.inject(FaultRule::nth(MessageKind::IsoTpData, 3, FaultAction::Drop));
    assert_eq!(
        refused(tools::upload(
            &mut host,
            node_id(),
            ModelRole::InverseDynamics,
            &file,
            |_, _| {}
        )),
        TransferResult::Sequence
    );
    bus.clear_faults();
    // A duplicated one: also out of sequence.
    bus.inject(FaultRule::nth(
        MessageKind::IsoTpData,
        4,
        FaultAction::Duplicate,
    ));
    assert_eq!(
        refused(tools::upload(
            &mut host,
            node_id(),
            ModelRole::InverseDynamics,
            &file,
            |_, _| {}
        )),
        TransferResult::Sequence
    );
    bus.clear_faults();
    // The data stops after the first frame: the node times out (N_Cr).
    bus.inject(FaultRule {
        skip: 1,
        ..FaultRule::every(MessageKind::IsoTpData, FaultAction::Drop)
    });
    let timed_out = tools::upload(
        &mut host,
        node_id(),
        ModelRole::InverseDynamics,
        &file,
        |_, _| {},
    );
    bus.clear_faults();
    assert_eq!(refused(timed_out), TransferResult::Timeout);
    // After all that, a clean upload goes through.
    tools::upload(
        &mut host,
        node_id(),
        ModelRole::InverseDynamics,
        &file,
        |_, _| {},
    )
    .unwrap();
    let node = node.stop();
    assert!(node.staged(ModelRole::InverseDynamics));
    assert_eq!(node.active_crc(ModelRole::InverseDynamics), None);
}

#[test]
fn truncated_wrong_shape_and_over_length_files_are_rejected() {
    let bus = Bus::new(5);
    let node = spawn_node(bus.endpoint(), config()).unwrap();
    let mut host = bus.endpoint();
    let file = nets().n_u;
    let upload = |host: &mut neurocan_host::can::bus::Endpoint, bytes: &[u8]| {
        tools::upload(
            host,
            node_id(),
            ModelRole::InverseDynamics,
            bytes,
            |_, _| {},
        )
    };
    assert_eq!(
        refused(upload(&mut host, &file[..file.len() - 10])),
        TransferResult::Truncated
    );
    let small = ModelFile::mlp(
        "small",
        5,
        10,
        1,
        neurocan_shared::model::Activation::Tanh,
        false,
        vec![0.01; 5 * 10 + 10 + 10],
    );
    assert_eq!(
        refused(upload(&mut host, &small.to_bytes().unwrap())),
        TransferResult::WrongShape
    );
    assert_eq!(
        refused(upload(&mut host, &vec![0u8; 4000])),
        TransferResult::TooLong
    );
    let mut bad_magic = file.clone();
    bad_magic[0] = b'X';
    assert_eq!(
        refused(upload(&mut host, &bad_magic)),
        TransferResult::BadHeader
    );
    // An abort drops a staged net.
    upload(&mut host, &file).unwrap();
    tools::abort(&mut host, node_id()).unwrap();
    assert_eq!(
        refused(tools::commit(&mut host, node_id())),
        TransferResult::NoTransfer
    );
    let node = node.stop();
    assert!(!node.staged(ModelRole::InverseDynamics));
}

#[test]
fn watchdog_zeroes_the_torque_within_its_bound() {
    let bus = Bus::new(6);
    let cfg = config();
    let node = spawn_node(bus.endpoint(), cfg).unwrap();
    let mut host = bus.endpoint();
    tools::mode(&mut host, node_id(), ModeCommand::Arm).unwrap();
    // Armed, the node waits for its plant as long as it takes: no sensor yet, no trip.
    std::thread::sleep(Duration::from_micros(3 * cfg.watchdog_us()));
    tools::mode(&mut host, node_id(), ModeCommand::Run(ControllerId::Pd)).unwrap();
    tools::run_plant(
        &mut host,
        node_id(),
        &plant(),
        &Integrator::DEFAULT,
        &options(50),
        |_, _, _| {},
    )
    .unwrap();
    // The plant stops. The node must send zero torque with the watchdog flag.
    let tripped = tools::wait_for(&mut host, node_id(), Duration::from_secs(1), |m| match m {
        Message::Actuator(a) if a.flags.watchdog => Some(a),
        _ => None,
    })
    .unwrap()
    .expect("watchdog actuator frame");
    assert_eq!(tripped.torque, 0.0);
    assert_eq!(tripped.mode, NodeMode::Fault);
    let node = node.stop();
    assert_eq!(node.mode(), NodeMode::Fault);
    assert!(node.status().faults.has(FaultFlags::WATCHDOG));
    // Time from the last sensor frame to the zero-torque frame, from the bus log.
    let log = bus.log();
    let id = |k: MessageKind| embedded_can::Id::Standard(k.id(node_id()));
    let last_sensor = log
        .iter()
        .rev()
        .find(|(_, f)| f.id() == id(MessageKind::SensorState))
        .unwrap()
        .0;
    let zero = log
        .iter()
        .find(|(t, f)| {
            *t > last_sensor
                && f.id() == id(MessageKind::ActuatorCommand)
                && f.data()[5] & 0x10 != 0
        })
        .unwrap()
        .0;
    // Over threads and the wall clock only "not before its bound" can be asserted: how late
    // the trip comes depends on the scheduler. The exact bound (within one poll of
    // `watchdog_us`) is checked on a simulated clock:
    // `host::can::lockstep::tests::the_node_watchdog_trips_exactly_after_its_bound`.
    let gap = zero - last_sensor;
    let bound = Duration::from_micros(cfg.watchdog_us());
    assert!(gap > bound, "tripped early: {gap:?}");
    // Re-arming clears the fault.
    let node = spawn_node(bus.endpoint(), cfg).unwrap();
    let status = tools::mode(&mut host, node_id(), ModeCommand::Arm).unwrap();
    assert_eq!(status.faults, FaultFlags::default());
    node.stop();
}

#[test]
fn bad_frames_are_counted_never_fatal() {
    let bus = Bus::new(7);
    let node = spawn_node(bus.endpoint(), config()).unwrap();
    let mut host = bus.endpoint();
    let raw = |id: u16, data: &[u8]| RawFrame::new(StandardId::new(id).unwrap(), data).unwrap();
    host.send(&raw(0x7F1, &[1, 2])).unwrap(); // unknown id
    host.send(&raw(0x021, &[0; 3])).unwrap(); // sensor with a wrong DLC
    host.send(&raw(0x011, &[9, 0])).unwrap(); // undefined mode command
    host.send(&raw(0x022, &[0; 3])).unwrap(); // another node's frame: not ours, not counted
    host.send(&RawFrame::new(embedded_can::ExtendedId::new(0x1234).unwrap(), &[0]).unwrap())
        .unwrap();
    tools::mode(&mut host, node_id(), ModeCommand::Arm).unwrap();
    tools::mode(&mut host, node_id(), ModeCommand::Run(ControllerId::Pd)).unwrap();
    // A sensor that reports "not available": zero torque, flagged, counted.
    let sensor = SensorState {
        alpha: f32::NAN,
        ..Default::default()
    };
    tools::send(&mut host, node_id(), Message::Sensor(sensor)).unwrap();
    let answer = tools::wait_for(&mut host, node_id(), Duration::from_secs(1), |m| match m {
        Message::Actuator(a) => Some(a),
        _ => None,
    })
    .unwrap()
    .unwrap();
    assert_eq!(answer.torque, 0.0);
    assert!(answer.flags.non_finite_input);
    let report = tools::status(&mut host, node_id(), Duration::from_secs(1)).unwrap();
    let counters = report.counters.unwrap();
    assert_eq!(counters.unknown_ids, 2);
    assert_eq!(counters.bad_frames, 2);
    assert_eq!(counters.non_finite_inputs, 1);
    assert!(report.fault_names().contains(&"non-finite input"));
    node.stop();
}

#[test]
fn bus_off_faults_the_loop_until_re_armed() {
    let bus = Bus::new(8);
    let node_endpoint = bus.endpoint();
    let index = node_endpoint.index();
    let node = spawn_node(node_endpoint, config()).unwrap();
    let mut host = bus.endpoint();
    tools::mode(&mut host, node_id(), ModeCommand::Arm).unwrap();
    tools::mode(&mut host, node_id(), ModeCommand::Run(ControllerId::Pd)).unwrap();
    // Long enough that the node thread polls during it even on a loaded machine.
    bus.bus_off(index, Duration::from_millis(200));
    std::thread::sleep(Duration::from_millis(260));
    // Telemetry from before the bus-off may still be queued: read past it.
    while host.recv(Duration::ZERO).unwrap().is_some() {}
    let report = tools::status(&mut host, node_id(), Duration::from_secs(1)).unwrap();
    let status = report.status.unwrap();
    assert_eq!(status.mode, NodeMode::Fault);
    assert!(status.faults.has(FaultFlags::BUS_OFF));
    assert!(report.counters.unwrap().bus_errors >= 1);
    bus.error_passive(index);
    std::thread::sleep(Duration::from_millis(5));
    let status = tools::mode(&mut host, node_id(), ModeCommand::Arm).unwrap();
    assert_eq!(status.mode, NodeMode::Armed);
    let node = node.stop();
    assert!(node.counters().bus_errors >= 2);
}

/// Deploy the linear nets and an NCTC+I controller file on a fresh node, arm it and run it.
fn running_nctc_integral(
    bus: &Bus,
) -> (
    neurocan_host::can::sim::NodeThread,
    neurocan_host::can::bus::Endpoint,
) {
    let node = spawn_node(bus.endpoint(), config()).unwrap();
    let mut host = bus.endpoint();
    let nets = nets();
    let mut law = twin::NCTC;
    law.ki = 5.0;
    law.fallback = SafeLaw::Lqr(twin::LQR);
    let controller = ControllerFile::new(
        "nctc-i",
        "test",
        LawConfig::NctcIntegral(law),
        NetCrcs {
            n_u: Some(crc(&nets.n_u)),
            n_cr: Some(crc(&nets.n_cr)),
            model: None,
        },
    )
    .to_bytes()
    .unwrap();
    for (role, file) in [
        (ModelRole::InverseDynamics, &nets.n_u),
        (ModelRole::ComputedReference, &nets.n_cr),
        (ModelRole::Controller, &controller),
    ] {
        tools::upload(&mut host, node_id(), role, file, |_, _| {}).unwrap();
    }
    tools::commit(&mut host, node_id()).unwrap();
    tools::mode(&mut host, node_id(), ModeCommand::Arm).unwrap();
    tools::mode(
        &mut host,
        node_id(),
        ModeCommand::Run(ControllerId::NctcIntegral),
    )
    .unwrap();
    (node, host)
}

#[test]
fn lockstep_survives_lost_duplicated_reordered_and_delayed_frames() {
    // NCTC+I has state (its integrator): a resent sensor frame that ran a second step would
    // change every later torque. The node answers a resend without a step, so the faulty
    // loop must give the clean loop's torques exactly.
    let clean = {
        let bus = Bus::new(9);
        let (node, mut host) = running_nctc_integral(&bus);
        let run = tools::run_plant(
            &mut host,
            node_id(),
            &plant(),
            &Integrator::DEFAULT,
            &options(200),
            |_, _, _| {},
        );
        node.stop();
        run.unwrap()
    };
    let bus = Bus::new(9);
    let (node, mut host) = running_nctc_integral(&bus);
    let rule = |action, probability| FaultRule {
        probability,
        ..FaultRule::every(MessageKind::SensorState, action)
    };
    // A lost sensor frame is resent after 15 ms, inside the node's 50 ms watchdog bound
    // (a longer wait would rightly trip the watchdog).
    let fast_resend = PlantOptions {
        reply_timeout: Duration::from_millis(15),
        ..options(200)
    };
    bus.inject(rule(FaultAction::Drop, 0.05));
    bus.inject(rule(FaultAction::Duplicate, 0.05));
    bus.inject(FaultRule {
        probability: 0.05,
        ..FaultRule::every(MessageKind::ActuatorCommand, FaultAction::Reorder)
    });
    bus.inject(rule(FaultAction::Delay(Duration::from_millis(3)), 0.05));
    let run = tools::run_plant(
        &mut host,
        node_id(),
        &plant(),
        &Integrator::DEFAULT,
        &fast_resend,
        |_, _, _| {},
    )
    .unwrap();
    let node = node.stop();
    let stats = bus.stats();
    assert!(
        stats.dropped > 0 && stats.duplicated > 0 && stats.reordered > 0 && stats.delayed > 0,
        "{stats:?}"
    );
    // Every period got its own answer; lost sensor frames were resent.
    assert_eq!(run.commands.len(), 200);
    assert!(run
        .commands
        .iter()
        .enumerate()
        .all(|(i, c)| c.seq == i as u8));
    assert!(run.lost >= 1, "{} lost", run.lost);
    assert!(
        node.duplicate_sensor_frames() >= stats.duplicated as u32,
        "every duplicate answered without a step"
    );
    let first = run
        .torques
        .iter()
        .zip(&clean.torques)
        .position(|(a, b)| a.to_bits() != b.to_bits());
    assert_eq!(
        first,
        None,
        "torques differ from step {first:?}: {:?} vs {:?}",
        run.commands.get(first.unwrap_or(0)),
        clean.commands.get(first.unwrap_or(0))
    );
    println!(
        "fault figures: bus {stats:?}, plant resent {} and ignored {} stale, node answered {} resends without a step",
        run.lost, run.stale, node.duplicate_sensor_frames()
    );
}

#[test]
fn a_recorded_loop_reads_back_through_the_dbc_and_identifies_the_plant() {
    use neurocan_host::data::{candump, DerivativeFilter, InputUnit};
    use neurocan_host::pipeline::{self, Context, ExperimentConfig};
    // LQR tracking the servo sine keeps the loop excited for a whole record: 1,000 lockstep
    // periods, every frame logged as `neurocan record` would (candump -L lines).
    let steps = 1000;
    let bus = Bus::new(12);
    let node = spawn_node(bus.endpoint(), config()).unwrap();
    let mut host = bus.endpoint();
    let servo = PlantOptions {
        reference: Some(twin::ReferenceSignal::Sine {
            amplitude: 0.5,
            frequency: 0.5,
        }),
        ..options(steps)
    };
    let result = setpoint_scenario(
        &mut host,
        node_id(),
        &plant(),
        ControllerId::Lqr,
        None,
        &servo,
    )
    .unwrap();
    node.stop();
    let dir = std::env::temp_dir().join(format!("neurocan-candump-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log: String = bus
        .log()
        .iter()
        .map(|(t, f)| format_line(*t, "vcan0", f) + "\n")
        .collect();
    std::fs::write(dir.join("servo.log"), log).unwrap();

    // The log, decoded through the DBC, is the run: every period a sample, angles within the
    // signal's resolution (0.5 mrad, half of it by rounding), the applied torque exactly.
    let db = Database::load(default_path()).unwrap();
    let record = candump::read_log(
        &dir.join("servo.log"),
        &db,
        1,
        InputUnit::Torque,
        DerivativeFilter::default(),
        Some(0.01),
    )
    .unwrap();
    assert_eq!(record.input.len(), steps as usize);
    assert!(record.derived);
    for (k, (q, x)) in record.q.iter().zip(&result.run.states).enumerate() {
        for (c, truth) in [x[0], x[1]].into_iter().enumerate() {
            assert!(
                (q[c] - truth).abs() <= 0.00025 + 1e-9,
                "sample {k}, angle {c}: {} vs {truth}",
                q[c]
            );
        }
        assert_eq!(
            record.input[k],
            f64::from(result.run.torques[k]),
            "sample {k}"
        );
    }

    // And the pipeline identifies from it: the `[data.recorded]` candump path, one cycle.
    let config = ExperimentConfig::parse(
        r#"
seed = 3
[data]
train_samples = 700
validation_samples = 150
test_samples = 150
[data.recorded]
format = "candump"
files = ["servo.log"]
node = 1
period = 0.01
[network]
hidden = 20
[training]
max_epochs = 60
restarts = 1
"#,
        "candump.toml",
        &dir,
    )
    .unwrap();
    let mut ctx = Context::new(config, &dir.join("out"), false).unwrap();
    let id = pipeline::identify(&mut ctx).unwrap();
    let cycle = &id.cycles[0];
    assert_eq!(cycle.source, "recorded servo.log");
    // What the fit is, is not asserted: a loop closed by LQR alone makes the torque nearly a
    // linear function of the state (u = −K(x − r)), so the identifier cannot separate the
    // input's effect from the state's (closed-loop identification needs an excitation the
    // controller does not cancel). The path from the log to a model file is what is tested.
    assert!(cycle.model_file.exists());
    assert_eq!(cycle.data.train.input.len(), 700);
    eprintln!(
        "candump identification (closed loop, no excitation): one-step test fit alpha/beta {:?} %",
        cycle.one_step_test.fit_percent
    );
    let _ = std::fs::remove_dir_all(&dir);
}
