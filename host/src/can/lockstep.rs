//! A single-threaded bus on a simulated clock: the firmware node's driver, a wire with
//! fault injection, and the clock, all stepped by the caller.
//!
//! The in-process [`super::bus`] runs the node on its own thread against the wall clock,
//! which is right for the tools (they wait on real timeouts) but makes every time bound in a
//! test a race with the machine's load. Here nothing runs unless the caller says so: it
//! advances a [`SimClock`], calls [`Wire::pump`] and `Node::poll`, and every time bound
//! (watchdog, ISO-TP timeouts, delays) holds to the microsecond, on any machine. The soak
//! ([`super::soak`]) and the node fuzz target run on it.
//!
//! Faults ([`FaultRates`]) act on each frame in either direction with their own
//! probability: drop, duplicate, corrupt (one random bit of the data flipped: an error the
//! CAN CRC missed), reorder (held back until the next frame in that direction passes, or
//! [`REORDER_HOLD_US`] at most) and delay (delivered [`FaultRates::delay_us`] later).

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::rc::Rc;

use embedded_can::{ErrorKind, Frame};
use neurocan_firmware::node::{BusState, CanFault, Clock};
use neurocan_shared::can::RawFrame;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Longest a reordered frame is held back when no other frame follows it (µs).
pub const REORDER_HOLD_US: u64 = 1_000;

/// A clock that moves only when told; clones share the time.
#[derive(Clone, Debug, Default)]
pub struct SimClock {
    now: Rc<Cell<u64>>,
}

impl SimClock {
    /// The time (µs).
    pub fn now(&self) -> u64 {
        self.now.get()
    }

    /// Move the clock forward by `us`.
    pub fn advance(&self, us: u64) {
        self.now.set(self.now.get().saturating_add(us));
    }
}

impl Clock for SimClock {
    fn now_us(&self) -> u64 {
        self.now.get()
    }
}

/// The node's driver never fails on this wire; the type exists for `embedded_can`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PortError;

impl embedded_can::Error for PortError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Other
    }
}

impl CanFault for PortError {
    fn bus_state(&self) -> Option<BusState> {
        None
    }
}

#[derive(Debug, Default)]
struct Queues {
    to_node: VecDeque<RawFrame>,
    from_node: Vec<RawFrame>,
}

/// The node's end of the wire: an `embedded_can::nb::Can` driver.
#[derive(Debug, Clone)]
pub struct Port {
    queues: Rc<RefCell<Queues>>,
}

impl embedded_can::nb::Can for Port {
    type Frame = RawFrame;
    type Error = PortError;

    fn transmit(&mut self, frame: &RawFrame) -> nb::Result<Option<RawFrame>, PortError> {
        self.queues.borrow_mut().from_node.push(*frame);
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<RawFrame, PortError> {
        self.queues
            .borrow_mut()
            .to_node
            .pop_front()
            .ok_or(nb::Error::WouldBlock)
    }
}

/// The chance of each fault per frame, and the delay of a delayed frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FaultRates {
    /// The frame never arrives.
    pub drop: f64,
    /// The frame arrives twice.
    pub duplicate: f64,
    /// One random bit of the data is flipped.
    pub corrupt: f64,
    /// The frame is delivered after the next one.
    pub reorder: f64,
    /// The frame arrives `delay_us` later.
    pub delay: f64,
    /// How late a delayed frame is (µs).
    pub delay_us: u64,
}

impl FaultRates {
    /// Every fault at `rate`, delays of `delay_us`.
    pub fn all(rate: f64, delay_us: u64) -> Self {
        Self {
            drop: rate,
            duplicate: rate,
            corrupt: rate,
            reorder: rate,
            delay: rate,
            delay_us,
        }
    }
}

/// How many frames each fault hit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultStats {
    /// Frames that crossed the wire (each direction, before faults).
    pub frames: u64,
    /// Dropped frames.
    pub dropped: u64,
    /// Duplicated frames.
    pub duplicated: u64,
    /// Corrupted frames.
    pub corrupted: u64,
    /// Reordered frames.
    pub reordered: u64,
    /// Delayed frames.
    pub delayed: u64,
}

impl FaultStats {
    /// Frames hit by any fault.
    pub fn total(&self) -> u64 {
        self.dropped + self.duplicated + self.corrupted + self.reordered + self.delayed
    }
}

/// One direction of the wire: frames in flight with their delivery times.
#[derive(Debug, Default)]
struct Lane {
    /// (due time, arrival order, frame), delivered in due-time order.
    in_flight: Vec<(u64, u64, RawFrame)>,
    /// A reordered frame and the time it must go at the latest.
    held: Option<(u64, RawFrame)>,
    order: u64,
}

impl Lane {
    fn schedule(&mut self, due: u64, frame: RawFrame) {
        self.order += 1;
        self.in_flight.push((due, self.order, frame));
    }

