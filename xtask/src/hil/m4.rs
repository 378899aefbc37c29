//! The Cortex-M4 boot of `cargo xtask hil`: the firmware node as the ARM binary that would
//! be flashed, on the guest's kernel CAN bus.
//!
//! `firmware/qemu`'s node image (`src/bin/node.rs`: `firmware::node` over SLCAN on UART 0)
//! runs in `qemu-system-arm -machine mps2-an386`; the Linux guest boots a second time with a
//! second serial port and `neurocan.hil=m4` on its command line, and `xtask/guest/m4` turns
//! that port into `slcan0` with `slcand`. Both QEMUs connect to Unix sockets this process
//! listens on, and [`link`](super::link) copies the bytes between them, counting them and
//! damaging lines on the guest's request.
//!
//! Time: the guest runs in real time, so the node runs without `-icount` and its clock (a
//! CMSDK timer) is the host's time: its watchdog bound is 50 ms of wall time. Under
//! `-icount shift=0` its clock fell 23 % behind wall time (QEMU loses time at every `wfi`;
//! `firmware/qemu/src/clock.rs`), which is what instruction counts need but not what the
//! watchdog needs. So after the boot the bytes the guest sent the node are replayed into the
//! same image under `-icount shift=0`: the same frames through the same code, counted
//! exactly (40 instructions per timer tick); the replay must read the same bytes, take the
//! same frames and refuse the same lines as the bus run did.
//!
//! Checks (each a line of the report): the guest's tools ran as expected; every trained
//! controller deployed on the M4 (the uploaded CRCs are `deployment.json`'s and the node
//! reports the last one active) ran the setpoint experiment (the last one servo too) with
//! torques equal bit for bit to fw-sim's on vcan (the first boot) and to the in-process run;
//! the `candump -L` captures agree with the DBC; a corrupted upload is refused with code 8 as
//! fw-sim refuses it; a burst of 1200 frames arrives whole (the node counts every one); with
//! the first data digit of every tenth sensor line dropped and of every tenth actuator line
//! made a non-hex byte (`link`'s doc says why the two differ) the torques are still the same
//! bits, the node counted exactly one refused line per damaged sensor line and the plant
//! resent at least once per damaged line; the watchdog trips within its bound in the guest's
//! time. Figures: the link's frames per second, lockstep steps per second with the M4, the
//! node's instructions per poll (from the replay) and the drift of its clock against wall
//! time.
use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use super::link::{Link, Listener, Traffic, FAULT_EVERY};
use super::{
    check_finished, check_logs, check_steps, check_torques, check_uploads, check_watchdog, crc_of,
    fields, in_process, latency_figures, median, number, qemu_x86, torque_dumps, Report, Trained,
};
use crate::util::display;

/// Timer ticks (25 MHz) per microsecond, and instructions per tick under `-icount shift=0`
/// (`firmware/qemu/src/clock.rs`).
const TICKS_PER_US: f64 = 25.0;
const INSTRUCTIONS_PER_TICK: f64 = 40.0;

/// Frames of the link burst: extended data frames, then standard remote frames.
const BURST_EXTENDED: u64 = 1000;
const BURST_REMOTE: u64 = 1200 - BURST_EXTENDED;
/// Characters of the burst's extended lines (`T`, 8 id digits, DLC, 16 data digits, `\r`).
const EXTENDED_LINE: u64 = 27;
/// How long the instruction-count replay may take.
const REPLAY_TIMEOUT: Duration = Duration::from_secs(180);

/// A line the node image printed, and when it arrived.
type Printed = (Instant, String);

/// What one Cortex-M4 boot produced.
pub struct Outcome {
    /// The guest's console.
    pub console: String,
    node_output: Vec<Printed>,
    node_stderr: String,
    node_exit: Option<String>,
    to_node: Traffic,
    to_guest: Traffic,
    /// Wall time of the guest (s).
    pub guest_secs: f64,
    /// The node image's `NODE-STATS` at the end of the replay under `-icount shift=0`.
    replay: std::result::Result<HashMap<String, String>, String>,
}

