//! The host tools over any [`CanLink`]: model upload with ISO-TP, commit, abort, mode,
//! status, and the plant as a bus node.
//!
//! Every tool waits for the node's answer with a timeout and turns a refusal into a
//! [`ToolError`] that names the node, the step and the node's error code, so the command line
//! can show exactly why an upload was rejected.

use std::time::{Duration, Instant};

use embedded_can::Frame;
use neurocan_firmware::twin::{reference_through_frame, ReferenceSignal};
use neurocan_shared::can::isotp::{self, IsoTpError, Sender};
use neurocan_shared::can::{
    ActuatorCommand, Counters, EncodeError, ExcitationCommand, ExcitationState, ExcitationStatus,
    FaultFlags, Heartbeat, IsoTpBytes, Message, ModeCommand, ModelInfo, ModelRole, NodeId,
    NodeMode, RawFrame, ReferenceSetpoint, SensorState, Status, TransferControl, TransferOp,
    TransferResult, TransferStatus,
};
use neurocan_shared::plant::{Dynamics, Integrator};

use super::{CanLink, LinkError};

/// How long a tool waits for the node's answer to a command.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(1);

/// Why a tool failed.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The node did not answer in time.
    #[error("{node}: no answer to {what} within {timeout:?}")]
    Timeout {
        /// The node.
        node: NodeId,
        /// What was waited for.
        what: &'static str,
        /// How long.
        timeout: Duration,
    },
    /// The node refused a transfer step.
    #[error("{node}: {op:?} refused: {result} (detail {detail}, {received} bytes received)")]
    Refused {
        /// The node.
        node: NodeId,
        /// The step.
        op: TransferOp,
        /// The node's code.
        result: TransferResult,
        /// The node's detail byte.
        detail: u8,
        /// Bytes the node had received.
        received: u16,
    },
    /// The ISO-TP transfer failed on the host side.
    #[error("{node}: ISO-TP: {0}", node = .1)]
    IsoTp(IsoTpError, NodeId),
    /// A message could not be encoded.
    #[error("cannot encode: {0}")]
    Encode(EncodeError),
    /// The file does not fit one transfer.
    #[error("model file of {len} bytes exceeds the transfer limit of {limit}")]
    TooLong {
        /// Its length.
        len: usize,
        /// The limit.
        limit: usize,
    },
    /// The node did not take the mode command.
    #[error("{node}: mode command {command:?} not taken: mode {mode}, faults {faults:#04x}")]
    ModeRefused {
        /// The node.
        node: NodeId,
        /// The command.
        command: ModeCommand,
        /// The mode it stayed in.
        mode: &'static str,
        /// Its fault flags.
        faults: u8,
    },
    /// The node did not start the excitation.
    #[error("{node}: excitation not started: {} ({})", .state.name(), .state.describe())]
    ExcitationRefused {
        /// The node.
        node: NodeId,
        /// The state it answered with.
        state: ExcitationState,
    },
}

/// Send `message` to or as `node`.
pub fn send(link: &mut impl CanLink, node: NodeId, message: Message) -> Result<(), ToolError> {
    let frame: RawFrame = message.encode(node).map_err(ToolError::Encode)?;
    link.send(&frame)?;
    Ok(())
}

/// Read frames of `node` until `pick` returns something or `timeout` passes.
pub fn wait_for<T>(
    link: &mut impl CanLink,
    node: NodeId,
    timeout: Duration,
    mut pick: impl FnMut(Message) -> Option<T>,
) -> Result<Option<T>, ToolError> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        let Some(frame) = link.recv(left)? else {
            return Ok(None);
        };
        if let Ok((from, message)) = Message::decode_frame(&frame) {
            if from == node {
                if let Some(found) = pick(message) {
                    return Ok(Some(found));
                }
            }
        }
    }
}

