//! Hand-made frame sequences with the figures they must give, worked out by hand.

use super::*;
use neurocan_shared::can::{ActuatorCommand, ReferenceSetpoint, SensorState};

const QUANTUM: f64 = 0.0005; // the angle signals' resolution (rad), from the DBC

fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

fn frame(n: u8, message: Message) -> RawFrame {
    message.encode(node(n)).unwrap()
}

fn sensor(n: u8, seq: u8, beta: f32) -> RawFrame {
    frame(
        n,
        Message::Sensor(SensorState {
            alpha: 0.5,
            beta,
            alpha_rate: -1.25,
            beta_rate: 0.0,
            seq,
        }),
    )
}

fn actuator(n: u8, seq: u8, torque: f32) -> RawFrame {
    frame(
        n,
        Message::Actuator(ActuatorCommand {
            torque,
            seq,
            flags: ActuatorFlags::default(),
            controller: ControllerId::Lqr,
            mode: NodeMode::Running,
        }),
    )
}

fn scope(window_us: Option<u64>) -> Scope {
    Scope::new(ScopeConfig::new(node(1), window_us))
}

#[test]
fn answers_pair_with_their_sensor_frame_and_latency_is_answer_minus_sensor_time() {
    let mut s = scope(None);
    // 100 Hz: sensor frames at 0, 10, 20 ms; seq 0 answered after 2 ms, seq 1 after 12 ms
    // (past the 10 ms deadline, after the next sensor frame), seq 2 not yet.
    s.feed(1_000_000, &sensor(1, 0, 0.1));
    s.feed(1_002_000, &actuator(1, 0, 0.25));
    s.feed(1_010_000, &sensor(1, 1, 0.1));
    s.feed(1_020_000, &sensor(1, 2, 0.1));
    s.feed(1_022_000, &actuator(1, 1, -0.5));
    let samples: Vec<_> = s.samples().iter().copied().collect();
    assert_eq!(samples.len(), 3);
    assert_eq!(samples[0].latency_us(), Some(2_000));
    assert_eq!(samples[1].latency_us(), Some(12_000));
    assert_eq!(samples[2].answer, None);
    assert_eq!(samples[0].input(), 0.25);
    assert_eq!(samples[1].input(), -0.5);
    assert!(samples[2].input().is_nan());
    let sum = s.summary();
    assert_eq!((sum.samples, sum.answered, sum.late), (3, 2, 1));
    // The newest sample is still waiting: not unanswered.
    assert_eq!(sum.unanswered, 0);
    assert_eq!(sum.deadline_misses(), 1);
    let lat = sum.latency.unwrap();
    assert_eq!(
        (lat.min, lat.median, lat.p99, lat.max),
        (2_000, 2_000, 12_000, 12_000)
    );
    assert!((sum.span_s - 0.02).abs() < 1e-12);
    assert!((sum.rate_hz - 100.0).abs() < 1e-9);
    assert_eq!(sum.max_abs_input, 0.5);
    assert_eq!(s.tally().late, 1);
    assert_eq!(s.tally().answered, 2);
    assert_eq!(s.running_law(), Some(ControllerId::Lqr));
    // α, α̇ as sent (α on the 0.0005 rad grid, α̇ on the 0.01 rad/s grid).
    assert!((samples[0].alpha - 0.5).abs() <= QUANTUM / 2.0);
    assert!((samples[0].alpha_rate + 1.25).abs() <= 0.005);
}

#[test]
fn a_sensor_frame_without_an_answer_is_a_miss_once_it_leaves_the_horizon() {
    let mut s = scope(None);
    // seq 0 never answered; seqs 1..=MATCH_HORIZON answered at once.
    s.feed(0, &sensor(1, 0, 0.0));
    for k in 1..=MATCH_HORIZON as u8 {
        let t = u64::from(k) * 10_000;
        assert_eq!(s.tally().unanswered, 0, "settled too early at seq {k}");
        s.feed(t, &sensor(1, k, 0.0));
        s.feed(t + 500, &actuator(1, k, 0.0));
    }
    assert_eq!(s.tally().unanswered, 1);
    assert_eq!(s.tally().deadline_misses(), 1);
    assert_eq!(s.summary().unanswered, 1);
    // A late answer to seq 0 now matches nothing.
    s.feed(200_000, &actuator(1, 0, 0.0));
    assert_eq!(s.tally().stale_answers, 1);
    assert_eq!(s.samples()[0].answer, None);
}

