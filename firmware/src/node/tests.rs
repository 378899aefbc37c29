//! The node against a scripted driver and a hand-driven clock: exact timing, no threads.
extern crate std;

use std::cell::Cell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::vec::Vec;

use embedded_can::{Frame, StandardId};
use neurocan_shared::can::isotp::{self, Sender};
use neurocan_shared::can::{RawFrame, TransferStatus};
use neurocan_shared::model::ModelFile;
use proptest::prelude::*;

use super::*;
use crate::control::{saturate, EnvelopePolicy, LawConfig, Lqr, Nctc, Pd, PendulumState, SafeLaw};
use neurocan_shared::model::controller::{ControllerFile, NetCrcs};

#[derive(Debug)]
struct MockError(Option<BusState>);

impl embedded_can::Error for MockError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::ErrorKind::Other
    }
}

impl CanFault for MockError {
    fn bus_state(&self) -> Option<BusState> {
        self.0
    }
}

#[derive(Default)]
struct MockCan {
    rx: VecDeque<Result<RawFrame, MockError>>,
    tx: Vec<RawFrame>,
    tx_full: bool,
}

impl Can for MockCan {
    type Frame = RawFrame;
    type Error = MockError;

    fn transmit(&mut self, frame: &RawFrame) -> nb::Result<Option<RawFrame>, MockError> {
        if self.tx_full {
            return Err(nb::Error::WouldBlock);
        }
        self.tx.push(*frame);
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<RawFrame, MockError> {
        match self.rx.pop_front() {
            Some(Ok(f)) => Ok(f),
            Some(Err(e)) => Err(nb::Error::Other(e)),
            None => Err(nb::Error::WouldBlock),
        }
    }
}

/// A clock the test sets; every read also advances it by `tick` µs.
#[derive(Clone, Default)]
struct TestClock {
    now: Rc<Cell<u64>>,
    tick: Rc<Cell<u64>>,
}

impl Clock for TestClock {
    fn now_us(&self) -> u64 {
        let t = self.now.get();
        self.now.set(t + self.tick.get());
        t
    }
}

const NODE: NodeId = match NodeId::new(1) {
    Some(n) => n,
    None => panic!("1 is a valid node id"),
};

type TestNode = Node<MockCan, TestClock, 2048>;

fn node() -> (TestNode, TestClock) {
    let clock = TestClock::default();
    let mut config = NodeConfig::new(NODE);
    // Long telemetry and heartbeat periods keep the transmit log about the frames under test.
    config.telemetry_period_us = 1_000_000_000;
    config.heartbeat_period_us = 1_000_000_000;
    let mut node = Node::new(MockCan::default(), clock.clone(), config).unwrap();
    node.poll();
    node.can.tx.clear();
    (node, clock)
}

fn deliver(node: &mut TestNode, message: Message) {
    let frame: RawFrame = message.encode(NODE).unwrap();
    node.can.rx.push_back(Ok(frame));
    node.poll();
}

fn sent(node: &mut TestNode) -> Vec<Message> {
    node.can
        .tx
        .drain(..)
        .map(|f| Message::decode_frame(&f).unwrap().1)
        .collect()
}

fn actuators(messages: &[Message]) -> Vec<ActuatorCommand> {
    messages
        .iter()
        .filter_map(|m| match m {
            Message::Actuator(a) => Some(*a),
            _ => None,
        })
        .collect()
}

fn transfer_statuses(messages: &[Message]) -> Vec<TransferStatus> {
    messages
        .iter()
        .filter_map(|m| match m {
            Message::TransferStatus(s) => Some(*s),
            _ => None,
        })
        .collect()
}

fn sensor(beta: f32, seq: u8) -> Message {
    Message::Sensor(SensorState {
        alpha: 0.0,
        beta,
        alpha_rate: 0.0,
        beta_rate: 0.0,
        seq,
    })
}

fn run_pd(node: &mut TestNode) {
    deliver(node, Message::Mode(ModeCommand::Arm));
    deliver(node, Message::Mode(ModeCommand::Run(ControllerId::Pd)));
    node.can.tx.clear();
}

#[test]
fn a_sensor_frame_runs_one_pd_step() {
    let (mut node, _) = node();
    deliver(&mut node, sensor(0.1, 3));
    let idle = actuators(&sent(&mut node));
    assert_eq!(idle.len(), 1);
    assert_eq!(
        (idle[0].torque, idle[0].seq, idle[0].mode),
        (0.0, 3, NodeMode::Idle)
    );
    run_pd(&mut node);
    deliver(&mut node, sensor(0.1, 4));
    let out = actuators(&sent(&mut node));
    let mut pd = Pd::new(twin::PD).unwrap();
    // The law on the state as the frame carries it (β on a 0.0005 rad grid).
    let state = PendulumState {
        beta: decoded_beta(0.1),
        ..Default::default()
    };
    let expected = pd.step(&state, &Reference::default()).torque;
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].seq, 4);
    assert_eq!(
        out[0].torque, expected,
        "the actuator frame carries the f32 bits"
    );
    assert_eq!(out[0].mode, NodeMode::Running);
}

