//! The adapter against a scripted serial port, and the node running over it.
extern crate std;

use std::collections::VecDeque;
use std::vec;
use std::vec::Vec;

use embedded_can::{nb::Can, Frame, StandardId};
use embedded_hal_nb::serial::{ErrorKind, ErrorType, Read, Write};
use neurocan_shared::can::slcan::{encode_frame, Bitrate, SlcanError, BEL};
use neurocan_shared::can::{Message, ModeCommand, NodeId, NodeMode, RawFrame, SensorState};
use proptest::prelude::*;

use super::*;
use crate::node::{Clock, Node, NodeConfig};

/// A serial port the test feeds and reads; `room` limits how many bytes it accepts.
#[derive(Default)]
struct TestPort {
    rx: VecDeque<Result<u8, ErrorKind>>,
    tx: Vec<u8>,
    room: Option<usize>,
}

impl ErrorType for TestPort {
    type Error = ErrorKind;
}

impl Read<u8> for TestPort {
    fn read(&mut self) -> nb::Result<u8, ErrorKind> {
        match self.rx.pop_front() {
            Some(Ok(byte)) => Ok(byte),
            Some(Err(e)) => Err(nb::Error::Other(e)),
            None => Err(nb::Error::WouldBlock),
        }
    }
}

impl Write<u8> for TestPort {
    fn write(&mut self, byte: u8) -> nb::Result<(), ErrorKind> {
        match &mut self.room {
            Some(0) => return Err(nb::Error::WouldBlock),
            Some(room) => *room -= 1,
            None => {}
        }
        self.tx.push(byte);
        Ok(())
    }

    fn flush(&mut self) -> nb::Result<(), ErrorKind> {
        Ok(())
    }
}

type Adapter = SlcanAdapter<TestPort, 64>;

fn adapter() -> Adapter {
    SlcanAdapter::new(TestPort::default(), 0xC0DE)
}

fn feed(adapter: &mut Adapter, bytes: &[u8]) {
    adapter.serial_mut().rx.extend(bytes.iter().map(|b| Ok(*b)));
}

/// Every `receive` result until the port is empty (a `WouldBlock` with nothing left).
fn receive_all(adapter: &mut Adapter) -> Vec<Result<RawFrame, AdapterError>> {
    let mut out = Vec::new();
    loop {
        match adapter.receive() {
            Ok(frame) => out.push(Ok(frame)),
            Err(nb::Error::Other(e)) => out.push(Err(e)),
            Err(nb::Error::WouldBlock) if adapter.serial_mut().rx.is_empty() => return out,
            Err(nb::Error::WouldBlock) => {}
        }
    }
}

fn written(adapter: &mut Adapter) -> Vec<u8> {
    core::mem::take(&mut adapter.serial_mut().tx)
}

fn frame(id: u16, data: &[u8]) -> RawFrame {
    RawFrame::new(StandardId::new(id).unwrap(), data).unwrap()
}

#[test]
fn slcand_set_up_opens_the_channel_at_500k() {
    let mut a = adapter();
    // What `slcand -o -c -s6` writes before it attaches the line discipline.
    feed(&mut a, b"C\rS6\rO\r");
    assert!(receive_all(&mut a).is_empty());
    assert_eq!(written(&mut a), b"\r\r\r");
    assert!(a.is_open());
    assert_eq!(a.bitrate(), Some(Bitrate::Kbit500));
    assert_eq!(a.stats().lines_refused, 0);
}

#[test]
fn frames_pass_only_while_open() {
    let mut a = adapter();
    feed(&mut a, b"t1230\r");
    assert_eq!(
        receive_all(&mut a),
        vec![Err(AdapterError::ChannelClosed { command: b't' })]
    );
    assert_eq!(written(&mut a), [BEL]);
    assert_eq!(a.transmit(&frame(0x031, &[1])), Err(nb::Error::WouldBlock));
    assert!(written(&mut a).is_empty());

    feed(&mut a, b"O\rt0212ABCD\rT000001230\r");
    assert_eq!(
        receive_all(&mut a),
        vec![
            Ok(frame(0x021, &[0xAB, 0xCD])),
            Ok(RawFrame::new(embedded_can::ExtendedId::new(0x123).unwrap(), &[]).unwrap())
        ]
    );
    assert_eq!(written(&mut a), b"\rz\rZ\r");
    assert_eq!(a.transmit(&frame(0x031, &[1, 2])), Ok(None));
    assert_eq!(written(&mut a), b"t03120102\r");
    let stats = a.stats();
    assert_eq!((stats.frames_in, stats.frames_out), (2, 1));

    feed(&mut a, b"C\rt1230\r");
    assert_eq!(
        receive_all(&mut a),
        vec![Err(AdapterError::ChannelClosed { command: b't' })]
    );
    assert!(!a.is_open());
}