#[test]
fn skipped_and_resent_sequence_numbers_are_counted_and_a_mode_command_restarts() {
    let mut s = scope(None);
    for (t, seq) in [(0, 0), (10_000, 1), (40_000, 4), (41_000, 4)] {
        s.feed(t, &sensor(1, seq, 0.0));
    }
    // 2 and 3 never seen; 4 sent twice.
    assert_eq!(s.tally().seq_skipped, 2);
    assert_eq!(s.tally().resent, 1);
    assert_eq!(s.tally().sensor_frames, 4);
    assert_eq!(s.samples().len(), 3);
    // Wrapping 254, 255, 0, 1: nothing skipped.
    let mut w = scope(None);
    for (k, seq) in [254u8, 255, 0, 1].into_iter().enumerate() {
        w.feed(k as u64 * 10_000, &sensor(1, seq, 0.0));
    }
    assert_eq!(w.tally().seq_skipped, 0);
    // A new run after a mode command starts at seq 0: not a skip of 251 frames.
    s.feed(50_000, &frame(1, Message::Mode(ModeCommand::Arm)));
    s.feed(60_000, &sensor(1, 0, 0.0));
    assert_eq!(s.tally().seq_skipped, 2);
    assert_eq!(
        s.node_state().command.map(|(_, c)| c),
        Some(ModeCommand::Arm)
    );
    // So does a pause longer than RESTART_GAP_US.
    s.feed(60_000 + RESTART_GAP_US + 1, &sensor(1, 100, 0.0));
    assert_eq!(s.tally().seq_skipped, 2);
}

#[test]
fn angles_are_unwrapped_across_pi() {
    let mut s = scope(None);
    for (k, beta) in [3.1f32, -3.1, -3.0, 3.1].into_iter().enumerate() {
        s.feed(k as u64 * 10_000, &sensor(1, k as u8, beta));
    }
    let tau = std::f64::consts::TAU;
    let b: Vec<f64> = s.samples().iter().map(|x| x.beta).collect();
    // 3.1 → −3.1 is +0.083 rad across π, not −6.2; −3.0 → 3.1 goes back.
    let expected = [3.1, -3.1 + tau, -3.0 + tau, 3.1];
    for (got, want) in b.iter().zip(expected) {
        assert!((got - want).abs() <= QUANTUM, "{b:?}");
    }
}

#[test]
fn the_reference_is_the_last_one_sent_before_the_sensor_frame() {
    let mut s = scope(None);
    s.feed(0, &sensor(1, 0, 0.0));
    let reference = |beta| {
        frame(
            1,
            Message::Reference(ReferenceSetpoint {
                beta,
                beta_rate: 0.0,
                beta_accel: 0.0,
            }),
        )
    };
    s.feed(5_000, &reference(0.2));
    s.feed(10_000, &sensor(1, 1, 0.0));
    s.feed(15_000, &reference(-0.3));
    // Node 2's reference is not node 1's.
    s.feed(
        15_500,
        &frame(
            2,
            Message::Reference(ReferenceSetpoint {
                beta: 1.0,
                beta_rate: 0.0,
                beta_accel: 0.0,
            }),
        ),
    );
    s.feed(20_000, &sensor(1, 2, 0.0));
    let r: Vec<f64> = s.samples().iter().map(|x| x.reference).collect();
    assert!(r[0].is_nan());
    assert!((r[1] - 0.2).abs() <= QUANTUM / 2.0);
    assert!((r[2] + 0.3).abs() <= QUANTUM / 2.0);
}

#[test]
fn other_nodes_are_counted_not_traced_and_switching_refeeds_the_window() {
    let mut s = scope(Some(1_000_000));
    for k in 0..10u8 {
        let t = u64::from(k) * 10_000;
        s.feed(t, &sensor(1, k, 0.1));
        s.feed(t + 100, &sensor(2, k, -0.2));
        s.feed(t + 200, &actuator(2, k, 1.0));
    }
    assert_eq!(s.samples().len(), 10);
    assert!(s.samples().iter().all(|x| x.answer.is_none()));
    assert_eq!(s.nodes_seen()[1], 10);
    assert_eq!(s.nodes_seen()[2], 20);
    assert_eq!(s.tally().node_frames, 10);
    let two = s.switch_node(node(2));
    assert_eq!(two.config().node, node(2));
    assert_eq!(two.samples().len(), 10);
    assert!(two.samples().iter().all(|x| x.input() == 1.0));
    assert!(two
        .samples()
        .iter()
        .all(|x| (x.beta + 0.2).abs() <= QUANTUM / 2.0));
    assert_eq!(two.tally().frames, 30);
    assert_eq!(two.first_us(), Some(0));
}

