//! An in-process CAN bus with fault injection, for testing the node and the host tools
//! together in `cargo test`.
//!
//! [`Bus::endpoint`] hands out endpoints; a frame one endpoint transmits reaches every other
//! endpoint (not itself), in order, like SocketCAN on one interface. Each endpoint implements
//! `embedded_can::nb::Can` (what the firmware node runs on) and [`CanLink`] (what the host
//! tools run on). [`FaultRule`]s drop, duplicate, corrupt, reorder or delay matching frames;
//! [`Bus::bus_off`] takes an endpoint off the bus for a while (its transmits fail and it is
//! told so once through its receive path). [`Bus::log`] is what a monitor on the bus saw:
//! every frame as delivered, with its time, for `candump -L` output and for figures.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use embedded_can::{ErrorKind, Frame};
use neurocan_firmware::node::{BusState, CanFault};
use neurocan_shared::can::{split_id, MessageKind, RawFrame};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{CanLink, LinkError};

/// What a fault rule does to a matching frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultAction {
    /// The frame never reaches anyone.
    Drop,
    /// The frame arrives twice.
    Duplicate,
    /// `byte` of the data is XORed with `mask` (an error the CAN CRC missed, or a faulty
    /// sender).
    Corrupt {
        /// Byte index (ignored past the data).
        byte: usize,
        /// Bits to flip.
        mask: u8,
    },
    /// The frame is held back and delivered after the next frame.
    Reorder,
    /// The frame arrives this much later.
    Delay(Duration),
}

/// A fault applied to frames of one kind (or all), from one endpoint (or all).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultRule {
    /// Only frames of this kind (None: all).
    pub kind: Option<MessageKind>,
    /// Only frames from this endpoint (None: all).
    pub from: Option<usize>,
    /// Matching frames let through before the rule starts.
    pub skip: u32,
    /// Matching frames the rule affects after that (then it is spent).
    pub count: u32,
    /// Chance that an eligible frame is affected (1.0: every one).
    pub probability: f64,
    /// What happens.
    pub action: FaultAction,
}

impl FaultRule {
    /// `action` on every frame of `kind`.
    pub fn every(kind: MessageKind, action: FaultAction) -> Self {
        Self {
            kind: Some(kind),
            from: None,
            skip: 0,
            count: u32::MAX,
            probability: 1.0,
            action,
        }
    }

    /// `action` on the `nth` (0-based) frame of `kind` only.
    pub fn nth(kind: MessageKind, nth: u32, action: FaultAction) -> Self {
        Self {
            skip: nth,
            count: 1,
            ..Self::every(kind, action)
        }
    }
}

/// What the bus did, per fault.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames transmitted by endpoints.
    pub transmitted: u64,
    /// Frames dropped by a fault rule.
    pub dropped: u64,
    /// Extra copies delivered.
    pub duplicated: u64,
    /// Frames corrupted.
    pub corrupted: u64,
    /// Frames held back for reordering.
    pub reordered: u64,
    /// Frames delayed.
    pub delayed: u64,
    /// Transmits refused because the endpoint was bus-off.
    pub refused_bus_off: u64,
}

/// The error an endpoint reports through `embedded_can`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BusError {
    /// The generic kind.
    pub kind: ErrorKind,
    /// The controller state it reports.
    pub state: Option<BusState>,
}

impl embedded_can::Error for BusError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

impl CanFault for BusError {
    fn bus_state(&self) -> Option<BusState> {
        self.state
    }
}

struct Pending {
    at: Instant,
    frame: RawFrame,
}

struct Rule {
    rule: FaultRule,
    seen: u32,
    applied: u32,
}

struct Inner {
    queues: Vec<VecDeque<Pending>>,
    rules: Vec<Rule>,
    stats: BusStats,
    log: Vec<(Duration, RawFrame)>,
    start: Instant,
    bus_off_until: Vec<Option<Instant>>,
    notices: Vec<VecDeque<BusState>>,
    held: Option<(usize, RawFrame)>,
    rng: ChaCha8Rng,
}

/// The bus. Cloning gives another handle to the same bus.
#[derive(Clone)]
pub struct Bus {
    shared: Arc<(Mutex<Inner>, Condvar)>,
}