fn transfer_reply(
    link: &mut impl CanLink,
    node: NodeId,
    op: TransferOp,
    what: &'static str,
) -> Result<TransferStatus, ToolError> {
    let status = wait_for(link, node, REPLY_TIMEOUT, |m| match m {
        Message::TransferStatus(s) if s.op == op => Some(s),
        _ => None,
    })?
    .ok_or(ToolError::Timeout {
        node,
        what,
        timeout: REPLY_TIMEOUT,
    })?;
    refused(node, status)?;
    Ok(status)
}

fn refused(node: NodeId, s: TransferStatus) -> Result<(), ToolError> {
    if s.result == TransferResult::Ok {
        Ok(())
    } else {
        Err(ToolError::Refused {
            node,
            op: s.op,
            result: s.result,
            detail: s.detail,
            received: s.received,
        })
    }
}

/// What an upload took.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UploadReport {
    /// File bytes.
    pub bytes: usize,
    /// ISO-TP data frames sent (first and consecutive, or one single frame).
    pub data_frames: usize,
    /// Flow control frames received.
    pub flow_frames: usize,
    /// Control frames (begin) sent and status frames received.
    pub control_frames: usize,
    /// Wall time from begin to the node's verdict.
    pub elapsed: Duration,
    /// The file's CRC (its identity).
    pub file_crc: u32,
}

/// Announce `file` as the net of `role` (the begin command: role, length, the file's CRC)
/// and wait for the node to accept it. Returns the file's CRC. The ISO-TP message that must
/// follow is the file itself, byte for byte: [`upload`] sends it, or another ISO-TP stack
/// does (`neurocan upload --payload-hex` and the kernel's `isotpsend`).
pub fn begin(
    link: &mut impl CanLink,
    node: NodeId,
    role: ModelRole,
    file: &[u8],
) -> Result<u32, ToolError> {
    let limit = usize::from(u16::MAX);
    if file.len() > limit {
        return Err(ToolError::TooLong {
            len: file.len(),
            limit,
        });
    }
    let file_crc = file
        .len()
        .checked_sub(4)
        .and_then(|at| file.get(at..))
        .map_or(0, |c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]));
    send(
        link,
        node,
        Message::TransferControl(TransferControl::Begin {
            role,
            length: file.len() as u16,
            file_crc,
        }),
    )?;
    transfer_reply(link, node, TransferOp::Begin, "transfer begin")?;
    Ok(file_crc)
}

/// The ISO-TP payload of an upload of `file` (the file's bytes; the begin command carries
/// the rest) as can-utils' `isotpsend` reads it on stdin: two hex digits per byte,
/// separated by spaces, 16 bytes a line.
pub fn payload_hex(file: &[u8]) -> String {
    let mut text = String::with_capacity(file.len() * 3 + file.len() / 16 + 1);
    for (k, byte) in file.iter().enumerate() {
        use std::fmt::Write as _;
        let sep = if k % 16 == 15 || k + 1 == file.len() {
            '\n'
        } else {
            ' '
        };
        let _ = write!(text, "{byte:02X}{sep}");
    }
    text
}