#[test]
fn status_heartbeat_counters_and_model_info_fill_the_node_state() {
    let mut s = scope(None);
    s.feed(
        1,
        &frame(
            1,
            Message::Status(Status {
                mode: NodeMode::Armed,
                controller: ControllerId::Nctc,
                faults: neurocan_shared::can::FaultFlags(0),
                overruns: 7,
                envelope_violations: 3,
                watchdog_trips: 2,
                seq: 9,
            }),
        ),
    );
    s.feed(
        2,
        &frame(
            1,
            Message::Counters(Counters {
                unknown_ids: 1,
                bad_frames: 4,
                non_finite_inputs: 0,
                bus_errors: 5,
            }),
        ),
    );
    s.feed(
        3,
        &frame(
            1,
            Message::ModelInfo(ModelInfo {
                role: ModelRole::Controller,
                active_crc: Some(0xDEAD_BEEF),
                staged: false,
                active_slot: 1,
                law: Some(ControllerId::NctcArm),
            }),
        ),
    );
    s.feed(
        4,
        &frame(
            1,
            Message::Heartbeat(Heartbeat {
                counter: 3,
                mode: NodeMode::Running,
                uptime_s: 12,
            }),
        ),
    );
    let n = s.node_state();
    assert_eq!(n.status.unwrap().1.overruns, 7);
    assert_eq!(n.counters.unwrap().1.bad_frames, 4);
    assert_eq!(n.file_law(), Some(ControllerId::NctcArm));
    assert_eq!(
        n.model(ModelRole::Controller).unwrap().active_crc,
        Some(0xDEAD_BEEF)
    );
    assert_eq!(n.model(ModelRole::InverseDynamics), None);
    // The heartbeat came last: its mode is the node's.
    assert_eq!(n.mode, Some((4, NodeMode::Running)));
    assert_eq!(n.heartbeat.unwrap().1.uptime_s, 12);
}

#[test]
fn frames_the_decoder_refuses_are_counted_and_never_traced() {
    let mut s = scope(None);
    let id = |raw| embedded_can::StandardId::new(raw).unwrap();
    // Node 1's sensor id with 3 bytes instead of 8; an id no message has; an extended id; a
    // remote frame.
    s.feed(0, &RawFrame::new(id(0x021), &[1, 2, 3]).unwrap());
    s.feed(1, &RawFrame::new(id(0x7F1), &[0; 8]).unwrap());
    s.feed(
        2,
        &RawFrame::new(embedded_can::ExtendedId::new(0x21).unwrap(), &[0; 8]).unwrap(),
    );
    s.feed(3, &RawFrame::new_remote(id(0x021), 8).unwrap());
    assert_eq!(s.tally().undecodable, 1);
    assert_eq!(s.tally().foreign, 3);
    assert_eq!(s.tally().frames, 4);
    assert!(s.samples().is_empty());
    assert_eq!(s.frames().len(), 4);
}

#[test]
fn the_window_keeps_only_its_time_and_settles_what_it_drops() {
    let mut s = scope(Some(1_000_000));
    // 3 s at 100 Hz, every frame unanswered.
    for k in 0..300u64 {
        s.feed(k * 10_000, &sensor(1, k as u8, 0.0));
    }
    let newest = 299 * 10_000;
    assert!(s.samples().front().unwrap().time_us >= newest - 1_000_000);
    // 1 s at 100 Hz holds 101 sample times (both ends).
    assert_eq!(s.samples().len(), 101);
    assert_eq!(s.frames().len(), 101);
    // Every sample but the newest MATCH_HORIZON has been settled unanswered.
    assert_eq!(s.tally().unanswered, 300 - MATCH_HORIZON as u64);
    assert_eq!(s.summary().unanswered, 100);
}

#[test]
fn dropped_frames_reported_by_the_source_add_up() {
    let mut s = scope(None);
    s.note_dropped(3);
    s.note_dropped(4);
    assert_eq!(s.tally().dropped, 7);
    assert_eq!(s.switch_node(node(3)).tally().dropped, 7);
}

#[test]
fn latency_percentiles_follow_nearest_rank() {
    let mut v: Vec<u64> = (1..=200).rev().collect();
    let l = Latency::of(&mut v).unwrap();
    // 200 values 1..=200: median the 100th, p99 the 198th.
    assert_eq!((l.min, l.median, l.p99, l.max), (1, 100, 198, 200));
    assert_eq!(Latency::of(&mut []), None);
}

proptest::proptest! {
    #[test]
    fn any_frame_sequence_is_taken_without_panic(
        frames in proptest::collection::vec(
            (0u64..5_000_000, 0u16..0x800, proptest::collection::vec(proptest::num::u8::ANY, 0..=8)),
            0..200,
        )
    ) {
        let mut s = scope(Some(500_000));
        for (t, id, data) in frames {
            let f = RawFrame::new(embedded_can::StandardId::new(id).unwrap(), &data).unwrap();
            s.feed(t, &f);
        }
        let sum = s.summary();
        proptest::prop_assert!(sum.late <= sum.answered && sum.answered <= sum.samples);
        proptest::prop_assert!(s.tally().late <= s.tally().answered);
        proptest::prop_assert!(s.tally().node_frames + s.tally().foreign + s.tally().undecodable <= s.tally().frames);
    }
}