fn decoded_beta(beta: f32) -> f32 {
    let frame: RawFrame = sensor(beta, 0).encode(NODE).unwrap();
    match Message::decode_frame(&frame).unwrap().1 {
        Message::Sensor(s) => s.beta,
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_resent_sensor_frame_gets_the_same_answer_without_a_second_step() {
    let (mut node, _) = node();
    run_pd(&mut node);
    deliver(&mut node, sensor(0.1, 4));
    deliver(&mut node, sensor(0.1, 4));
    let out = actuators(&sent(&mut node));
    assert_eq!(out.len(), 2);
    assert_eq!(out[0], out[1]);
    assert_eq!(node.duplicate_sensor_frames(), 1);
    // The next frame (another seq, or the same seq with other values) is a new step.
    deliver(&mut node, sensor(0.1, 5));
    deliver(&mut node, sensor(0.2, 5));
    assert_eq!(actuators(&sent(&mut node)).len(), 2);
    assert_eq!(node.duplicate_sensor_frames(), 1);
}

#[test]
fn the_arm_angle_is_counted_across_turns() {
    // LQR sees the arm angle; a frame pair across ±π must not look like a 2π jump.
    let (mut node, _) = node();
    deliver(&mut node, Message::Mode(ModeCommand::Arm));
    deliver(
        &mut node,
        Message::Mode(ModeCommand::Run(ControllerId::Lqr)),
    );
    sent(&mut node);
    let arm = |alpha: f32, seq| {
        Message::Sensor(SensorState {
            alpha,
            beta: 0.0,
            alpha_rate: 0.0,
            beta_rate: 0.0,
            seq,
        })
    };
    deliver(&mut node, arm(3.1, 0));
    deliver(&mut node, arm(-3.1, 1));
    let out = actuators(&sent(&mut node));
    let k_alpha = twin::LQR.gains[0];
    // u = −k_α·α with α ≈ 3.1 and then α ≈ 2π − 3.1 ≈ 3.18: close, not of opposite sign.
    assert!(
        (out[1].torque - -k_alpha * (core::f32::consts::TAU - 3.1)).abs() < 0.01,
        "{:?}",
        out
    );
    assert!((out[0].torque - -k_alpha * 3.1).abs() < 0.01);
}

#[test]
fn watchdog_trips_exactly_after_its_bound() {
    let (mut node, clock) = node();
    run_pd(&mut node);
    let bound = node.config().watchdog_us();
    // Armed and running without a plant: nothing to watch yet.
    clock.now.set(10 * bound);
    node.poll();
    assert_eq!(node.mode(), NodeMode::Running);
    deliver(&mut node, sensor(0.0, 7));
    sent(&mut node);
    let last = 10 * bound;
    clock.now.set(last + bound);
    node.poll();
    assert_eq!(
        node.mode(),
        NodeMode::Running,
        "at the bound: still running"
    );
    clock.now.set(last + bound + 1);
    node.poll();
    assert_eq!(node.mode(), NodeMode::Fault);
    let out = sent(&mut node);
    let zero = actuators(&out);
    assert_eq!(zero.len(), 1);
    assert!(zero[0].flags.watchdog && zero[0].flags.fault && zero[0].torque == 0.0);
    assert_eq!(zero[0].seq, 7, "names the last sensor frame");
    assert!(out
        .iter()
        .any(|m| matches!(m, Message::Status(s) if s.faults.has(FaultFlags::WATCHDOG))));
    // Faulted: sensor frames get zero torque until re-armed.
    deliver(&mut node, sensor(0.2, 1));
    assert_eq!(actuators(&sent(&mut node))[0].torque, 0.0);
    deliver(&mut node, Message::Mode(ModeCommand::Run(ControllerId::Pd)));
    assert_eq!(
        node.mode(),
        NodeMode::Fault,
        "run without re-arm is refused"
    );
    deliver(&mut node, Message::Mode(ModeCommand::Arm));
    assert_eq!(node.mode(), NodeMode::Armed);
    assert_eq!(node.status().watchdog_trips, 1);
    assert_eq!(node.status().faults, FaultFlags::default());
}

fn net_file(name: &str, hidden: u16) -> std::vec::Vec<u8> {
    let n = usize::from(hidden);
    let weights = (0..n * 5 + n + n).map(|i| (i as f32) * 1e-3).collect();
    ModelFile::mlp(
        name,
        5,
        hidden,
        1,
        neurocan_shared::model::Activation::Tanh,
        false,
        weights,
    )
    .to_bytes()
    .unwrap()
}

/// Begin and send `file` over ISO-TP, answering flow control; returns what the node sent.
fn upload(
    node: &mut TestNode,
    clock: &TestClock,
    role: ModelRole,
    file: &[u8],
    length: u16,
    crc: u32,
) -> Vec<Message> {
    let mut out = Vec::new();
    deliver(
        node,
        Message::TransferControl(TransferControl::Begin {
            role,
            length,
            file_crc: crc,
        }),
    );
    out.extend(sent(node));
    let (mut tx, first) = Sender::new(file, isotp::Config::default(), clock.now.get()).unwrap();
    deliver(
        node,
        Message::IsoTpData(IsoTpBytes {
            len: 8,
            data: first,
        }),
    );
    for _ in 0..1000 {
        for m in sent(node) {
            if let Message::IsoTpFlow(fc) = m {
                if tx.on_frame(fc.as_slice(), clock.now.get()).is_err() {
                    out.push(m);
                    return out;
                }
            }
            out.push(m);
        }
        match tx.poll(clock.now.get()) {
            Ok(Some(frame)) => deliver(
                node,
                Message::IsoTpData(IsoTpBytes {
                    len: 8,
                    data: frame,
                }),
            ),
            _ => break,
        }
    }
    out.extend(sent(node));
    out
}

fn crc_of(file: &[u8]) -> u32 {
    u32::from_le_bytes([
        file[file.len() - 4],
        file[file.len() - 3],
        file[file.len() - 2],
        file[file.len() - 1],
    ])
}

#[test]
fn upload_stages_commit_swaps_and_checks_refuse() {
    let (mut node, clock) = node();
    let n_u = net_file("n_u", 20);
    let n_cr = net_file("n_cr", 20);
    let out = upload(
        &mut node,
        &clock,
        ModelRole::InverseDynamics,
        &n_u,
        n_u.len() as u16,
        crc_of(&n_u),
    );
    let last = *transfer_statuses(&out).last().unwrap();
    assert_eq!(
        (last.op, last.result, last.staged_roles, last.active_roles),
        (TransferOp::Data, TransferResult::Ok, 1, 0)
    );
    assert_eq!(
        node.active_crc(ModelRole::InverseDynamics),
        None,
        "staged, not active"
    );
    // Wrong CRC announced, wrong length announced, wrong shape.
    let out = upload(
        &mut node,
        &clock,
        ModelRole::ComputedReference,
        &n_cr,
        n_cr.len() as u16,
        7,
    );
    assert_eq!(
        transfer_statuses(&out).last().unwrap().result,
        TransferResult::CrcMismatch
    );
    let out = upload(
        &mut node,
        &clock,
        ModelRole::ComputedReference,
        &n_cr,
        n_cr.len() as u16 + 1,
        crc_of(&n_cr),
    );
    assert_eq!(
        transfer_statuses(&out).last().unwrap().result,
        TransferResult::LengthMismatch
    );
    let small = net_file("small", 8);
    let out = upload(
        &mut node,
        &clock,
        ModelRole::ComputedReference,
        &small,
        small.len() as u16,
        crc_of(&small),
    );
    assert_eq!(
        transfer_statuses(&out).last().unwrap().result,
        TransferResult::WrongShape
    );
    // NCTC needs both nets.
    deliver(&mut node, Message::TransferControl(TransferControl::Commit));
    run_pd(&mut node);
    deliver(
        &mut node,
        Message::Mode(ModeCommand::Run(ControllerId::Nctc)),
    );
    assert_eq!(node.controller(), ControllerId::Pd);
    assert!(node.status().faults.has(FaultFlags::CONTROLLER_UNAVAILABLE));
    let out = upload(
        &mut node,
        &clock,
        ModelRole::ComputedReference,
        &n_cr,
        n_cr.len() as u16,
        crc_of(&n_cr),
    );
    assert_eq!(
        transfer_statuses(&out).last().unwrap().result,
        TransferResult::Ok
    );
    deliver(&mut node, Message::TransferControl(TransferControl::Commit));
    assert_eq!(
        node.active_crc(ModelRole::InverseDynamics),
        Some(crc_of(&n_u))
    );
    assert_eq!(
        node.active_crc(ModelRole::ComputedReference),
        Some(crc_of(&n_cr))
    );
    deliver(
        &mut node,
        Message::Mode(ModeCommand::Run(ControllerId::Nctc)),
    );
    assert_eq!(
        (node.mode(), node.controller()),
        (NodeMode::Running, ControllerId::Nctc)
    );
    // ISO-TP data without a begin is answered, not taken.
    node.can.tx.clear();
    deliver(
        &mut node,
        Message::IsoTpData(IsoTpBytes {
            len: 8,
            data: [0x21, 0, 0, 0, 0, 0, 0, 0],
        }),
    );
    assert_eq!(
        transfer_statuses(&sent(&mut node))[0].result,
        TransferResult::NoTransfer
    );
}

#[test]
fn transfer_times_out_without_data() {
    let (mut node, clock) = node();
    let file = net_file("n_u", 20);
    deliver(
        &mut node,
        Message::TransferControl(TransferControl::Begin {
            role: ModelRole::InverseDynamics,
            length: file.len() as u16,
            file_crc: crc_of(&file),
        }),
    );
    let (_, first) = Sender::new(&file, isotp::Config::default(), 0).unwrap();
    deliver(
        &mut node,
        Message::IsoTpData(IsoTpBytes {
            len: 8,
            data: first,
        }),
    );
    sent(&mut node);
    clock
        .now
        .set(clock.now.get() + node.config().isotp.timeout_us + 1);
    node.poll();
    let status = transfer_statuses(&sent(&mut node));
    assert_eq!(status.len(), 1);
    assert_eq!(status[0].result, TransferResult::Timeout);
}

#[test]
fn bus_errors_overruns_and_full_queues_are_reported() {
    let (mut node, clock) = node();
    run_pd(&mut node);
    node.can
        .rx
        .push_back(Err(MockError(Some(BusState::ErrorPassive))));
    node.can.rx.push_back(Err(MockError(None)));
    node.poll();
    assert_eq!(node.bus_state(), BusState::ErrorPassive);
    assert_eq!(
        node.mode(),
        NodeMode::Running,
        "error-passive is reported, not fatal"
    );
    node.can
        .rx
        .push_back(Err(MockError(Some(BusState::BusOff))));
    node.poll();
    assert_eq!(node.mode(), NodeMode::Fault);
    assert!(node.status().faults.has(FaultFlags::BUS_OFF));
    assert_eq!(node.counters().bus_errors, 3);
    // A step that takes longer than the period is an overrun.
    run_pd(&mut node);
    clock.tick.set(20_000);
    deliver(&mut node, sensor(0.0, 0));
    clock.tick.set(0);
    assert_eq!(node.status().overruns, 1);
    assert!(node.status().faults.has(FaultFlags::OVERRUN));
    node.can.tx_full = true;
    deliver(&mut node, sensor(0.0, 1));
    assert!(node.status().faults.has(FaultFlags::TX_FAILED));
}

#[test]
fn stop_is_latched_and_sends_zero_torque_at_once() {
    let (mut node, _) = node();
    run_pd(&mut node);
    deliver(&mut node, Message::Mode(ModeCommand::Stop));
    let out = sent(&mut node);
    let zero = actuators(&out);
    assert_eq!(zero.len(), 1);
    assert!(zero[0].torque == 0.0 && zero[0].flags.fault);
    assert!(out
        .iter()
        .any(|m| matches!(m, Message::Status(s) if s.mode == NodeMode::Stopped)));
    deliver(&mut node, Message::Mode(ModeCommand::Idle));
    assert_eq!(node.mode(), NodeMode::Stopped, "idle does not clear a stop");
}

fn nctc_law(id: ControllerId) -> LawConfig {
    let mut c = twin::NCTC;
    match id {
        ControllerId::NctcIntegral => c.ki = 5.0,
        ControllerId::NctcArm => c.arm_gains = [1.0, 2.0],
        _ => {}
    }
    c.envelope_policy = EnvelopePolicy::Fallback;
    c.fallback = SafeLaw::ZeroTorque;
    LawConfig::nctc_law(id, c).unwrap()
}

fn controller_file(law: LawConfig, n_u: Option<u32>, n_cr: Option<u32>) -> Vec<u8> {
    ControllerFile::new(
        "test",
        "",
        law,
        NetCrcs {
            n_u,
            n_cr,
            model: None,
        },
    )
    .to_bytes()
    .unwrap()
}

fn send_file(
    node: &mut TestNode,
    clock: &TestClock,
    role: ModelRole,
    file: &[u8],
) -> TransferResult {
    let out = upload(node, clock, role, file, file.len() as u16, crc_of(file));
    transfer_statuses(&out).last().unwrap().result
}

fn commit(node: &mut TestNode) -> TransferResult {
    deliver(node, Message::TransferControl(TransferControl::Commit));
    let status = transfer_statuses(&sent(node));
    status.last().unwrap().result
}

#[test]
fn a_controller_file_replaces_the_factory_laws_with_its_own() {
    let (mut node, clock) = node();
    let (n_u, n_cr) = (net_file("n_u", 20), net_file("n_cr", 20));
    let law = nctc_law(ControllerId::NctcIntegral);
    let file = controller_file(law, Some(crc_of(&n_u)), Some(crc_of(&n_cr)));
    assert_eq!(
        send_file(&mut node, &clock, ModelRole::InverseDynamics, &n_u),
        TransferResult::Ok
    );
    assert_eq!(
        send_file(&mut node, &clock, ModelRole::ComputedReference, &n_cr),
        TransferResult::Ok
    );
    assert_eq!(
        send_file(&mut node, &clock, ModelRole::Controller, &file),
        TransferResult::Ok
    );
    assert_eq!(node.active_law(), None, "staged, not active");
    assert_eq!(commit(&mut node), TransferResult::Ok);
    assert_eq!(node.active_law(), Some(ControllerId::NctcIntegral));
    assert_eq!(node.active_crc(ModelRole::Controller), Some(crc_of(&file)));
    // Only the committed law runs now; the factory PD is gone.
    deliver(&mut node, Message::Mode(ModeCommand::Arm));
    deliver(&mut node, Message::Mode(ModeCommand::Run(ControllerId::Pd)));
    assert_eq!(node.mode(), NodeMode::Armed);
    assert!(node.status().faults.has(FaultFlags::CONTROLLER_UNAVAILABLE));
    deliver(&mut node, Message::Mode(ModeCommand::Arm));
    deliver(
        &mut node,
        Message::Mode(ModeCommand::Run(ControllerId::NctcIntegral)),
    );
    assert_eq!(
        (node.mode(), node.controller()),
        (NodeMode::Running, ControllerId::NctcIntegral)
    );
    // The node runs exactly the law of the file: the same steps as AnyController built
    // from the same file and nets.
    sent(&mut node);
    let view = decode_controller(&file).unwrap();
    let net = |b: &[u8]| InverseNet::from_model(&model::decode(b).unwrap()).unwrap();
    let mut reference = AnyController::from_file(
        &view,
        Some(NctcNets {
            n_cr: net(&n_cr),
            n_u: net(&n_u),
        }),
        None,
    )
    .unwrap();
    for (k, beta) in [0.01f32, 0.02, -0.01].into_iter().enumerate() {
        deliver(&mut node, sensor(beta, k as u8));
        let state = PendulumState {
            beta: decoded_beta(beta),
            ..Default::default()
        };
        let expected = reference.step(&state, &Reference::default());
        assert_eq!(
            actuators(&sent(&mut node))[0].torque,
            expected.torque,
            "step {k}"
        );
    }
    // Telemetry names the law and the file.
    let info = ModelInfo {
        role: ModelRole::Controller,
        active_crc: Some(crc_of(&file)),
        staged: false,
        active_slot: 1,
        law: Some(ControllerId::NctcIntegral),
    };
    clock.now.set(clock.now.get() + 2_000_000_000);
    node.poll();
    assert!(sent(&mut node).contains(&Message::ModelInfo(info)));
}

#[test]
fn commit_refuses_a_controller_whose_nets_are_not_there_and_keeps_running() {
    let (mut node, clock) = node();
    let (n_u, n_cr) = (net_file("n_u", 20), net_file("n_cr", 20));
    run_pd(&mut node);
    // A controller naming nets the node does not have.
    let file = controller_file(nctc_law(ControllerId::Nctc), Some(1), Some(2));
    assert_eq!(
        send_file(&mut node, &clock, ModelRole::Controller, &file),
        TransferResult::Ok
    );
    assert_eq!(commit(&mut node), TransferResult::NetMismatch);
    assert_eq!(node.active_law(), None);
    assert!(
        node.staged(ModelRole::Controller),
        "still staged, for the nets to follow"
    );
    assert_eq!(
        (node.mode(), node.controller()),
        (NodeMode::Running, ControllerId::Pd)
    );
    // The right nets make it consistent, but it would change the running law: Busy.
    let file = controller_file(
        nctc_law(ControllerId::Nctc),
        Some(crc_of(&n_u)),
        Some(crc_of(&n_cr)),
    );
    send_file(&mut node, &clock, ModelRole::InverseDynamics, &n_u);
    send_file(&mut node, &clock, ModelRole::ComputedReference, &n_cr);
    send_file(&mut node, &clock, ModelRole::Controller, &file);
    assert_eq!(commit(&mut node), TransferResult::Busy);
    assert_eq!(
        node.active_crc(ModelRole::InverseDynamics),
        None,
        "nothing swapped"
    );
    deliver(&mut node, Message::Mode(ModeCommand::Stop));
    assert_eq!(commit(&mut node), TransferResult::Ok);
    assert_eq!(node.active_law(), Some(ControllerId::Nctc));
    // New nets alone would break the committed controller's CRCs.
    let other = net_file("n_u", 20).into_iter().rev().collect::<Vec<u8>>();
    let mut n_u2 = net_file("n_u2", 20);
    if n_u2 == other {
        n_u2.push(0);
    }
    send_file(&mut node, &clock, ModelRole::InverseDynamics, &n_u2);
    assert_eq!(commit(&mut node), TransferResult::NetMismatch);
    assert_eq!(
        node.active_crc(ModelRole::InverseDynamics),
        Some(crc_of(&n_u))
    );
}

#[test]
fn a_file_sent_as_the_wrong_role_is_refused() {
    let (mut node, clock) = node();
    let n_u = net_file("n_u", 20);
    let lqr = controller_file(LawConfig::Lqr(twin::LQR), None, None);
    assert_eq!(
        send_file(&mut node, &clock, ModelRole::Controller, &n_u),
        TransferResult::WrongRole
    );
    assert_eq!(
        send_file(&mut node, &clock, ModelRole::InverseDynamics, &lqr),
        TransferResult::WrongRole
    );
    assert_eq!(
        send_file(&mut node, &clock, ModelRole::Controller, &lqr),
        TransferResult::Ok
    );
    assert_eq!(commit(&mut node), TransferResult::Ok);
    deliver(&mut node, Message::Mode(ModeCommand::Arm));
    deliver(
        &mut node,
        Message::Mode(ModeCommand::Run(ControllerId::Lqr)),
    );
    assert_eq!(node.controller(), ControllerId::Lqr);
    let _ = (
        Lqr::new(twin::LQR),
        Nctc::new(twin::NCTC, net_from(&n_u), net_from(&n_u)),
    );
}

fn net_from(bytes: &[u8]) -> InverseNet {
    InverseNet::from_model(&model::decode(bytes).unwrap()).unwrap()
}

proptest! {
    #[test]
    fn no_frame_sequence_panics(frames in proptest::collection::vec((0u16..0x800, proptest::collection::vec(any::<u8>(), 0..9), 0u64..200_000), 0..60)) {
        let (mut node, clock) = node();
        for (id, data, dt) in frames {
            let frame = RawFrame::new(StandardId::new(id).unwrap(), &data).unwrap();
            node.can.rx.push_back(Ok(frame));
            clock.now.set(clock.now.get() + dt);
            node.poll();
        }
        for f in &node.can.tx {
            prop_assert!(Message::decode_frame(f).is_ok(), "the node sent an invalid frame {f:?}");
        }
    }
}

fn excitation_statuses(messages: &[Message]) -> Vec<ExcitationStatus> {
    messages
        .iter()
        .filter_map(|m| match m {
            Message::ExcitationStatus(s) => Some(*s),
            _ => None,
        })
        .collect()
}

fn prbs(amplitude: f32, periods: u16) -> neurocan_shared::excitation::ExcitationSpec {
    neurocan_shared::excitation::ExcitationSpec {
        signal: neurocan_shared::excitation::ExcitationSignal::Prbs { hold: 2 },
        amplitude,
        seed: 11,
        periods,
    }
}

fn start(node: &mut TestNode, spec: neurocan_shared::excitation::ExcitationSpec) -> Vec<Message> {
    deliver(node, Message::Excitation(ExcitationCommand::Start(spec)));
    sent(node)
}

/// The pendulum angles of a test run: inside the guard, some far enough out that PD
/// saturates (|kp| · 0.3 > the limit), so clipping of the sum is exercised.
fn betas(n: usize) -> Vec<f32> {
    (0..n)
        .map(|k| 0.3 * libm::sinf(k as f32 * 0.37) * if k % 5 == 0 { 1.0 } else { 0.05 })
        .collect()
}

#[test]
fn the_actuator_frame_carries_the_law_plus_the_host_s_regeneration_bit_for_bit() {
    for (kind, amplitude) in [(0u8, 0.05f32), (1, 0.4), (2, 0.8)] {
        let (mut node, _) = node();
        run_pd(&mut node);
        let spec = match kind {
            0 => prbs(amplitude, 60),
            1 => neurocan_shared::excitation::ExcitationSpec {
                signal: neurocan_shared::excitation::ExcitationSignal::Aprbs {
                    hold_min: 1,
                    hold_max: 4,
                },
                ..prbs(amplitude, 60)
            },
            _ => neurocan_shared::excitation::ExcitationSpec {
                signal: neurocan_shared::excitation::ExcitationSignal::Multisine {
                    lowest: 5,
                    highest: 60,
                },
                ..prbs(amplitude, 60)
            },
        };
        let answer = excitation_statuses(&start(&mut node, spec));
        assert_eq!(answer.len(), 1);
        assert_eq!(answer[0].state, ExcitationState::Running);
        assert_eq!(answer[0].kind, Some(spec.signal.kind()));
        // What the host does: the spec as the frame carried it, the same generator, the
        // same law on the states as the sensor frames carried them.
        let mut regenerated = Generator::new(&spec.as_sent().unwrap()).unwrap();
        let mut pd = Pd::new(twin::PD).unwrap();
        let (mut clipped, mut ended) = (0, Vec::new());
        for (k, beta) in betas(80).into_iter().enumerate() {
            deliver(&mut node, sensor(beta, k as u8));
            let out = sent(&mut node);
            let a = actuators(&out)[0];
            let state = PendulumState {
                beta: decoded_beta(beta),
                ..Default::default()
            };
            let law = pd.step(&state, &Reference::default()).torque;
            match regenerated.next_sample() {
                Some(e) => {
                    let (applied, saturated) = saturate(law + e, twin::TORQUE_LIMIT);
                    assert!(a.flags.excited, "step {k}");
                    assert_eq!(a.torque.to_bits(), applied.to_bits(), "step {k}");
                    assert_eq!(a.flags.saturated, saturated, "step {k}");
                    assert!(a.torque.abs() <= twin::TORQUE_LIMIT);
                    clipped += usize::from(saturated);
                }
                None => {
                    assert!(!a.flags.excited, "step {k}: after the last sample");
                    assert_eq!(a.torque.to_bits(), law.to_bits(), "step {k}");
                }
            }
            ended.extend(excitation_statuses(&out).into_iter().map(|s| (k, s)));
        }
        assert!(clipped > 0, "some sums clipped at the limit");
        // One status when it ends, right after its last sample.
        assert_eq!(ended.len(), 1, "{ended:?}");
        let (k, status) = ended[0];
        assert_eq!(k, 59);
        assert_eq!(status.state, ExcitationState::Finished);
        assert_eq!(status.samples, 60);
        assert_eq!(node.excitation_status(), status);
    }
}

#[test]
fn a_resent_sensor_frame_does_not_advance_the_excitation() {
    let (mut node, _) = node();
    run_pd(&mut node);
    start(&mut node, prbs(0.5, 0));
    deliver(&mut node, sensor(0.01, 1));
    deliver(&mut node, sensor(0.01, 1));
    let out = actuators(&sent(&mut node));
    assert_eq!(out[0], out[1]);
    assert_eq!(node.excitation_status().samples, 1);
}

#[test]
fn the_guard_a_non_finite_value_and_every_command_end_it_and_say_why() {
    let ends = |setup: &dyn Fn(&mut TestNode, &TestClock)| {
        let (mut node, clock) = node();
        run_pd(&mut node);
        start(&mut node, prbs(0.5, 0));
        deliver(&mut node, sensor(0.01, 1));
        assert!(actuators(&sent(&mut node))[0].flags.excited);
        setup(&mut node, &clock);
        let out = sent(&mut node);
        let statuses = excitation_statuses(&out);
        assert_eq!(statuses.len(), 1, "one status, at once: {out:?}");
        // Nothing is added after the end.
        deliver(&mut node, sensor(0.01, 9));
        if let Some(a) = actuators(&sent(&mut node)).first() {
            assert!(!a.flags.excited);
        }
        (statuses[0].state, statuses[0].samples, actuators(&out))
    };
    // The pendulum leaves the guard: that step is the law's alone.
    let (state, samples, out) = ends(&|node, _| deliver(node, sensor(BETA_GUARD + 0.01, 2)));
    assert_eq!((state, samples), (ExcitationState::Guard, 1));
    assert!(!out[0].flags.excited);
    let (state, ..) = ends(&|node, _| deliver(node, sensor(-(BETA_GUARD + 0.01), 2)));
    assert_eq!(state, ExcitationState::Guard);
    let (state, ..) = ends(&|node, _| deliver(node, sensor(f32::NAN, 2)));
    assert_eq!(state, ExcitationState::NonFinite);
    let (state, ..) = ends(&|node, _| deliver(node, Message::Excitation(ExcitationCommand::Stop)));
    assert_eq!(state, ExcitationState::Stopped);
    for command in [
        ModeCommand::Idle,
        ModeCommand::Arm,
        ModeCommand::Stop,
        ModeCommand::Run(ControllerId::Pd),
        ModeCommand::Run(ControllerId::Lqr),
    ] {
        let (state, ..) = ends(&|node, _| deliver(node, Message::Mode(command)));
        assert_eq!(state, ExcitationState::ModeChange, "{command:?}");
    }
    let (state, ..) = ends(&|node, clock| {
        clock
            .now
            .set(clock.now.get() + node.config().watchdog_us() + 1);
        node.poll();
    });
    assert_eq!(state, ExcitationState::ModeChange, "watchdog");
}

#[test]
fn a_start_while_not_running_is_refused_and_telemetry_reports_the_state() {
    let (mut node, clock) = node();
    let refused = excitation_statuses(&start(&mut node, prbs(0.5, 0)));
    assert_eq!(refused[0].state, ExcitationState::Refused);
    deliver(&mut node, Message::Mode(ModeCommand::Arm));
    let refused = excitation_statuses(&start(&mut node, prbs(0.5, 0)));
    assert_eq!(refused[0].state, ExcitationState::Refused);
    deliver(&mut node, sensor(0.01, 1));
    assert!(!actuators(&sent(&mut node))[0].flags.excited);
    deliver(&mut node, Message::Mode(ModeCommand::Run(ControllerId::Pd)));
    start(&mut node, prbs(0.5, 0));
    for k in 0..3 {
        deliver(&mut node, sensor(0.01, k + 2));
    }
    sent(&mut node);
    // Past the telemetry period, with a sensor frame in the same poll (no watchdog trip).
    clock.now.set(clock.now.get() + 2_000_000_000);
    deliver(&mut node, sensor(0.01, 9));
    let telemetry = excitation_statuses(&sent(&mut node));
    assert_eq!(telemetry.len(), 1);
    assert_eq!(telemetry[0].state, ExcitationState::Running);
    assert_eq!(telemetry[0].samples, 4);
    assert_eq!(telemetry[0].seed, 11);
}
