//! The whole firmware node (`firmware::node`) fed arbitrary frame sequences on a simulated
//! clock (`host::can::lockstep`): uploads, commits, mode changes and sensor frames as the
//! fuzzer builds them. Nothing panics, every frame the node sends decodes, and every actuator
//! frame carries a finite torque within the limit of the law that computed it (the committed
//! controller file's, or the factory limit), zero unless running. Every active file's CRC is
//! the CRC of a message the node was sent whole that decodes: never a partial, corrupted or
//! unverified file.
//!
//! Input: a sequence of operations, each led by one byte (`op & 3`):
//! - 0 `kind len bytes…`: a frame for node 1 of message kind `kind % 13` (the fuzzer
//!   reaches the node's identifiers at once);
//! - 1 `lo hi len bytes…`: a frame with any 11-bit identifier;
//! - 2 `n`: the clock moves `n · 250` µs, then one poll;
//! - 3: one poll.

use std::collections::HashMap;

use embedded_can::{Frame, Id, StandardId};
use neurocan_firmware::node::{Node, NodeConfig};
use neurocan_firmware::twin;
use neurocan_host::can::lockstep::{FaultRates, SimClock, Wire};
use neurocan_shared::can::isotp::{Config, Receiver, RxEvent};
use neurocan_shared::can::{split_id, Message, MessageKind, ModelRole, NodeId, NodeMode, RawFrame};
use neurocan_shared::model::{self, controller::decode_controller};

/// What the fuzzer sent whole: the CRCs of every reassembled message that decodes, with the
/// torque limit of the ones that are controller files.
#[derive(Default)]
struct Sent {
    rx: Option<Receiver<2048>>,
    files: HashMap<u32, Option<f32>>,
}

impl Sent {
    fn frame(&mut self, node: NodeId, frame: &RawFrame) {
        let Id::Standard(id) = frame.id() else { return };
        if split_id(id) != Ok((MessageKind::IsoTpData, node)) {
            return;
        }
        // No timeout: this receiver completes every message the node could have.
        let rx = self.rx.get_or_insert_with(|| {
            Receiver::new(Config {
                timeout_us: u64::MAX,
                ..Config::default()
            })
        });
        if let RxEvent::Complete { .. } = rx.on_frame(frame.data(), 0).event {
            let bytes = rx.message().unwrap_or(&[]);
            if let Ok(view) = model::decode(bytes) {
                self.files.insert(view.crc, None);
            }
            if let Ok(view) = decode_controller(bytes) {
                self.files
                    .insert(view.crc, Some(view.header.law.torque_limit()));
            }
        }
    }
}

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    let Some(node_id) = NodeId::new(1) else {
        return;
    };
    let clock = SimClock::default();
    let (mut wire, port) = Wire::new(FaultRates::default(), 0);
    let Ok(mut node) = Node::<_, _>::new(port, clock.clone(), NodeConfig::new(node_id)) else {
        return;
    };
    let mut sent = Sent::default();
    let mut input = data.iter().copied();
    while let Some(op) = input.next() {
        let frame = match op & 3 {
            0 => {
                let kind = input.next().unwrap_or(0) % 13;
                StandardId::new((u16::from(kind) << 4) | u16::from(node_id.get()))
            }
            1 => {
                let lo = input.next().unwrap_or(0);
                let hi = input.next().unwrap_or(0);
                StandardId::new(u16::from_le_bytes([lo, hi]) & 0x7FF)
            }
            2 => {
                clock.advance(u64::from(input.next().unwrap_or(0)) * 250);
                None
            }
            _ => None,
        };
        if let Some(id) = frame {
            let len = usize::from(input.next().unwrap_or(0) % 9);
            let bytes: Vec<u8> = input.by_ref().take(len).collect();
            let Some(frame) = RawFrame::new(id, &bytes) else {
                continue;
            };
            sent.frame(node_id, &frame);
            wire.send_to_node(clock.now(), frame);
            wire.pump(clock.now());
            continue;
        }
        // A commit may land inside this poll: a frame before it ran the old law.
        let before = limit(&node, &sent);
        node.poll();
        let limit = before.max(limit(&node, &sent));
        for frame in wire.pump(clock.now()).sent_by_node {
            check_sent(limit, &frame);
        }
        for role in ModelRole::ALL {
            if let Some(crc) = node.active_crc(role) {
                assert!(
                    sent.files.contains_key(&crc),
                    "active {} file {crc:#010x} was never sent whole",
                    role.name()
                );
            }
        }
    }
}

type FuzzNode = Node<neurocan_host::can::lockstep::Port, SimClock>;

/// The torque limit of the law the node runs: the committed controller file's, or the
/// factory laws' when none is committed.
fn limit(node: &FuzzNode, sent: &Sent) -> f32 {
    node.active_crc(ModelRole::Controller)
        .and_then(|crc| sent.files.get(&crc).copied().flatten())
        .unwrap_or(twin::TORQUE_LIMIT)
}

fn check_sent(limit: f32, frame: &RawFrame) {
    let (_, message) = Message::decode_frame(frame).expect("every frame the node sends decodes");
    let Message::Actuator(a) = message else {
        return;
    };
    assert!(a.torque.is_finite(), "torque {}", a.torque);
    assert!(
        a.torque.abs() <= limit,
        "torque {} beyond ±{limit}",
        a.torque
    );
    if a.mode != NodeMode::Running {
        assert_eq!(a.torque, 0.0, "torque in mode {}", a.mode.name());
    }
}
