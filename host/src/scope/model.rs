//! The scope's state, fed one received frame at a time: what the view and the figures show.
//!
//! [`Scope::feed`] takes `(receive time in µs, frame)` for every frame on the bus (any node,
//! any message, NeuroCAN or not) and decodes it with the protocol's own decoder
//! ([`Message::decode_frame`]). The frames of the watched node build:
//!
//! - one [`Sample`] per sensor frame: α and β (unwrapped across ±π from sample to sample),
//!   α̇, β̇, the latest reference β sent to the node before it, and the actuator frame that
//!   answered it (the one with the same `Seq`, looked for among the last
//!   [`MATCH_HORIZON`] samples), so the input `u` of a sample is the torque applied over the
//!   period that follows it and its latency is answer time − sensor time;
//! - the node's state: mode (from whichever of status, heartbeat or actuator frame came
//!   last), the status and counters frames, the heartbeat, the model info of each role
//!   (active file CRC, slot, law) and the last transfer status;
//! - a [`Tally`] of what cannot be read back from the samples: frames seen, frames refused by
//!   the decoder, resent sensor frames, sensor sequence numbers skipped (frames the scope
//!   never saw), answers that matched no sensor frame, and the frames the source reported it
//!   could not keep up with.
//!
//! A deadline miss is a sensor frame answered later than [`ScopeConfig::deadline_us`] after
//! it, or not answered at all (no answer by the time [`MATCH_HORIZON`] newer sensor frames
//! have come). A mode command to the node, or a gap of more than [`RESTART_GAP_US`] between
//! sensor frames, starts a new sequence: the sequence number a new run starts at is not a
//! skip.
//!
//! Rules a caller relies on: `feed` never panics and never blocks, whatever the frame; time
//! only moves the window (samples older than [`ScopeConfig::window_us`] before the newest
//! frame are dropped, `None` keeps everything: a whole recorded run); a frame log of the
//! window ([`Scope::frames`]) fed to a fresh scope gives the same samples, which is how
//! [`Scope::switch_node`] and the replay of a snapshot work.

use std::collections::VecDeque;

use embedded_can::{Frame, Id};
use neurocan_shared::can::{
    split_id, ActuatorFlags, ControllerId, Counters, Heartbeat, Message, ModeCommand, ModelInfo,
    ModelRole, NodeId, NodeMode, RawFrame, Status, TransferStatus,
};

/// How many sensor frames back an actuator frame's `Seq` is looked for: a real-time answer
/// may arrive after the next sensor frame. A sample this many sensor frames old without an
/// answer is counted unanswered.
pub const MATCH_HORIZON: usize = 8;

/// A gap between two sensor frames longer than this (µs) starts a new sequence (a plant
/// restarted): the numbers it skipped are not counted as frames the scope missed.
pub const RESTART_GAP_US: u64 = 1_000_000;

/// The firmware node's default control period (µs), the default deadline.
pub const DEFAULT_DEADLINE_US: u64 = 10_000;

/// What a scope watches and keeps.
#[derive(Clone, Debug, PartialEq)]
pub struct ScopeConfig {
    /// The node watched.
    pub node: NodeId,
    /// An answer later than this after its sensor frame is a deadline miss (µs).
    pub deadline_us: u64,
    /// How much time the scope keeps, back from the newest frame (µs); `None`: everything.
    pub window_us: Option<u64>,
    /// The input limit to draw (|u| ≤ limit), if known: it is in the controller file, not on
    /// the bus.
    pub limit: Option<f64>,
}

impl ScopeConfig {
    /// Node `node`, the default deadline, a window of `window_us`, no limit.
    pub fn new(node: NodeId, window_us: Option<u64>) -> Self {
        Self {
            node,
            deadline_us: DEFAULT_DEADLINE_US,
            window_us,
            limit: None,
        }
    }
}

/// The actuator frame that answered a sensor frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Answer {
    /// Receive time (µs).
    pub time_us: u64,
    /// The torque, as sent.
    pub torque: f32,
    /// Its flags.
    pub flags: ActuatorFlags,
    /// The controller that ran.
    pub controller: ControllerId,
    /// The node's mode.
    pub mode: NodeMode,
}