    /// Frames due at `now`, in order.
    fn due(&mut self, now: u64) -> Vec<RawFrame> {
        if let Some((deadline, frame)) = self.held {
            if deadline <= now {
                self.held = None;
                self.schedule(now, frame);
            }
        }
        let mut due: Vec<(u64, u64, RawFrame)> = Vec::new();
        self.in_flight.retain(|entry| {
            if entry.0 <= now {
                due.push(*entry);
                false
            } else {
                true
            }
        });
        due.sort_by_key(|&(at, order, _)| (at, order));
        due.into_iter().map(|(_, _, f)| f).collect()
    }
}

/// The wire between the node's [`Port`] and the host side, with faults.
#[derive(Debug)]
pub struct Wire {
    queues: Rc<RefCell<Queues>>,
    rates: FaultRates,
    rng: ChaCha8Rng,
    to_node: Lane,
    to_host: Lane,
    stats: FaultStats,
    corrupted_to_node: u64,
}

/// What one [`Wire::pump`] moved.
#[derive(Debug, Default)]
pub struct Pumped {
    /// Every frame the node transmitted since the last pump, as it sent them (before any
    /// fault): what invariants on the node's output are checked against.
    pub sent_by_node: Vec<RawFrame>,
    /// Frames delivered to the node in this pump (after faults), in order.
    pub delivered_to_node: Vec<RawFrame>,
    /// Frames that reach the host side now (after faults), in order.
    pub to_host: Vec<RawFrame>,
}

impl Wire {
    /// A wire with `rates`, its random faults seeded by `seed`, and the node's port.
    pub fn new(rates: FaultRates, seed: u64) -> (Self, Port) {
        let queues = Rc::new(RefCell::new(Queues::default()));
        let port = Port {
            queues: queues.clone(),
        };
        let wire = Self {
            queues,
            rates,
            rng: ChaCha8Rng::seed_from_u64(seed),
            to_node: Lane::default(),
            to_host: Lane::default(),
            stats: FaultStats::default(),
            corrupted_to_node: 0,
        };
        (wire, port)
    }

    /// The fault counts so far.
    pub fn stats(&self) -> FaultStats {
        self.stats
    }

    /// Frames corrupted on their way to the node (the node may count them as bad).
    pub fn corrupted_towards_node(&self) -> u64 {
        self.corrupted_to_node
    }

    /// Change the fault rates (e.g. none while a test sets something up).
    pub fn set_rates(&mut self, rates: FaultRates) {
        self.rates = rates;
    }

    fn hit(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.random::<f64>() < p
    }

    /// Put `frame` on one lane at `now`, through the faults.
    fn inject(&mut self, to_node: bool, now: u64, mut frame: RawFrame) {
        self.stats.frames += 1;
        if self.hit(self.rates.drop) {
            self.stats.dropped += 1;
            return;
        }
        if self.hit(self.rates.corrupt) && !frame.data().is_empty() {
            self.stats.corrupted += 1;
            self.corrupted_to_node += u64::from(to_node);
            let bits = frame.data().len() * 8;
            let bit = self.rng.random_range(0..bits);
            if let Some(byte) = frame.data_mut().get_mut(bit / 8) {
                *byte ^= 1 << (bit % 8);
            }
        }
        let copies = if self.hit(self.rates.duplicate) {
            self.stats.duplicated += 1;
            2
        } else {
            1
        };
        let due = if self.hit(self.rates.delay) {
            self.stats.delayed += 1;
            now.saturating_add(self.rates.delay_us)
        } else {
            now
        };
        let reorder = self.hit(self.rates.reorder);
        let lane = if to_node {
            &mut self.to_node
        } else {
            &mut self.to_host
        };
        if reorder && lane.held.is_none() {
            self.stats.reordered += 1;
            lane.held = Some((now.saturating_add(REORDER_HOLD_US), frame));
            return;
        }
        for _ in 0..copies {
            lane.schedule(due, frame);
        }
        // A held frame goes right after the frame that overtook it.
        if let Some((_, held)) = lane.held.take() {
            lane.schedule(due, held);
        }
    }

    /// Send `frame` from the host side towards the node at `now`.
    pub fn send_to_node(&mut self, now: u64, frame: RawFrame) {
        self.inject(true, now, frame);
    }