fn read_lines(pipe: impl Read + Send + 'static, mut each: impl FnMut(&str) + Send + 'static) {
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).split(b'\n').map_while(|l| l.ok()) {
            each(&String::from_utf8_lossy(&line).replace('\r', ""));
        }
    });
}

fn alive(child: &mut Child, what: &str) -> Result<()> {
    match child.try_wait()? {
        None => Ok(()),
        Some(status) => bail!("{what} exited early ({status})"),
    }
}

/// The node image in `qemu-system-arm`, UART 0 connected to `serial`.
struct NodeQemu {
    child: Child,
    output: Arc<Mutex<Vec<Printed>>>,
    stderr: Arc<Mutex<String>>,
}

impl NodeQemu {
    /// Start it; `icount`: with `-icount shift=0` (exact instruction counts, see
    /// `firmware/qemu/src/clock.rs`), else in real time.
    fn start(elf: &Path, serial: &Listener, icount: bool) -> Result<(Self, UnixStream)> {
        let mut cmd = crate::qemu::mps2_an386();
        if icount {
            cmd.args(["-icount", "shift=0"]);
        }
        cmd.arg("-serial")
            .arg(serial.serial_arg())
            .arg("-kernel")
            .arg(elf)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        eprintln!("$ {}", display(&cmd));
        let child = cmd.spawn().context(
            "cannot start qemu-system-arm (package qemu-system-arm from bookworm-backports: \
             `cargo xtask setup`)",
        )?;
        let mut node = Self {
            child,
            output: Arc::new(Mutex::new(Vec::new())),
            stderr: Arc::new(Mutex::new(String::new())),
        };
        if let Some(pipe) = node.child.stdout.take() {
            let sink = node.output.clone();
            read_lines(pipe, move |line| {
                if let Ok(mut lines) = sink.lock() {
                    lines.push((Instant::now(), line.to_owned()));
                }
            });
        }
        if let Some(pipe) = node.child.stderr.take() {
            let sink = node.stderr.clone();
            read_lines(pipe, move |line| {
                if let Ok(mut text) = sink.lock() {
                    text.push_str(line);
                    text.push('\n');
                }
            });
        }
        match serial.accept("the Cortex-M4's UART (qemu-system-arm)", || {
            alive(&mut node.child, "qemu-system-arm")
        }) {
            Ok(stream) => Ok((node, stream)),
            Err(e) => {
                let (_, _, said) = node.stop();
                Err(e).with_context(|| format!("qemu-system-arm said: {}", said.trim()))
            }
        }
    }

    /// The `NODE-STATS` lines so far, parsed.
    fn stats(&self) -> Vec<(Instant, HashMap<String, String>)> {
        self.output
            .lock()
            .map(|o| node_stats(&o))
            .unwrap_or_default()
    }

    /// Stop it (it runs for ever; it is this process's child, ended by its handle): how it
    /// had ended if it had, what it printed on stdout and on stderr.
    fn stop(mut self) -> (Option<String>, Vec<Printed>, String) {
        let exit = self.child.try_wait().ok().flatten().map(|s| s.to_string());
        let _ = self.child.kill();
        let _ = self.child.wait();
        // The reader threads end with the pipes; give them a moment to hand over the rest.
        std::thread::sleep(Duration::from_millis(100));
        let output = self.output.lock().map(|o| o.clone()).unwrap_or_default();
        let stderr = self.stderr.lock().map(|t| t.clone()).unwrap_or_default();
        (exit, output, stderr)
    }
}