#[test]
fn a_bad_line_costs_only_that_line() {
    let mut a = adapter();
    feed(&mut a, b"O\rt12\rt1231AA\rX\rt1230\r");
    assert_eq!(
        receive_all(&mut a),
        vec![
            Err(AdapterError::Line(SlcanError::BadLength {
                command: b't',
                expected: 5,
                found: 3
            })),
            Ok(frame(0x123, &[0xAA])),
            Err(AdapterError::Line(SlcanError::UnknownCommand {
                command: b'X'
            })),
            Ok(frame(0x123, &[])),
        ]
    );
    assert_eq!(written(&mut a), b"\r\x07z\r\x07z\r");
    assert_eq!(a.stats().lines_refused, 2);
}

#[test]
fn commands_follow_the_channel_state() {
    let mut a = adapter();
    feed(&mut a, b"C\rs031C\rO\rO\rS6\rs031C\rV\rN\rF\rF\r");
    assert_eq!(
        receive_all(&mut a),
        vec![
            Err(AdapterError::ChannelOpen { command: b'O' }),
            Err(AdapterError::ChannelOpen { command: b'S' }),
            Err(AdapterError::ChannelOpen { command: b's' }),
        ]
    );
    // The first F reports the refused lines (bus error flag) and clears the flags.
    assert_eq!(
        written(&mut a),
        b"\r\r\r\x07\x07\x07V1010\rNC0DE\rF80\rF00\r"
    );
    assert_eq!(a.bit_timing(), Some((0x03, 0x1C)));
    assert_eq!(a.bitrate(), None);
}

#[test]
fn a_full_queue_refuses_frames_whole_and_drains_in_order() {
    let mut a = adapter();
    feed(&mut a, b"O\r");
    receive_all(&mut a);
    written(&mut a);
    a.serial_mut().room = Some(0);
    let f = frame(0x7FF, &[0x11; 8]);
    let line = encode_frame(&f).unwrap();
    let fits = 64 / line.len();
    for _ in 0..fits {
        assert_eq!(a.transmit(&f), Ok(None));
    }
    assert_eq!(a.transmit(&f), Err(nb::Error::WouldBlock));
    assert_eq!(a.pending_tx(), fits * line.len());
    a.serial_mut().room = None;
    a.drain();
    let expected: Vec<u8> = (0..fits).flat_map(|_| line.iter().copied()).collect();
    assert_eq!(written(&mut a), expected);
    // The refusal shows in the status flags.
    feed(&mut a, b"F\r");
    receive_all(&mut a);
    assert_eq!(written(&mut a), b"F02\r");
}

#[test]
fn one_call_reads_a_bounded_number_of_bytes() {
    let mut a = adapter();
    let flood: Vec<u8> = b"N\r".iter().copied().cycle().take(4 * RX_BUDGET).collect();
    feed(&mut a, &flood);
    assert_eq!(a.receive(), Err(nb::Error::WouldBlock));
    assert_eq!(a.stats().bytes_in as usize, RX_BUDGET);
}

#[test]
fn serial_errors_are_reported_and_flagged() {
    let mut a = adapter();
    a.serial_mut().rx.push_back(Err(ErrorKind::Overrun));
    feed(&mut a, b"F\r");
    assert_eq!(
        receive_all(&mut a),
        vec![Err(AdapterError::Serial(ErrorKind::Overrun))]
    );
    assert_eq!(written(&mut a), b"F08\r");
    assert_eq!(a.stats().serial_errors, 1);
    let e = AdapterError::Serial(ErrorKind::Overrun);
    assert_eq!(
        embedded_can::Error::kind(&e),
        embedded_can::ErrorKind::Overrun
    );
    assert_eq!(e.bus_state(), None);
}