/// Upload `file` as the net of `role` into the node's inactive slot. `progress` gets
/// (bytes sent, total) after every frame. Returns when the node has checked the file.
pub fn upload(
    link: &mut impl CanLink,
    node: NodeId,
    role: ModelRole,
    file: &[u8],
    mut progress: impl FnMut(usize, usize),
) -> Result<UploadReport, ToolError> {
    let start = Instant::now();
    let file_crc = begin(link, node, role, file)?;
    let config = isotp::Config {
        timeout_us: REPLY_TIMEOUT.as_micros() as u64,
        ..isotp::Config::default()
    };
    let now_us = |start: Instant| start.elapsed().as_micros() as u64;
    let (mut sender, first) =
        Sender::new(file, config, now_us(start)).map_err(|e| ToolError::IsoTp(e, node))?;
    let isotp_frame = |data| Message::IsoTpData(IsoTpBytes { len: 8, data });
    send(link, node, isotp_frame(first))?;
    let mut data_frames = 1;
    let mut flow_frames = 0;
    progress(sender.sent(), file.len());
    while !sender.is_done() {
        match sender.poll(now_us(start)) {
            Ok(Some(frame)) => {
                send(link, node, isotp_frame(frame))?;
                data_frames += 1;
                progress(sender.sent(), file.len());
                continue;
            }
            Ok(None) => {}
            Err(e) => return Err(ToolError::IsoTp(e, node)),
        }
        let Some(frame) = link.recv(Duration::from_millis(2))? else {
            continue;
        };
        match Message::decode_frame(&frame) {
            Ok((from, Message::IsoTpFlow(bytes))) if from == node => {
                flow_frames += 1;
                if let Err(e) = sender.on_frame(bytes.as_slice(), now_us(start)) {
                    // The node says why (e.g. too long) in its transfer status.
                    if let Ok(Some(s)) = wait_for(link, node, REPLY_TIMEOUT, |m| match m {
                        Message::TransferStatus(s) if s.op == TransferOp::Data => Some(s),
                        _ => None,
                    }) {
                        refused(node, s)?;
                    }
                    return Err(ToolError::IsoTp(e, node));
                }
            }
            Ok((from, Message::TransferStatus(s))) if from == node && s.op == TransferOp::Data => {
                refused(node, s)?;
            }
            _ => {}
        }
    }
    transfer_reply(link, node, TransferOp::Data, "end of transfer")?;
    Ok(UploadReport {
        bytes: file.len(),
        data_frames,
        flow_frames,
        control_frames: 3,
        elapsed: start.elapsed(),
        file_crc,
    })
}

/// Make every staged net active. Returns the node's answer.
pub fn commit(link: &mut impl CanLink, node: NodeId) -> Result<TransferStatus, ToolError> {
    send(
        link,
        node,
        Message::TransferControl(TransferControl::Commit),
    )?;
    transfer_reply(link, node, TransferOp::Commit, "commit")
}

/// Drop the transfer in progress and every staged net.
pub fn abort(link: &mut impl CanLink, node: NodeId) -> Result<TransferStatus, ToolError> {
    send(link, node, Message::TransferControl(TransferControl::Abort))?;
    transfer_reply(link, node, TransferOp::Abort, "abort")
}

/// Send a mode command and wait for a status frame showing it taken. Status frames sent
/// before the command may still be queued, so the first one that shows the new mode counts;
/// if none does within [`REPLY_TIMEOUT`], the last one seen says why.
pub fn mode(
    link: &mut impl CanLink,
    node: NodeId,
    command: ModeCommand,
) -> Result<Status, ToolError> {
    send(link, node, Message::Mode(command))?;
    let taken = |status: &Status| match command {
        ModeCommand::Idle => status.mode == NodeMode::Idle,
        ModeCommand::Arm => status.mode == NodeMode::Armed,
        ModeCommand::Run(c) => status.mode == NodeMode::Running && status.controller == c,
        ModeCommand::Stop => status.mode == NodeMode::Stopped,
    };
    let mut last = None;
    let found = wait_for(link, node, REPLY_TIMEOUT, |m| match m {
        Message::Status(s) => {
            last = Some(s);
            taken(&s).then_some(s)
        }
        _ => None,
    })?;
    if let Some(status) = found {
        return Ok(status);
    }
    match last {
        Some(status) => Err(ToolError::ModeRefused {
            node,
            command,
            mode: status.mode.name(),
            faults: status.faults.0,
        }),
        None => Err(ToolError::Timeout {
            node,
            what: "mode command",
            timeout: REPLY_TIMEOUT,
        }),
    }
}