/// Boot the guest against the node image `node_elf` (in real time), then replay what the
/// guest sent the node into the image under `-icount shift=0`; every QEMU has ended when this
/// returns.
pub fn boot(
    hil: &Path,
    vmlinuz: &Path,
    initrd: &Path,
    node_elf: &Path,
    timeout: u64,
) -> Result<Outcome> {
    let node_socket = Listener::bind(hil.join("m4-node.sock"))?;
    let guest_socket = Listener::bind(hil.join("m4-guest.sock"))?;
    let (node, node_stream) = NodeQemu::start(node_elf, &node_socket, false)?;
    let mut x86 = qemu_x86(vmlinuz, initrd, timeout, "neurocan.hil=m4");
    x86.args(["-serial", "mon:stdio", "-serial"])
        .arg(guest_socket.serial_arg())
        .stdout(Stdio::piped());
    eprintln!("$ {}", display(&x86));
    let started = Instant::now();
    let mut x86 = match x86.spawn() {
        Ok(child) => child,
        Err(e) => {
            node.stop();
            return Err(e).context("cannot start qemu-system-x86_64");
        }
    };
    let guest_stream = match guest_socket.accept("the guest's ttyS1 (qemu-system-x86_64)", || {
        alive(&mut x86, "qemu-system-x86_64")
    }) {
        Ok(stream) => stream,
        Err(e) => {
            let _ = x86.kill();
            let _ = x86.wait();
            node.stop();
            return Err(e);
        }
    };
    let link = Link::start(guest_stream, node_stream)?;
    let console = Arc::new(Mutex::new(String::new()));
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    if let Some(pipe) = x86.stdout.take() {
        let sink = console.clone();
        let faults = link.faults.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).split(b'\n').map_while(|l| l.ok()) {
                let text = String::from_utf8_lossy(&line).replace('\r', "");
                match text.trim() {
                    "HIL-M4-FAULTS on" => faults.store(true, Ordering::Relaxed),
                    "HIL-M4-FAULTS off" => faults.store(false, Ordering::Relaxed),
                    _ => {}
                }
                if let Ok(mut console) = sink.lock() {
                    console.push_str(&text);
                    console.push('\n');
                }
            }
            let _ = done_tx.send(());
        });
    }
    let guest_status = x86.wait()?;
    let _ = done_rx.recv();
    let guest_secs = started.elapsed().as_secs_f64();
    if guest_status.code() == Some(124) {
        eprintln!("guest killed after {timeout} s");
    }
    let (node_exit, node_output, node_stderr) = node.stop();
    let (to_node, to_guest) = link.traffic();
    link.join();
    // The node's output and the link's timeline, for a look after the run.
    let mut log = String::new();
    for (at, line) in &node_output {
        let _ = writeln!(
            log,
            "{:.3} {line}",
            at.duration_since(started).as_secs_f64()
        );
    }
    let _ = writeln!(
        log,
        "# link timeline: seconds, bytes to the node, bytes to the guest"
    );
    for (t, bytes) in &to_node.timeline {
        let _ = writeln!(log, "to-node {t:.3} {bytes}");
    }
    for (t, bytes) in &to_guest.timeline {
        let _ = writeln!(log, "to-guest {t:.3} {bytes}");
    }
    std::fs::write(hil.join("m4-node.log"), log)?;
    let replay = replay(hil, node_elf, &to_node.recording).map_err(|e| format!("{e:#}"));
    let console = console.lock().map(|t| t.clone()).unwrap_or_default();
    Ok(Outcome {
        console,
        node_output,
        node_stderr,
        node_exit,
        to_node,
        to_guest,
        guest_secs,
        replay,
    })
}