impl Default for Bus {
    fn default() -> Self {
        Self::new(0)
    }
}

impl Bus {
    /// An empty bus; `seed` drives the random faults.
    pub fn new(seed: u64) -> Self {
        Self {
            shared: Arc::new((
                Mutex::new(Inner {
                    queues: Vec::new(),
                    rules: Vec::new(),
                    stats: BusStats::default(),
                    log: Vec::new(),
                    start: Instant::now(),
                    bus_off_until: Vec::new(),
                    notices: Vec::new(),
                    held: None,
                    rng: ChaCha8Rng::seed_from_u64(seed),
                }),
                Condvar::new(),
            )),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panicking test thread poisons the lock; the bus state is still consistent.
        self.shared.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A new endpoint on the bus.
    pub fn endpoint(&self) -> Endpoint {
        let mut inner = self.lock();
        inner.queues.push(VecDeque::new());
        inner.bus_off_until.push(None);
        inner.notices.push(VecDeque::new());
        Endpoint {
            bus: self.clone(),
            index: inner.queues.len() - 1,
        }
    }

    /// Add a fault rule.
    pub fn inject(&self, rule: FaultRule) {
        self.lock().rules.push(Rule {
            rule,
            seen: 0,
            applied: 0,
        });
    }

    /// Remove every fault rule.
    pub fn clear_faults(&self) {
        self.lock().rules.clear();
    }

    /// Take `endpoint` off the bus for `duration`: its transmits fail, and its next receive
    /// reports bus-off once (and error-active once it is back).
    pub fn bus_off(&self, endpoint: usize, duration: Duration) {
        let mut inner = self.lock();
        if let Some(slot) = inner.bus_off_until.get_mut(endpoint) {
            *slot = Some(Instant::now() + duration);
        }
        if let Some(notices) = inner.notices.get_mut(endpoint) {
            notices.push_back(BusState::BusOff);
        }
    }

    /// Tell `endpoint` its controller went error-passive.
    pub fn error_passive(&self, endpoint: usize) {
        if let Some(notices) = self.lock().notices.get_mut(endpoint) {
            notices.push_back(BusState::ErrorPassive);
        }
    }

    /// What the bus did so far.
    pub fn stats(&self) -> BusStats {
        self.lock().stats
    }

    /// Every frame delivered so far, with its time since the bus was made.
    pub fn log(&self) -> Vec<(Duration, RawFrame)> {
        self.lock().log.clone()
    }

    fn deliver(inner: &mut Inner, from: usize, frame: RawFrame, at: Instant) {
        let time = at.saturating_duration_since(inner.start);
        inner.log.push((time, frame));
        for (index, queue) in inner.queues.iter_mut().enumerate() {
            if index != from {
                queue.push_back(Pending { at, frame });
            }
        }
    }

    fn transmit(&self, from: usize, frame: &RawFrame) -> Result<(), BusError> {
        let mut inner = self.lock();
        let now = Instant::now();
        if let Some(Some(until)) = inner.bus_off_until.get(from).copied() {
            if now < until {
                inner.stats.refused_bus_off += 1;
                return Err(BusError {
                    kind: ErrorKind::Other,
                    state: Some(BusState::BusOff),
                });
            }
            inner.bus_off_until[from] = None;
            inner.notices[from].push_back(BusState::ErrorActive);
        }
        inner.stats.transmitted += 1;
        let kind = match frame.id() {
            embedded_can::Id::Standard(id) => split_id(id).ok().map(|(k, _)| k),
            embedded_can::Id::Extended(_) => None,
        };
        let mut frame = *frame;
        let mut copies = 1;
        let mut at = now;
        let mut hold = false;
        let Inner {
            rules, rng, stats, ..
        } = &mut *inner;
        for r in rules.iter_mut() {
            let rule = r.rule;
            if rule.kind.is_some() && rule.kind != kind || rule.from.is_some_and(|f| f != from) {
                continue;
            }
            r.seen += 1;
            if r.seen <= rule.skip || r.applied >= rule.count {
                continue;
            }
            if rule.probability < 1.0 && rng.random::<f64>() >= rule.probability {
                continue;
            }
            r.applied += 1;
            match rule.action {
                FaultAction::Drop => {
                    stats.dropped += 1;
                    copies = 0;
                }
                FaultAction::Duplicate => {
                    stats.duplicated += 1;
                    copies += 1;
                }
                FaultAction::Corrupt { byte, mask } => {
                    stats.corrupted += 1;
                    if let Some(b) = frame.data_mut().get_mut(byte) {
                        *b ^= mask;
                    }
                }
                FaultAction::Reorder => {
                    stats.reordered += 1;
                    hold = true;
                }
                FaultAction::Delay(d) => {
                    stats.delayed += 1;
                    at = now + d;
                }
            }
        }
        if copies == 0 {
            return Ok(());
        }
        let released = inner.held.take();
        if hold {
            inner.held = Some((from, frame));
            copies -= 1;
        }
        for _ in 0..copies {
            Self::deliver(&mut inner, from, frame, at);
        }
        if let Some((held_from, held)) = released {
            Self::deliver(&mut inner, held_from, held, now);
        }
        drop(inner);
        self.shared.1.notify_all();
        Ok(())
    }

    fn try_receive(inner: &mut Inner, index: usize) -> Option<Result<RawFrame, BusError>> {
        if let Some(state) = inner.notices.get_mut(index).and_then(VecDeque::pop_front) {
            return Some(Err(BusError {
                kind: ErrorKind::Other,
                state: Some(state),
            }));
        }
        let now = Instant::now();
        let queue = inner.queues.get_mut(index)?;
        let position = queue.iter().position(|p| p.at <= now)?;
        queue.remove(position).map(|p| Ok(p.frame))
    }
}

/// One node's connection to a [`Bus`].
pub struct Endpoint {
    bus: Bus,
    index: usize,
}

impl Endpoint {
    /// This endpoint's index (for fault rules and [`Bus::bus_off`]).
    pub fn index(&self) -> usize {
        self.index
    }

    /// The bus.
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Block until a frame is ready for this endpoint or `timeout` passes.
    pub fn wait(&self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        let mut inner = self.bus.lock();
        loop {
            let now = Instant::now();
            let ready = inner.notices.get(self.index).is_some_and(|n| !n.is_empty())
                || inner
                    .queues
                    .get(self.index)
                    .is_some_and(|q| q.iter().any(|p| p.at <= now));
            if ready || now >= deadline {
                return;
            }
            // Delayed frames become ready without a notification: wake up at least every ms.
            let step = (deadline - now).min(Duration::from_millis(1));
            inner = match self.bus.shared.1.wait_timeout(inner, step) {
                Ok((guard, _)) => guard,
                Err(e) => e.into_inner().0,
            };
        }
    }
}

impl embedded_can::nb::Can for Endpoint {
    type Frame = RawFrame;
    type Error = BusError;

    fn transmit(&mut self, frame: &RawFrame) -> nb::Result<Option<RawFrame>, BusError> {
        self.bus
            .transmit(self.index, frame)
            .map_err(nb::Error::Other)?;
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<RawFrame, BusError> {
        let mut inner = self.bus.lock();
        match Bus::try_receive(&mut inner, self.index) {
            Some(Ok(frame)) => Ok(frame),
            Some(Err(e)) => Err(nb::Error::Other(e)),
            None => Err(nb::Error::WouldBlock),
        }
    }
}

impl CanLink for Endpoint {
    fn send(&mut self, frame: &RawFrame) -> Result<(), LinkError> {
        self.bus
            .transmit(self.index, frame)
            .map_err(|e| LinkError::Bus(format!("{:?} ({:?})", e.kind, e.state)))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RawFrame>, LinkError> {
        let deadline = Instant::now() + timeout;
        loop {
            {
                let mut inner = self.bus.lock();
                match Bus::try_receive(&mut inner, self.index) {
                    Some(Ok(frame)) => return Ok(Some(frame)),
                    // The host tools do not track their own controller state.
                    Some(Err(_)) => continue,
                    None => {}
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            self.wait(deadline - now);
        }
    }
}