/// Send an excitation command and wait for the node's answer: for a start, the status
/// showing it running from sample 0 with its kind and seed (or the refusal,
/// [`ToolError::ExcitationRefused`]); for a stop, the first status not running. Status
/// frames of the telemetry sent before the command may still be queued, so only one that
/// shows the command taken counts.
pub fn excite(
    link: &mut impl CanLink,
    node: NodeId,
    command: ExcitationCommand,
) -> Result<ExcitationStatus, ToolError> {
    send(link, node, Message::Excitation(command))?;
    let taken = |s: &ExcitationStatus| match command {
        ExcitationCommand::Start(spec) => {
            s.state == ExcitationState::Refused
                || (s.state == ExcitationState::Running
                    && s.samples == 0
                    && s.seed == spec.seed
                    && s.kind == Some(spec.signal.kind()))
        }
        ExcitationCommand::Stop => s.state != ExcitationState::Running,
    };
    let status = wait_for(link, node, REPLY_TIMEOUT, |m| match m {
        Message::ExcitationStatus(s) if taken(&s) => Some(s),
        _ => None,
    })?
    .ok_or(ToolError::Timeout {
        node,
        what: "excitation status",
        timeout: REPLY_TIMEOUT,
    })?;
    if status.state == ExcitationState::Refused {
        return Err(ToolError::ExcitationRefused {
            node,
            state: status.state,
        });
    }
    Ok(status)
}

/// Everything the node's telemetry says.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NodeReport {
    /// Status.
    pub status: Option<Status>,
    /// Counters.
    pub counters: Option<Counters>,
    /// Model info per role.
    pub models: [Option<ModelInfo>; ModelRole::COUNT],
    /// Heartbeat.
    pub heartbeat: Option<Heartbeat>,
}

impl NodeReport {
    fn complete(&self) -> bool {
        self.status.is_some() && self.counters.is_some() && self.models.iter().all(Option::is_some)
    }

    /// The fault flags by name.
    pub fn fault_names(&self) -> Vec<&'static str> {
        let faults = self.status.map_or(0, |s| s.faults.0);
        [
            (FaultFlags::WATCHDOG, "watchdog"),
            (FaultFlags::BUS_OFF, "bus-off"),
            (FaultFlags::ERROR_PASSIVE, "error-passive"),
            (FaultFlags::NON_FINITE, "non-finite input"),
            (FaultFlags::CONTROLLER_UNAVAILABLE, "controller unavailable"),
            (FaultFlags::OVERRUN, "overrun"),
            (FaultFlags::TX_FAILED, "transmit failed"),
        ]
        .into_iter()
        .filter(|(bit, _)| faults & bit != 0)
        .map(|(_, name)| name)
        .collect()
    }
}

/// Listen to the node's telemetry until status, counters and both model infos arrived.
pub fn status(
    link: &mut impl CanLink,
    node: NodeId,
    timeout: Duration,
) -> Result<NodeReport, ToolError> {
    let mut report = NodeReport::default();
    let done = wait_for(link, node, timeout, |m| {
        match m {
            Message::Status(s) => report.status = Some(s),
            Message::Counters(c) => report.counters = Some(c),
            Message::ModelInfo(i) => {
                if let Some(slot) = report.models.get_mut(i.role as usize) {
                    *slot = Some(i);
                }
            }
            Message::Heartbeat(h) => report.heartbeat = Some(h),
            _ => {}
        }
        report.complete().then_some(())
    })?;
    if done.is_none() {
        return Err(ToolError::Timeout {
            node,
            what: "telemetry",
            timeout,
        });
    }
    Ok(report)
}

/// How the plant node runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantOptions {
    /// Control periods to run.
    pub steps: u32,
    /// Lockstep: simulated time advances when the actuator frame arrives. Otherwise real
    /// time: one sensor frame per period, the latest torque held.
    pub lockstep: bool,
    /// Initial state `[α, β, α̇, β̇]`.
    pub initial: [f64; 4],
    /// The reference: sent once before the run when it is constant, before every sensor
    /// frame when it varies (`None`: none sent, the node keeps its own).
    pub reference: Option<ReferenceSignal>,
    /// Lockstep: how long to wait for the actuator frame before resending the sensor frame.
    /// Keep it below the node's watchdog bound, or a lost frame trips the watchdog.
    pub reply_timeout: Duration,
    /// Lockstep: resends of one sensor frame before the run fails.
    pub retries: u32,
    /// Samples of sensor delay: the frame of step `k` carries the state of step `k − delay`
    /// (the first state until there is one), as the twin loop's delay does.
    pub delay: u8,
}