/// One sensor frame of the node, and what answered it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Receive time (µs).
    pub time_us: u64,
    /// The frame's sequence number.
    pub seq: u8,
    /// α (rad), unwrapped; NaN when not available.
    pub alpha: f64,
    /// β (rad, zero upright), unwrapped; NaN when not available.
    pub beta: f64,
    /// α̇ (rad/s); NaN when not available.
    pub alpha_rate: f64,
    /// β̇ (rad/s); NaN when not available.
    pub beta_rate: f64,
    /// The reference β last sent to the node before this frame (NaN: none seen).
    pub reference: f64,
    /// The actuator frame with this `Seq`, if one came.
    pub answer: Option<Answer>,
    /// Whether the unanswered count has looked at this sample.
    settled: bool,
}

impl Sample {
    /// Sensor frame to answer (µs).
    pub fn latency_us(&self) -> Option<u64> {
        self.answer.map(|a| a.time_us.saturating_sub(self.time_us))
    }

    /// The input applied over the following period (NaN until answered).
    pub fn input(&self) -> f64 {
        self.answer.map_or(f64::NAN, |a| f64::from(a.torque))
    }
}

/// Counts since the scope started (or was switched to its node).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Tally {
    /// Frames fed, every node.
    pub frames: u64,
    /// Frames that are not NeuroCAN (unknown or extended id, remote frame).
    pub foreign: u64,
    /// Frames with the watched node's id that the decoder refused (length, field value).
    pub undecodable: u64,
    /// Frames of the watched node.
    pub node_frames: u64,
    /// Sensor frames of the node, resends included.
    pub sensor_frames: u64,
    /// Sensor frames sent again with the same `Seq` (lockstep retries).
    pub resent: u64,
    /// Sensor sequence numbers skipped: frames the scope never saw (or the plant never sent).
    pub seq_skipped: u64,
    /// Answers received.
    pub answered: u64,
    /// Answers later than the deadline.
    pub late: u64,
    /// Sensor frames never answered.
    pub unanswered: u64,
    /// Actuator frames whose `Seq` matched no sensor frame waiting for an answer.
    pub stale_answers: u64,
    /// Answers with the fallback flag.
    pub fallbacks: u64,
    /// Answers with the saturated flag.
    pub saturated: u64,
    /// Answers with the watchdog flag.
    pub watchdog_flags: u64,
    /// Frames the source says it could not keep up with (dropped before the scope saw them).
    pub dropped: u64,
}

impl Tally {
    /// Late plus unanswered.
    pub fn deadline_misses(&self) -> u64 {
        self.late + self.unanswered
    }
}

/// What the node last said about itself, each with its receive time (µs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NodeState {
    /// The mode, from the newest status, heartbeat or actuator frame.
    pub mode: Option<(u64, NodeMode)>,
    /// The last status frame.
    pub status: Option<(u64, Status)>,
    /// The last counters frame.
    pub counters: Option<(u64, Counters)>,
    /// The last heartbeat.
    pub heartbeat: Option<(u64, Heartbeat)>,
    /// The last model info of each role, by [`ModelRole`] code.
    pub models: [Option<(u64, ModelInfo)>; ModelRole::COUNT],
    /// The last transfer status.
    pub transfer: Option<(u64, TransferStatus)>,
    /// The last mode command a host sent the node.
    pub command: Option<(u64, ModeCommand)>,
    /// The last excitation status the node reported (`neurocan excite`).
    pub excitation: Option<(u64, neurocan_shared::can::ExcitationStatus)>,
}

impl NodeState {
    /// The model info of `role`.
    pub fn model(&self, role: ModelRole) -> Option<&ModelInfo> {
        self.models
            .get(role as usize)
            .and_then(|m| m.as_ref())
            .map(|(_, m)| m)
    }

    /// The law of the active controller file, as its model info says (`None`: factory
    /// defaults, or no model info seen).
    pub fn file_law(&self) -> Option<ControllerId> {
        self.model(ModelRole::Controller).and_then(|m| m.law)
    }
}