proptest! {
    /// Whatever arrives, nothing panics, every refused line gets exactly one BEL, and every
    /// frame handed out is answered.
    #[test]
    fn any_bytes_are_answered_line_by_line(
        bytes in proptest::collection::vec(
            prop_oneof![
                Just(b'\r'),
                prop::sample::select(b"OCSstTrRFVN0123456789ABCDEFZ\n".to_vec()),
                any::<u8>(),
            ],
            0..300,
        ),
    ) {
        let mut a: SlcanAdapter<TestPort, 4096> = SlcanAdapter::new(TestPort::default(), 1);
        a.serial_mut().rx.extend(bytes.iter().map(|b| Ok(*b)));
        let mut frames = 0u32;
        while !a.serial_mut().rx.is_empty() {
            if let Ok(f) = a.receive() {
                frames += 1;
                prop_assert!(f.data().len() <= 8);
            }
        }
        let stats = a.stats();
        prop_assert_eq!(stats.frames_in, frames);
        prop_assert_eq!(stats.answers_dropped, 0);
        let bels = a.serial_mut().tx.iter().filter(|b| **b == BEL).count();
        prop_assert_eq!(bels as u32, stats.lines_refused);
    }
}

/// A clock the test moves.
#[derive(Clone, Default)]
struct StepClock(std::rc::Rc<core::cell::Cell<u64>>);

impl Clock for StepClock {
    fn now_us(&self) -> u64 {
        self.0.get()
    }
}

fn line_of(message: Message, node: NodeId) -> Vec<u8> {
    let frame: RawFrame = message.encode(node).unwrap();
    encode_frame(&frame).unwrap().to_vec()
}

/// The frames the node sent, decoded from the lines the adapter wrote (answers skipped).
fn node_messages(bytes: &[u8]) -> Vec<Message> {
    bytes
        .split(|b| *b == b'\r' || *b == BEL)
        .filter(|line| line.len() > 4)
        .map(|line| {
            let Ok(Command::Transmit(frame)) = slcan::parse::<RawFrame>(line) else {
                panic!("not a frame line: {line:?}");
            };
            Message::decode_frame(&frame).unwrap().1
        })
        .collect()
}

#[test]
fn the_node_runs_unchanged_over_slcan() {
    let node_id = NodeId::new(1).unwrap();
    let clock = StepClock::default();
    let mut config = NodeConfig::new(node_id);
    config.telemetry_period_us = 1_000_000_000;
    config.heartbeat_period_us = 1_000_000_000;
    let mut node: Node<SlcanAdapter<TestPort>, StepClock> = Node::new(
        SlcanAdapter::new(TestPort::default(), 1),
        clock.clone(),
        config,
    )
    .unwrap();
    // Before the host opens the channel the node's telemetry cannot go out.
    node.poll();
    assert!(node.can_mut().serial_mut().tx.is_empty());

    let mut host = b"C\rS6\rO\r".to_vec();
    host.extend(line_of(Message::Mode(ModeCommand::Arm), node_id));
    host.extend(line_of(
        Message::Mode(ModeCommand::Run(neurocan_shared::can::ControllerId::Pd)),
        node_id,
    ));
    host.extend(line_of(
        Message::Sensor(SensorState {
            alpha: 0.0,
            beta: 0.1,
            alpha_rate: 0.0,
            beta_rate: 0.0,
            seq: 7,
        }),
        node_id,
    ));
    node.can_mut()
        .serial_mut()
        .rx
        .extend(host.iter().map(|b| Ok(*b)));
    clock.0.set(1_000);
    node.poll();
    let out = core::mem::take(&mut node.can_mut().serial_mut().tx);
    let messages = node_messages(&out);
    let actuator = messages
        .iter()
        .find_map(|m| match m {
            Message::Actuator(a) => Some(*a),
            _ => None,
        })
        .expect("an actuator frame");
    assert_eq!(actuator.seq, 7);
    assert_eq!(actuator.mode, NodeMode::Running);
    assert!(actuator.torque != 0.0, "PD answers a tilt");
    // Three commands and three frames, each answered before the node's own frames follow.
    assert!(out.starts_with(b"\r\r\rz\r"), "{out:?}");
    assert_eq!(node.counters().bus_errors, 0);

    // A line that lost a byte is refused and counted as one bus error; the node goes on.
    let mut damaged = line_of(
        Message::Sensor(SensorState {
            alpha: 0.0,
            beta: 0.1,
            alpha_rate: 0.0,
            beta_rate: 0.0,
            seq: 8,
        }),
        node_id,
    );
    damaged.remove(5);
    node.can_mut()
        .serial_mut()
        .rx
        .extend(damaged.iter().map(|b| Ok(*b)));
    node.poll();
    assert_eq!(node.counters().bus_errors, 1);
    assert_eq!(node.can_mut().serial_mut().tx, [BEL]);
}