impl Default for PlantOptions {
    fn default() -> Self {
        Self {
            steps: 300,
            lockstep: true,
            initial: [0.0, 0.1, 0.0, 0.0],
            reference: None,
            reply_timeout: Duration::from_millis(20),
            retries: 20,
            delay: 0,
        }
    }
}

impl PlantOptions {
    /// Lockstep options that run `scenario` (its initial state, reference and length).
    pub fn for_scenario(scenario: &neurocan_firmware::twin::Scenario) -> Self {
        Self {
            steps: scenario.steps,
            initial: scenario.initial,
            reference: Some(scenario.reference),
            delay: scenario.delay,
            ..Self::default()
        }
    }
}

/// One run of the plant node.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlantRun {
    /// Plant state at the start of each period.
    pub states: Vec<[f64; 4]>,
    /// Torque applied over each period.
    pub torques: Vec<f32>,
    /// Actuator frames received per period (flags and mode included).
    pub commands: Vec<ActuatorCommand>,
    /// Sensor frames resent because no answer came in time (lockstep), or periods without
    /// a fresh answer (real time).
    pub lost: u32,
    /// Actuator frames ignored because they answered another sensor frame.
    pub stale: u32,
    /// Sensor values sent as "not available" because they left the signal's range.
    pub out_of_range: u32,
    /// Real time: sensor frame sent to actuator frame received, per answered period.
    pub latencies: Vec<Duration>,
    /// Wall time of the run.
    pub elapsed: Duration,
}

/// Closed-loop figures of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopMetrics {
    /// Periods.
    pub steps: usize,
    /// Largest |β| (rad).
    pub max_abs_beta: f64,
    /// |β| at the end (rad).
    pub final_abs_beta: f64,
    /// RMS of β (rad).
    pub rms_beta: f64,
    /// RMS of the torque (N·m).
    pub rms_torque: f64,
}

impl PlantRun {
    /// The run's closed-loop figures.
    pub fn metrics(&self) -> LoopMetrics {
        let n = self.states.len().max(1) as f64;
        let betas = self.states.iter().map(|s| s[1]);
        LoopMetrics {
            steps: self.states.len(),
            max_abs_beta: betas.clone().fold(0.0, |m, b| m.max(b.abs())),
            final_abs_beta: self.states.last().map_or(0.0, |s| s[1].abs()),
            rms_beta: (betas.map(|b| b * b).sum::<f64>() / n).sqrt(),
            rms_torque: (self
                .torques
                .iter()
                .map(|t| f64::from(*t).powi(2))
                .sum::<f64>()
                / n)
                .sqrt(),
        }
    }