/// Latency figures (µs) over the answered samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Latency {
    /// Smallest.
    pub min: u64,
    /// Median (the lower middle for an even count).
    pub median: u64,
    /// 99th percentile (nearest rank).
    pub p99: u64,
    /// Largest.
    pub max: u64,
}

impl Latency {
    /// The figures of `values` (`None` if empty).
    pub fn of(values: &mut [u64]) -> Option<Self> {
        values.sort_unstable();
        let n = values.len();
        let last = *values.last()?;
        // Nearest rank: the ⌈0.99 n⌉-th value.
        let rank = (99 * n).div_ceil(100).max(1);
        Some(Self {
            min: values[0],
            median: values[(n - 1) / 2],
            p99: values[rank - 1],
            max: last,
        })
    }
}

/// The figures of the samples the scope holds (the window, or the whole run).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// Sensor frames held.
    pub samples: usize,
    /// Of them answered.
    pub answered: usize,
    /// Of them answered later than the deadline.
    pub late: usize,
    /// Of them not answered, the newest (still waiting) left out.
    pub unanswered: usize,
    /// Latency over the answered ones.
    pub latency: Option<Latency>,
    /// First to last sample (s).
    pub span_s: f64,
    /// Sensor frames per second over the span.
    pub rate_hz: f64,
    /// Largest |β| (rad).
    pub max_abs_beta: f64,
    /// Largest |u| of the answers.
    pub max_abs_input: f64,
}

impl Summary {
    /// Late plus unanswered.
    pub fn deadline_misses(&self) -> usize {
        self.late + self.unanswered
    }
}

/// One angle unwrapped across ±π from sample to sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Unwrap {
    last: Option<f64>,
    offset: f64,
}

impl Unwrap {
    fn next(&mut self, raw: f64) -> f64 {
        if !raw.is_finite() {
            return f64::NAN;
        }
        let tau = std::f64::consts::TAU;
        if let Some(prev) = self.last {
            let jump = raw - prev;
            if jump > std::f64::consts::PI {
                self.offset -= tau;
            } else if jump < -std::f64::consts::PI {
                self.offset += tau;
            }
        }
        self.last = Some(raw);
        raw + self.offset
    }
}

/// The scope: see the module doc.
#[derive(Clone, Debug)]
pub struct Scope {
    config: ScopeConfig,
    samples: VecDeque<Sample>,
    frames: VecDeque<(u64, RawFrame)>,
    node: NodeState,
    tally: Tally,
    /// Frames seen per node id (any NeuroCAN message of that node).
    nodes_seen: [u64; 16],
    first_us: Option<u64>,
    newest_us: u64,
    reference: f64,
    alpha: Unwrap,
    beta: Unwrap,
    /// The last sensor frame's `(seq, time)`, for skips and resends; `None` after a restart.
    last_seq: Option<(u8, u64)>,
}