/// Feed `bytes` (what the guest sent the node) to the node image under `-icount shift=0`
/// as fast as it reads them, discard its answers, and return its `NODE-STATS` once it has
/// read them all: the same frames through the same code, so the same instructions per
/// poll, counted exactly.
fn replay(hil: &Path, elf: &Path, bytes: &[u8]) -> Result<HashMap<String, String>> {
    let socket = Listener::bind(hil.join("m4-replay.sock"))?;
    let (node, stream) = NodeQemu::start(elf, &socket, true)?;
    let mut reader = stream.try_clone()?;
    std::thread::spawn(move || {
        let mut sink = [0u8; 4096];
        while matches!(reader.read(&mut sink), Ok(n) if n > 0) {}
    });
    let input = bytes.to_vec();
    let mut writer = stream;
    std::thread::spawn(move || {
        let _ = std::io::Write::write_all(&mut writer, &input);
        // Keep the socket open: a closed UART would end the node's input early.
        std::thread::sleep(Duration::from_secs(3600));
    });
    let start = Instant::now();
    let total = bytes.len() as f64;
    let result = loop {
        let last = node.stats().pop().map(|(_, s)| s);
        if let Some(stats) = last.filter(|s| number(s, "bytes_in").unwrap_or(0.0) >= total) {
            break Ok(stats);
        }
        if start.elapsed() > REPLAY_TIMEOUT {
            break Err(anyhow::anyhow!(
                "the replay did not read its {total} bytes within {} s",
                REPLAY_TIMEOUT.as_secs()
            ));
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let (exit, _, stderr) = node.stop();
    match exit {
        Some(status) => bail!(
            "the replay's qemu-system-arm exited ({status}): {}",
            stderr.trim()
        ),
        None => result,
    }
}

/// The `COUNTERS` field `key` of step `step`'s `neurocan status`.
fn counter(console: &str, step: &str, key: &str) -> Option<f64> {
    fields(console, &format!("[{step}] COUNTERS"))
        .and_then(|f| f.get(key).and_then(|v| v.parse().ok()))
}

/// The node's `NODE-STATS` lines, parsed, with their arrival times.
fn node_stats(output: &[Printed]) -> Vec<(Instant, HashMap<String, String>)> {
    output
        .iter()
        .filter_map(|(at, line)| Some((*at, fields(line, "NODE-STATS")?)))
        .collect()
}

/// Judge one Cortex-M4 boot. `fw_sim` holds the vcan boot's torques (`None` if that boot
/// did not run: its comparisons are then reported as skipped, not passed).
pub fn judge(
    out: &Outcome,
    hil: &Path,
    neurocan: &Path,
    trained: &Trained,
    fw_sim: Option<(&HashMap<String, Vec<String>>, f64)>,
) -> Result<Report> {
    let console = &out.console;
    let mut r = Report::new();
    let node_said: Vec<&str> = out.node_output.iter().map(|(_, l)| l.as_str()).collect();
    if let Some(fail) = node_said.iter().find(|l| l.starts_with("NODE-FAIL")) {
        bail!("the Cortex-M4 node failed: {fail}");
    }
    check_finished(console, "HIL-M4-UP", "slcan0 (the Cortex-M4 node on ttyS1)").with_context(
        || {
            format!(
                "qemu-system-arm: {}{}",
                out.node_exit
                    .as_deref()
                    .map_or("running".to_owned(), |s| format!("exited ({s})")),
                if out.node_stderr.trim().is_empty() {
                    String::new()
                } else {
                    format!(", said: {}", out.node_stderr.trim())
                }
            )
        },
    )?;
    r.check(
        out.node_exit.is_none() && node_said.iter().any(|l| l.starts_with("NODE-START")),
        format!(
            "m4: the node image started and ran to the end of the guest ({})",
            out.node_exit
                .as_deref()
                .map_or("still running".to_owned(), |s| format!("exited: {s}"))
        ),
    );
    check_steps(console, &["m4-corrupt"], &mut r);
    let logs = check_logs(
        console,
        &["m4-closed-loop", "m4-watchdog"],
        hil,
        neurocan,
        &mut r,
    )?;
    let uploads = check_uploads(console, |law| format!("m4-deploy-{law}"), trained, &mut r);

    // Torques: the M4's against fw-sim's (vcan boot) and the in-process run's.
    let dumps = torque_dumps(console);
    let last = trained.laws.last().cloned().unwrap_or_default();
    let mut runs: Vec<(String, &str)> = trained
        .laws
        .iter()
        .map(|law| (law.clone(), "setpoint"))
        .collect();
    runs.push((last.clone(), "servo"));
    let mut m4_rates = Vec::new();
    let mut references = HashMap::new();
    for (law, experiment) in &runs {
        let name = format!("{law}-{experiment}");
        let m4 = dumps
            .get(&format!("m4-{name}"))
            .cloned()
            .unwrap_or_default();
        let path = hil.join(format!("m4-reference-{name}.torques"));
        let (verdict, _, local) = in_process(neurocan, trained, law, experiment, &path)?;
        r.check(
            verdict.is_ok(),
            format!(
                "m4-{name}: in-process run equals the report's row{}",
                verdict.err().map_or(String::new(), |e| format!(": {e}"))
            ),
        );
        check_torques(
            &mut r,
            format!("m4-{name}: Cortex-M4 torques equal the in-process torques"),
            &m4,
            &local,
        );
        match fw_sim {
            Some((fw, _)) => check_torques(
                &mut r,
                format!("m4-{name}: Cortex-M4 torques equal fw-sim's over vcan"),
                &m4,
                fw.get(&name).map_or(&[][..], Vec::as_slice),
            ),
            None => r.lines.push(format!(
                "  skip m4-{name}: no fw-sim torques (the vcan boot did not run: --boot m4)"
            )),
        }
        if let Some(m) = fields(console, &format!("[m4-plant-{name}] METRICS")) {
            m4_rates.push(number(&m, "steps_per_s").unwrap_or(0.0));
        }
        references.insert(name, local);
    }

    // The files the node runs.
    let status = |step: &str, role: &str| -> String {
        console
            .lines()
            .find(|l| l.starts_with(&format!("[{step}] MODEL role={role} ")))
            .unwrap_or("")
            .to_owned()
    };
    let want = crc_of(trained, &format!("controller-{last}.ncan"));
    let controller = status("m4-status", "controller");
    r.check(
        controller.contains(&format!("active_crc={want}"))
            && controller.contains(&format!("law={last}")),
        format!("m4-status: the node reports controller {last} {want}: {controller}"),
    );
    let model = trained.model.clone().unwrap_or_default();
    for (role, file) in [
        ("n_u", "n_u.ncan"),
        ("n_cr", "n_cr.ncan"),
        ("model", &model),
    ] {
        if uploads.iter().any(|(r, _)| r == role) {
            let want = crc_of(trained, file);
            let line = status("m4-status", role);
            r.check(
                line.contains(&format!("active_crc={want}")),
                format!("m4-status: the node reports {role} {want}: {line}"),
            );
        }
    }

    // Corrupted upload: the code fw-sim gives (the vcan boot checks the same).
    let corrupt: Vec<&str> = console
        .lines()
        .filter(|l| l.starts_with("[m4-corrupt]"))
        .collect();
    r.check(
        corrupt.iter().any(|l| l.contains("(code 8)")),
        format!(
            "m4-corrupt-upload: refused with the CRC code 8, as fw-sim: {}",
            corrupt.join(" ")
        ),
    );
    let n_u = crc_of(trained, "n_u.ncan");
    let after = status("m4-status-after", "n_u");
    r.check(
        after.contains(&format!("active_crc={n_u}")),
        format!("m4-corrupt-upload: n_u still {n_u}: {after}"),
    );

    // Burst: every frame reached the node.
    let unknown = |step| counter(console, step, "unknown_ids");
    let burst = match (unknown("m4-burst-before"), unknown("m4-burst-after")) {
        (Some(before), Some(after)) => after - before,
        _ => f64::NAN,
    };
    r.check(
        burst == (BURST_EXTENDED + BURST_REMOTE) as f64,
        format!(
            "m4-burst: the node counted {burst} of {} frames it does not know ({BURST_EXTENDED} extended, {BURST_REMOTE} remote)",
            BURST_EXTENDED + BURST_REMOTE
        ),
    );

    // Faults on the serial line.
    let bus_errors = |step| counter(console, step, "bus_errors");
    let refused = match (
        bus_errors("m4-faults-before"),
        bus_errors("m4-faults-after"),
    ) {
        (Some(before), Some(after)) => after - before,
        _ => f64::NAN,
    };
    let (to_node, to_guest) = (&out.to_node, &out.to_guest);
    r.check(
        to_node.damaged > 0 && to_guest.damaged > 0,
        format!(
            "m4-faults: the link damaged {} sensor and {} actuator lines (one in {FAULT_EVERY})",
            to_node.damaged, to_guest.damaged
        ),
    );
    r.check(
        refused == to_node.damaged as f64,
        format!(
            "m4-faults: the node refused {refused} lines, one per damaged sensor line ({})",
            to_node.damaged
        ),
    );
    let faults_run = fields(console, "[m4-plant-faults] METRICS");
    let resent = faults_run
        .as_ref()
        .and_then(|m| number(m, "lost").ok())
        .unwrap_or(f64::NAN);
    let damaged = (to_node.damaged + to_guest.damaged) as f64;
    r.check(
        resent >= damaged,
        format!("m4-faults: the plant resent {resent} sensor frames for {damaged} damaged lines"),
    );
    check_torques(
        &mut r,
        format!(
            "m4-faults: {last}-setpoint torques under serial faults equal the in-process torques"
        ),
        dumps
            .get(&format!("m4-faults-{last}-setpoint"))
            .map_or(&[][..], Vec::as_slice),
        references
            .get(&format!("{last}-setpoint"))
            .map_or(&[][..], Vec::as_slice),
    );

    // Real time and the watchdog in the guest's time.
    let latency = fields(console, "[m4-plant-rt] LATENCY");
    r.check(
        latency
            .as_ref()
            .is_some_and(|l| number(l, "answered").unwrap_or(0.0) > 0.0),
        format!("m4-real-time: the plant got answers at 100 Hz: {latency:?}"),
    );
    // The node image states its bound when it starts.
    let bound_ms = node_said
        .iter()
        .find_map(|l| fields(l, "NODE-START"))
        .and_then(|f| number(&f, "watchdog_us").ok())
        .map(|us| us / 1e3);
    match bound_ms {
        Some(bound_ms) => check_watchdog(&mut r, "m4-watchdog", &logs["m4-watchdog"], bound_ms),
        None => r.check(
            false,
            "m4-watchdog: the node image printed no watchdog bound".into(),
        ),
    }

    // Figures.
    let mut f = String::new();
    let _ = writeln!(
        f,
        "figures (Cortex-M4 node on slcan0; guest {:.1} s):",
        out.guest_secs
    );
    let rate = |t: &Traffic| match (t.first_marked, t.last_marked) {
        (Some(first), Some(last)) if t.marked_lines > 1 => {
            let secs = last.duration_since(first).as_secs_f64();
            Some((secs, (t.marked_lines - 1) as f64 / secs.max(1e-9)))
        }
        _ => None,
    };
    if let (Some((push_secs, pushed)), Some((take_secs, taken))) = (rate(to_node), rate(to_guest)) {
        let _ = writeln!(
            f,
            "  serial link, {} extended frames of {EXTENDED_LINE} characters: the node took them at {taken:.0} frames/s ({:.0} characters/s; its answers, {} in {take_secs:.2} s); the guest pushed them into the link at {pushed:.0} frames/s ({push_secs:.2} s)",
            to_node.marked_lines,
            taken * EXTENDED_LINE as f64,
            to_guest.marked_lines,
        );
    }
    let _ = writeln!(
        f,
        "  serial link totals: {} bytes / {} frame lines to the node, {} bytes / {} frame lines to the guest",
        to_node.bytes, to_node.frame_lines, to_guest.bytes, to_guest.frame_lines
    );
    let vcan_rate = fw_sim.map_or(String::new(), |(_, rate)| {
        format!(" (fw-sim over vcan: median {rate:.0} steps/s)")
    });
    let _ = writeln!(
        f,
        "  lockstep closed loop with the Cortex-M4: median {:.0} steps/s over {} runs{vcan_rate}",
        median(&mut m4_rates),
        m4_rates.len()
    );
    let mut seen = Vec::new();
    for (role, u) in &uploads {
        if !seen.contains(role) {
            seen.push(role.clone());
            let _ = writeln!(
                f,
                "  upload {role} over slcan0: {} B, {} data + {} flow frames in {:.0} ms",
                u.get("bytes").map_or("?", String::as_str),
                u.get("data_frames").map_or("?", String::as_str),
                u.get("flow_frames").map_or("?", String::as_str),
                number(u, "seconds").unwrap_or(f64::NAN) * 1e3
            );
        }
    }
    let live = node_stats(&out.node_output);
    let n = |s: &HashMap<String, String>, k: &str| number(s, k).unwrap_or(f64::NAN);
    if let (Some((t0, s0)), Some((t1, s1))) = (live.first(), live.last()) {
        let wall = t1.duration_since(*t0).as_secs_f64();
        let node = (n(s1, "uptime_us") - n(s0, "uptime_us")) / 1e6;
        let _ = writeln!(
            f,
            "  node clock (no -icount) against wall time: {node:.2} s of node time in {wall:.2} s ({:+.2} %); {:.1} us of host time per poll, {} polls, {} sleeps",
            (node / wall.max(1e-9) - 1.0) * 100.0,
            n(s1, "busy_ticks") / n(s1, "polls").max(1.0) / TICKS_PER_US,
            n(s1, "polls"),
            n(s1, "sleeps"),
        );
    }
    match &out.replay {
        Ok(replay) => {
            // What the recording holds, as the link counted it: every frame line but the
            // damaged ones is a frame, every damaged one a refused line.
            let frames = (to_node.frame_lines - to_node.damaged) as f64;
            let refused = to_node.damaged as f64;
            r.check(
                n(replay, "frames_in") == frames && n(replay, "refused") == refused,
                format!(
                    "m4-replay: under -icount shift=0 the node read the bus run's {} bytes, took {} frames and refused {} lines (the link passed {frames} frames and {refused} damaged lines)",
                    n(replay, "bytes_in"),
                    n(replay, "frames_in"),
                    n(replay, "refused"),
                ),
            );
            let per = |ticks: &str, count: &str| {
                n(replay, ticks) * INSTRUCTIONS_PER_TICK / n(replay, count).max(1.0)
            };
            let _ = writeln!(
                f,
                "  node instructions per poll (the bus run's input replayed under -icount shift=0, ticks x 40): {:.0} mean over {} polls; {:.0} mean, {:.0} max in the {} polls that took frames and answered while running; {:.0} per poll that read no byte",
                per("busy_ticks", "polls"),
                n(replay, "polls"),
                per("step_ticks", "step_polls"),
                n(replay, "step_max_ticks") * INSTRUCTIONS_PER_TICK,
                n(replay, "step_polls"),
                per("idle_ticks", "idle_polls"),
            );
            let _ = writeln!(
                f,
                "  node instructions per frame sent while running, every poll of its bytes included: {:.0}; the replay polled {} times for {} bytes, the bus run {} times (a poll reads the bytes that have arrived, so the replay splits them its own way: the per-poll figures describe the replay)",
                per("running_ticks", "running_frames_out"),
                n(replay, "polls"),
                n(replay, "bytes_in"),
                live.last().map_or(f64::NAN, |(_, s)| n(s, "polls")),
            );
        }
        Err(e) => r.check(false, format!("m4-replay: no instruction counts: {e}")),
    }
    if let Some(l) = &latency {
        let _ = writeln!(
            f,
            "  real time at 100 Hz with the Cortex-M4 ({last}): {}",
            latency_figures(l)
        );
    }
    r.lines.push(f);
    Ok(r)
}

/// Where `cargo xtask hil` builds the node image.
pub fn node_image() -> Result<PathBuf> {
    crate::image::build_image(&crate::util::root().join("firmware/qemu"), "node", &[])
}