    /// Control periods per wall-clock second.
    pub fn steps_per_second(&self) -> f64 {
        self.states.len() as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

/// The reference frame for `signal` at time `t`.
fn reference_message(signal: &ReferenceSignal, t: f64) -> Result<ReferenceSetpoint, ToolError> {
    let r = signal.at(t);
    // The same check the twin loop makes: the values must fit the frame.
    reference_through_frame(&r).ok_or(ToolError::Encode(EncodeError::OutOfRange {
        signal: "Reference",
    }))?;
    Ok(ReferenceSetpoint {
        beta: r.beta as f32,
        beta_rate: r.beta_rate as f32,
        beta_accel: r.beta_accel as f32,
    })
}

/// Run the plant as a bus node for `node`: publish the sensor state (the frame of
/// `SensorState::from_plant_state`, as the twin loop sends it), apply the torque.
/// `on_step` sees every period (for a live display).
pub fn run_plant<D: Dynamics<4>>(
    link: &mut impl CanLink,
    node: NodeId,
    plant: &D,
    integrator: &Integrator,
    options: &PlantOptions,
    mut on_step: impl FnMut(u32, &[f64; 4], f32),
) -> Result<PlantRun, ToolError> {
    let start = Instant::now();
    let mut run = PlantRun::default();
    let period_s = integrator.sample_period();
    if let Some(r) = options.reference.filter(|r| !r.varies()) {
        send(link, node, Message::Reference(reference_message(&r, 0.0)?))?;
    }
    let period = Duration::from_secs_f64(period_s);
    let mut state = options.initial;
    let mut held = ActuatorCommand::default();
    let mut next_tick = Instant::now();
    for step in 0..options.steps {
        let seq = step as u8;
        if let Some(r) = options.reference.filter(ReferenceSignal::varies) {
            let t = f64::from(step) * period_s;
            send(link, node, Message::Reference(reference_message(&r, t)?))?;
        }
        let seen = match usize::from(options.delay) {
            0 => state,
            delay => run
                .states
                .len()
                .checked_sub(delay)
                .and_then(|k| run.states.get(k))
                .or(run.states.first())
                .copied()
                .unwrap_or(state),
        };
        let (sensor, clipped) = SensorState::from_plant_state(&seen, seq);
        run.out_of_range += u32::from(clipped);
        let answer = if options.lockstep {
            let mut answer = None;
            for _ in 0..=options.retries {
                send(link, node, Message::Sensor(sensor))?;
                let mut stale = 0;
                answer = wait_for(link, node, options.reply_timeout, |m| match m {
                    Message::Actuator(a) if a.seq == seq => Some(a),
                    Message::Actuator(_) => {
                        stale += 1;
                        None
                    }
                    _ => None,
                })?;
                run.stale += stale;
                if answer.is_some() {
                    break;
                }
                run.lost += 1;
            }
            answer.ok_or(ToolError::Timeout {
                node,
                what: "actuator frame (lockstep)",
                timeout: options.reply_timeout * (options.retries + 1),
            })?
        } else {
            let sent_at = Instant::now();
            send(link, node, Message::Sensor(sensor))?;
            next_tick += period;
            let mut fresh = None;
            loop {
                let left = next_tick.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                let Some(frame) = link.recv(left)? else { break };
                if let Ok((from, Message::Actuator(a))) = Message::decode_frame(&frame) {
                    if from == node {
                        if a.seq == seq && fresh.is_none() {
                            run.latencies.push(sent_at.elapsed());
                            fresh = Some(a);
                        } else if a.seq != seq {
                            run.stale += 1;
                        }
                    }
                }
            }
            match fresh {
                Some(a) => a,
                None => {
                    run.lost += 1;
                    held
                }
            }
        };
        held = answer;
        run.states.push(state);
        run.torques.push(answer.torque);
        run.commands.push(answer);
        on_step(step, &state, answer.torque);
        state = integrator.step(plant, &state, f64::from(answer.torque));
    }
    run.elapsed = start.elapsed();
    Ok(run)
}

/// A one-line description of a frame for `neurocan monitor`.
pub fn describe(frame: &RawFrame) -> String {
    let id = match frame.id() {
        embedded_can::Id::Standard(id) => format!("{:03X}", id.as_raw()),
        embedded_can::Id::Extended(id) => format!("{:08X}", id.as_raw()),
    };
    let data: String = frame.data().iter().map(|b| format!("{b:02X} ")).collect();
    match Message::decode_frame(frame) {
        Ok((node, message)) => format!("{id} [{}] {data:<24} {node}: {message:?}", frame.dlc()),
        Err(e) => format!("{id} [{}] {data:<24} not NeuroCAN: {e}", frame.dlc()),
    }
}

#[cfg(test)]
mod tests {
    use super::payload_hex;

    #[test]
    fn the_payload_hex_is_isotpsends_input_format() {
        let file: Vec<u8> = (0u8..18).map(|k| k.wrapping_mul(17)).collect();
        let text = payload_hex(&file);
        assert_eq!(
            text,
            "00 11 22 33 44 55 66 77 88 99 AA BB CC DD EE FF\n10 21\n"
        );
        let back: Vec<u8> = text
            .split_whitespace()
            .map(|h| u8::from_str_radix(h, 16).unwrap())
            .collect();
        assert_eq!(back, file);
        assert_eq!(payload_hex(&[]), "");
        assert_eq!(payload_hex(&[0xAB]), "AB\n");
    }
}