impl Scope {
    /// An empty scope.
    pub fn new(config: ScopeConfig) -> Self {
        Self {
            config,
            samples: VecDeque::new(),
            frames: VecDeque::new(),
            node: NodeState::default(),
            tally: Tally::default(),
            nodes_seen: [0; 16],
            first_us: None,
            newest_us: 0,
            reference: f64::NAN,
            alpha: Unwrap::default(),
            beta: Unwrap::default(),
            last_seq: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ScopeConfig {
        &self.config
    }

    /// The samples held, oldest first.
    pub fn samples(&self) -> &VecDeque<Sample> {
        &self.samples
    }

    /// The frames of the window (every node), oldest first, with their receive times.
    pub fn frames(&self) -> &VecDeque<(u64, RawFrame)> {
        &self.frames
    }

    /// What the node said about itself.
    pub fn node_state(&self) -> &NodeState {
        &self.node
    }

    /// The counts.
    pub fn tally(&self) -> &Tally {
        &self.tally
    }

    /// Frames seen per node id since the start.
    pub fn nodes_seen(&self) -> &[u64; 16] {
        &self.nodes_seen
    }

    /// The first frame's receive time (µs): time zero of the figures.
    pub fn first_us(&self) -> Option<u64> {
        self.first_us
    }

    /// The newest frame's receive time (µs).
    pub fn newest_us(&self) -> u64 {
        self.newest_us
    }

    /// The source could not keep up with `count` frames (they never reached [`Scope::feed`]).
    pub fn note_dropped(&mut self, count: u64) {
        self.tally.dropped = self.tally.dropped.saturating_add(count);
    }

    /// The same scope watching `node`: the frames of the window fed again. Counts that only
    /// the dropped frames could tell (before the window) start again from the window.
    pub fn switch_node(&self, node: NodeId) -> Self {
        let mut next = Self::new(ScopeConfig {
            node,
            ..self.config.clone()
        });
        for (t, frame) in &self.frames {
            next.feed(*t, frame);
        }
        next.tally.dropped = self.tally.dropped;
        next.first_us = self.first_us;
        next
    }

    /// Feed one received frame. See the module doc.
    pub fn feed(&mut self, time_us: u64, frame: &RawFrame) {
        self.tally.frames += 1;
        self.first_us.get_or_insert(time_us);
        self.newest_us = self.newest_us.max(time_us);
        self.frames.push_back((time_us, *frame));
        self.decode(time_us, frame);
        self.trim();
    }

    fn decode(&mut self, time_us: u64, frame: &RawFrame) {
        let (from, message) = match Message::decode_frame(frame) {
            Ok(decoded) => decoded,
            Err(_) => {
                let ours = match frame.id() {
                    Id::Standard(id) if !frame.is_remote_frame() => {
                        split_id(id).is_ok_and(|(_, node)| node == self.config.node)
                    }
                    _ => false,
                };
                if ours {
                    self.tally.undecodable += 1;
                } else {
                    self.tally.foreign += 1;
                }
                return;
            }
        };
        if let Some(count) = self.nodes_seen.get_mut(usize::from(from.get())) {
            *count += 1;
        }
        if from != self.config.node {
            return;
        }
        self.tally.node_frames += 1;
        match message {
            Message::Sensor(s) => return self.sensor(time_us, &s),
            Message::Actuator(a) => {
                return self.actuator(
                    time_us,
                    a.seq,
                    Answer {
                        time_us,
                        torque: a.torque,
                        flags: a.flags,
                        controller: a.controller,
                        mode: a.mode,
                    },
                )
            }
            _ => {}
        }
        let node = &mut self.node;
        match message {
            Message::Sensor(_) | Message::Actuator(_) => {}
            Message::Reference(r) => self.reference = f64::from(r.beta),
            Message::Mode(command) => {
                node.command = Some((time_us, command));
                self.last_seq = None;
            }
            Message::Status(s) => {
                node.status = Some((time_us, s));
                node.mode = Some((time_us, s.mode));
            }
            Message::Heartbeat(h) => {
                node.heartbeat = Some((time_us, h));
                node.mode = Some((time_us, h.mode));
            }
            Message::Counters(c) => node.counters = Some((time_us, c)),
            Message::ModelInfo(m) => {
                if let Some(slot) = node.models.get_mut(m.role as usize) {
                    *slot = Some((time_us, m));
                }
            }
            Message::TransferStatus(t) => node.transfer = Some((time_us, t)),
            Message::ExcitationStatus(e) => node.excitation = Some((time_us, e)),
            // The command itself: the node's status answer says what it did.
            Message::Excitation(_) => {}
            Message::TransferControl(_) | Message::IsoTpData(_) | Message::IsoTpFlow(_) => {}
        }
    }

    fn sensor(&mut self, time_us: u64, s: &neurocan_shared::can::SensorState) {
        self.tally.sensor_frames += 1;
        if let Some((seq, last_us)) = self.last_seq {
            if time_us.saturating_sub(last_us) > RESTART_GAP_US {
                self.last_seq = None;
            } else if seq == s.seq {
                self.tally.resent += 1;
                return;
            } else {
                let skipped = s.seq.wrapping_sub(seq).wrapping_sub(1);
                self.tally.seq_skipped += u64::from(skipped);
            }
        }
        self.last_seq = Some((s.seq, time_us));
        self.samples.push_back(Sample {
            time_us,
            seq: s.seq,
            alpha: self.alpha.next(f64::from(s.alpha)),
            beta: self.beta.next(f64::from(s.beta)),
            alpha_rate: f64::from(s.alpha_rate),
            beta_rate: f64::from(s.beta_rate),
            reference: self.reference,
            answer: None,
            settled: false,
        });
        // The sample that just left the matching horizon is settled.
        if let Some(index) = self.samples.len().checked_sub(MATCH_HORIZON + 1) {
            if let Some(old) = self.samples.get_mut(index) {
                Self::settle(&mut self.tally, old);
            }
        }
    }

    fn settle(tally: &mut Tally, sample: &mut Sample) {
        if !sample.settled {
            sample.settled = true;
            if sample.answer.is_none() {
                tally.unanswered += 1;
            }
        }
    }

    fn actuator(&mut self, time_us: u64, seq: u8, answer: Answer) {
        self.node.mode = Some((time_us, answer.mode));
        let deadline = self.config.deadline_us;
        let waiting = self
            .samples
            .iter_mut()
            .rev()
            .take(MATCH_HORIZON + 1)
            .find(|s| s.seq == seq && !s.settled);
        let Some(sample) = waiting else {
            self.tally.stale_answers += 1;
            return;
        };
        if sample.answer.is_some() {
            // A second answer to a resent sensor frame: the first one counts.
            self.tally.stale_answers += 1;
            return;
        }
        sample.answer = Some(answer);
        let t = &mut self.tally;
        t.answered += 1;
        if time_us.saturating_sub(sample.time_us) > deadline {
            t.late += 1;
        }
        t.fallbacks += u64::from(answer.flags.fallback);
        t.saturated += u64::from(answer.flags.saturated);
        t.watchdog_flags += u64::from(answer.flags.watchdog);
    }

    fn trim(&mut self) {
        let Some(window) = self.config.window_us else {
            return;
        };
        let oldest = self.newest_us.saturating_sub(window);
        while self.frames.front().is_some_and(|(t, _)| *t < oldest) {
            self.frames.pop_front();
        }
        while self.samples.front().is_some_and(|s| s.time_us < oldest) {
            if let Some(mut gone) = self.samples.pop_front() {
                Self::settle(&mut self.tally, &mut gone);
            }
        }
    }

    /// The figures of the samples held.
    pub fn summary(&self) -> Summary {
        let n = self.samples.len();
        let mut latencies: Vec<u64> = self.samples.iter().filter_map(Sample::latency_us).collect();
        let answered = latencies.len();
        let late = latencies
            .iter()
            .filter(|l| **l > self.config.deadline_us)
            .count();
        let unanswered = self
            .samples
            .iter()
            .take(n.saturating_sub(1))
            .filter(|s| s.answer.is_none())
            .count();
        let span_s = match (self.samples.front(), self.samples.back()) {
            (Some(a), Some(b)) => b.time_us.saturating_sub(a.time_us) as f64 * 1e-6,
            _ => 0.0,
        };
        let rate_hz = if span_s > 0.0 {
            (n - 1) as f64 / span_s
        } else {
            0.0
        };
        let max_abs = |v: &mut dyn Iterator<Item = f64>| {
            v.filter(|x| x.is_finite())
                .fold(0.0f64, |m, x| m.max(x.abs()))
        };
        Summary {
            samples: n,
            answered,
            late,
            unanswered,
            latency: Latency::of(&mut latencies),
            span_s,
            rate_hz,
            max_abs_beta: max_abs(&mut self.samples.iter().map(|s| s.beta)),
            max_abs_input: max_abs(&mut self.samples.iter().map(Sample::input)),
        }
    }

    /// The newest answer's controller, if the node is running.
    pub fn running_law(&self) -> Option<ControllerId> {
        let answer = self.samples.iter().rev().find_map(|s| s.answer)?;
        (answer.mode == NodeMode::Running).then_some(answer.controller)
    }
}

#[cfg(test)]
mod tests;