    /// Move frames at `now`: what the node transmitted goes onto the wire, and every frame
    /// due in either direction is delivered (to the node's receive queue, or returned for
    /// the host).
    pub fn pump(&mut self, now: u64) -> Pumped {
        let sent_by_node = std::mem::take(&mut self.queues.borrow_mut().from_node);
        for frame in &sent_by_node {
            self.inject(false, now, *frame);
        }
        let delivered_to_node = self.to_node.due(now);
        self.queues
            .borrow_mut()
            .to_node
            .extend(delivered_to_node.iter().copied());
        Pumped {
            sent_by_node,
            delivered_to_node,
            to_host: self.to_host.due(now),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::nb::Can;
    use embedded_can::StandardId;

    fn frame(byte: u8) -> RawFrame {
        RawFrame::new(StandardId::new(0x21).unwrap(), &[byte; 8]).unwrap()
    }

    #[test]
    fn without_faults_frames_arrive_in_order_at_once() {
        let (mut wire, mut port) = Wire::new(FaultRates::default(), 1);
        for b in 0..3 {
            wire.send_to_node(0, frame(b));
        }
        let pumped = wire.pump(0);
        assert_eq!(pumped.delivered_to_node, [frame(0), frame(1), frame(2)]);
        assert_eq!(port.receive().unwrap(), frame(0));
        port.transmit(&frame(9)).unwrap();
        let pumped = wire.pump(0);
        assert_eq!(pumped.sent_by_node, [frame(9)]);
        assert_eq!(pumped.to_host, [frame(9)]);
    }

    #[test]
    fn delay_and_reorder_hold_frames_for_their_exact_time() {
        let rates = FaultRates {
            delay: 1.0,
            delay_us: 3_000,
            ..FaultRates::default()
        };
        let (mut wire, _port) = Wire::new(rates, 1);
        wire.send_to_node(100, frame(1));
        assert!(wire.pump(3_099).delivered_to_node.is_empty());
        assert_eq!(wire.pump(3_100).delivered_to_node, [frame(1)]);
        let rates = FaultRates {
            reorder: 1.0,
            ..FaultRates::default()
        };
        let (mut wire, _port) = Wire::new(rates, 1);
        wire.send_to_node(0, frame(1));
        wire.send_to_node(0, frame(2));
        assert_eq!(wire.pump(0).delivered_to_node, [frame(2), frame(1)]);
        wire.send_to_node(10, frame(3));
        assert!(wire
            .pump(10 + REORDER_HOLD_US - 1)
            .delivered_to_node
            .is_empty());
        assert_eq!(
            wire.pump(10 + REORDER_HOLD_US).delivered_to_node,
            [frame(3)]
        );
        assert_eq!(wire.stats().reordered, 2);
    }

    #[test]
    fn drop_duplicate_and_corrupt_are_counted() {
        let (mut wire, _port) = Wire::new(
            FaultRates {
                drop: 1.0,
                ..FaultRates::default()
            },
            1,
        );
        wire.send_to_node(0, frame(1));
        assert!(wire.pump(0).delivered_to_node.is_empty());
        let (mut wire, _port) = Wire::new(
            FaultRates {
                duplicate: 1.0,
                corrupt: 1.0,
                ..FaultRates::default()
            },
            1,
        );
        wire.send_to_node(0, frame(0));
        let got = wire.pump(0).delivered_to_node;
        assert_eq!(got.len(), 2);
        assert_eq!(got[0], got[1]);
        let flipped: u32 = got[0].data().iter().map(|b| b.count_ones()).sum();
        assert_eq!(flipped, 1, "exactly one bit flipped");
        let stats = wire.stats();
        assert_eq!((stats.duplicated, stats.corrupted, stats.frames), (1, 1, 1));
    }

    /// The node's watchdog on this clock: armed, with one sensor frame at `t0`, it trips at
    /// the first poll after `t0 + watchdog_us` and not at the one before, to the microsecond.
    #[test]
    fn the_node_watchdog_trips_exactly_after_its_bound() {
        use neurocan_firmware::node::{Node, NodeConfig};
        use neurocan_shared::can::{Message, ModeCommand, NodeId, NodeMode, SensorState};
        let id = NodeId::new(1).unwrap();
        let clock = SimClock::default();
        let (mut wire, port) = Wire::new(FaultRates::default(), 1);
        let mut node = Node::<_, _>::new(port, clock.clone(), NodeConfig::new(id)).unwrap();
        let bound = node.config().watchdog_us();
        assert_eq!(bound, 5 * 10_000, "NodeConfig::new: 5 periods of 10 ms");
        let send = |wire: &mut Wire, now: u64, m: Message| {
            wire.send_to_node(now, m.encode(id).unwrap());
            wire.pump(now);
        };
        send(&mut wire, 0, Message::Mode(ModeCommand::Arm));
        node.poll();
        assert_eq!(node.mode(), NodeMode::Armed);
        clock.advance(1_000);
        let t0 = clock.now();
        let (sensor, _) = SensorState::from_plant_state(&[0.0, 0.0, 0.0, 0.0], 1);
        send(&mut wire, t0, Message::Sensor(sensor));
        node.poll();
        // Polls every microsecond near the bound: still armed at t0 + bound, tripped at
        // t0 + bound + 1.
        clock.advance(bound - 2);
        for _ in 0..2 {
            clock.advance(1);
            node.poll();
            assert_eq!(
                node.mode(),
                NodeMode::Armed,
                "at t0 + {} µs",
                clock.now() - t0
            );
        }
        assert_eq!(node.status().watchdog_trips, 0);
        clock.advance(1);
        node.poll();
        assert_eq!(
            node.mode(),
            NodeMode::Fault,
            "at t0 + {} µs",
            clock.now() - t0
        );
        assert_eq!(node.status().watchdog_trips, 1);
    }
}
