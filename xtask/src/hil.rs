//! `cargo xtask hil`: vcan hardware-in-the-loop scenarios in a QEMU Linux guest, on the
//! artefacts of a real training run.
//!
//! This machine's kernel has no CAN, so the tier boots Debian's own kernel (downloaded with
//! `apt-get download`, unpacked with `dpkg -x`, never installed; cached in `target/hil/`)
//! under `qemu-system-x86_64 -accel tcg` with an initramfs holding busybox, the CAN modules
//! (`can`, `can-dev`, `can-raw`, `vcan`, in that order, then `can-isotp`), `fw-sim`, `neurocan`,
//! can-utils' `candump`, `cangen`, `isotpsend` and `isotpsniffer`, their shared libraries, and
//! the trained folder ([`crate::trained::artefacts`]: `out/` when it is
//! current, else a fresh `neurocan train --config host/configs/ci.toml`). `xtask/guest/init`
//! runs the scenarios on `vcan0` and reports on the serial console; this module judges them:
//!
//! - **closed-loop**: every trained controller deployed on fw-sim (`neurocan deploy`: nets and
//!   controller file over ISO-TP, commit) and run through the setpoint and servo experiments
//!   in lockstep against the training plant (`neurocan plant --dir`). The torques the plant
//!   applied must equal, bit for bit, the in-process run of the same files (`neurocan scenario
//!   --check-report`, which also checks that the in-process metrics are the report's row);
//!   the uploaded CRCs must be `deployment.json`'s; the `candump -L` capture must agree with
//!   the DBC; `neurocan record` must have logged the very same frames as `candump -L`.
//!   Before it, with no node on the bus, **round-trip** times what the bus alone costs a step
//!   (`neurocan round-trip`: one frame each way, nothing computed, between two processes as
//!   the plant and fw-sim are, two threads, one thread; figures, each layout must run).
//!   The lockstep scenarios (these, the quiet run, four-nodes) run with the guest scheduler's
//!   wakeup preemption off and the real-time ones with it on (`check_preemption`); the quiet
//!   run is repeated with it on for the comparison.
//! - **real-time**: the last controller at 100 Hz, one sensor frame per period: the
//!   sensor-to-actuator latency over vcan (p50, p99, max) and the deadline misses (printed).
//! - **corrupt-upload**: a corrupted net is refused with the CRC error code, commit finds
//!   nothing staged, the active n_u keeps its CRC and the controller keeps running.
//! - **watchdog**: the plant (real time) stops; fw-sim must send zero torque with the
//!   watchdog flag after its bound ([`WATCHDOG_PERIODS`] periods) from the last sensor
//!   frame it had, and within [`WATCHDOG_SLACK_MS`] of the bound counted from its answer to
//!   that frame (so the link's own delay is not the watchdog's).
//! - **bus-load**, **isotp**, **four-nodes** ([`stack`]): the real-time loop while `cangen`
//!   loads the bus at 50 % and 80 % of 500 kbit/s (the loop keeps running, no watchdog
//!   period, the node reads every load frame; latency and deadline misses printed); a model
//!   upload through the kernel's `can-isotp` (`isotpsend`) that the node stages and commits,
//!   and neurocan's own upload decoded by the kernel's ISO-TP receiver; fw-sim nodes 1-4 with
//!   four plants in lockstep at once, each node's torques the in-process run's, bit for bit.
//!
//! A second boot ([`m4`]) puts the Cortex-M4 image itself on the guest's CAN bus: the node
//! binary of `firmware/qemu` in `qemu-system-arm`, its UART connected to the guest's second
//! serial port through a link this process owns ([`link`]), `slcand` making it `slcan0`. The
//! same trained controllers run on it, and their torques must be fw-sim's (this boot's) and
//! the in-process run's, bit for bit; see [`m4`] for its checks and figures.
//!
//! A third boot ([`rig`]) runs issue 22's acceptance cycle on vcan0: `neurocan cycle` with
//! fw-sim against a rig plant (`neurocan plant --params tests/rigs/qube-heavy.toml`) whose
//! parameters no design step reads, then the before/after table against an oracle design.
//!
//! The tier fails if a guest does not boot, does not finish within the timeout, or any
//! check fails. It prints the figures: upload frames and bus time at 500 kbit/s against the
//! ISO-TP lower bound, lockstep steps per second in the guest, latency, frames lost, the
//! bus loads achieved with their latency and deadline misses, the ISO-TP interop result, and
//! for the Cortex-M4 the serial link's frames per second, its lockstep rate, its
//! instructions per poll and its clock's drift. `--boot vcan`, `--boot m4` or `--boot rig`
//! runs one boot (with `m4` alone, the comparison with fw-sim is reported as skipped).
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{bail, ensure, Context, Result};
use clap::{Args, ValueEnum};

use crate::trained::{artefacts, build_host};
use crate::util::{display, exec, root};

mod link;
mod m4;
mod rig;
mod scope;
mod stack;

/// How late after its bound the watchdog frame may come: fw-sim polls every 1 ms, but the
/// TCG guest shares two host cores with builds (measured 2-13 ms late).
const WATCHDOG_SLACK_MS: f64 = 100.0;
/// The watchdog periods fw-sim runs with in the guest (`xtask/guest/init` passes
/// `--watchdog-periods 20`). Its default, 5 periods of 10 ms, tripped in lockstep runs when the
/// TCG guest was starved of the host's two cores for more than 50 ms (seen twice in five runs
/// with builds alongside); the M4 image uses 20 too.
pub const WATCHDOG_PERIODS: u32 = 20;
/// The watchdog bound in the guest: [`WATCHDOG_PERIODS`] periods of 10 ms.
const WATCHDOG_BOUND_MS: f64 = WATCHDOG_PERIODS as f64 * 10.0;
/// Nominal bit rate for the bus-time figures.
const BIT_RATE: f64 = 500_000.0;

/// The guest boots of the tier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Boot {
    /// fw-sim on vcan0.
    Vcan,
    /// The Cortex-M4 node image on slcan0.
    M4,
    /// Issue 22's rig cycle on vcan0 (`hil/rig.rs`).
    Rig,
}

#[derive(Debug, Args)]
pub struct HilArgs {
    /// Seconds before a guest is killed.
    #[arg(long, default_value_t = 300)]
    timeout: u64,
    /// Run only these boots (default: all three, vcan first; the rig boot gets at least
    /// 2400 s: it trains in the guest).
    #[arg(long, value_enum, value_delimiter = ',')]
    boot: Vec<Boot>,
}

impl Default for HilArgs {
    fn default() -> Self {
        Self {
            timeout: 300,
            boot: Vec::new(),
        }
    }
}

fn output(cmd: &mut Command) -> Result<String> {
    eprintln!("$ {}", display(cmd));
    let out = cmd
        .output()
        .with_context(|| format!("cannot start {}", display(cmd)))?;
    if !out.status.success() {
        bail!(
            "{} failed ({}): {}",
            display(cmd),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Download and unpack Debian's kernel once; returns (vmlinuz, modules directory).
fn kernel(hil: &Path) -> Result<(PathBuf, PathBuf)> {
    let unpacked = hil.join("kernel");
    if !unpacked.join("boot").exists() {
        let depends = output(Command::new("apt-cache").args(["depends", "linux-image-amd64"]))?;
        let package = depends
            .lines()
            .find_map(|l| l.trim().strip_prefix("Depends: "))
            .filter(|p| p.starts_with("linux-image-"))
            .context("apt-cache depends linux-image-amd64 names no linux-image package")?
            .to_owned();
        let debs = hil.join("debs");
        std::fs::create_dir_all(&debs)?;
        exec(
            Command::new("apt-get")
                .args(["download", &package])
                .current_dir(&debs),
        )
        .with_context(|| format!("apt-get download {package} (run `apt-get update` first?)"))?;
        let deb = std::fs::read_dir(&debs)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .find(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with(&package))
            })
            .with_context(|| format!("{}: no {package} .deb after download", debs.display()))?;
        let partial = hil.join("kernel.partial");
        let _ = std::fs::remove_dir_all(&partial);
        exec(Command::new("dpkg").arg("-x").arg(&deb).arg(&partial))?;
        std::fs::rename(&partial, &unpacked)?;
    }
    let boot = unpacked.join("boot");
    let vmlinuz = std::fs::read_dir(&boot)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("vmlinuz-"))
        })
        .with_context(|| format!("{}: no vmlinuz", boot.display()))?;
    let modules_root = unpacked.join("lib/modules");
    let modules = std::fs::read_dir(&modules_root)
        .with_context(|| format!("{}: cannot read", modules_root.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .next()
        .with_context(|| format!("{}: no kernel version", modules_root.display()))?;
    Ok((vmlinuz, modules))
}

/// The shared libraries `ldd` lists for `binary` (absolute paths).
fn libraries(binary: &Path) -> Result<Vec<PathBuf>> {
    let listing = output(Command::new("ldd").arg(binary))?;
    Ok(listing
        .lines()
        .filter_map(|l| {
            let l = l.trim();
            let path = match l.split_once("=>") {
                Some((_, rest)) => rest.split_whitespace().next()?,
                None => l.split_whitespace().next()?,
            };
            path.starts_with('/').then(|| PathBuf::from(path))
        })
        .collect())
}

fn copy_into(stage: &Path, from: &Path, to: &str) -> Result<()> {
    let dest = stage.join(to.trim_start_matches('/'));
    if let Some(parent) = dest.parent() {
        std::fs::create_dir_all(parent)?;
    }
    std::fs::copy(from, &dest)
        .with_context(|| format!("copy {} to {}", from.display(), dest.display()))?;
    Ok(())
}

/// The deployment's laws and files, as the guest and the judge need them.
struct Trained {
    dir: PathBuf,
    laws: Vec<String>,
    /// `(file, crc)` of every file `deployment.json` names.
    files: Vec<(String, String)>,
    /// The identified model's file, when the deployment has one (a delay predictor's).
    model: Option<String>,
}

/// Copy the folder `from` (recursively) to `to` in `stage`.
fn copy_tree(stage: &Path, from: &Path, to: &str) -> Result<()> {
    for entry in std::fs::read_dir(from).with_context(|| format!("{}", from.display()))? {
        let path = entry?.path();
        let name = format!(
            "{to}/{}",
            path.file_name()
                .context("a file without a name")?
                .to_string_lossy()
        );
        if path.is_dir() {
            copy_tree(stage, &path, &name)?;
        } else {
            copy_into(stage, &path, &name)?;
        }
    }
    Ok(())
}

fn read_trained(dir: &Path) -> Result<Trained> {
    let path = dir.join("deployment.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let entry = |v: &serde_json::Value| -> Option<(String, String)> {
        Some((
            v["file"].as_str()?.to_owned(),
            v["crc"].as_str()?.to_owned(),
        ))
    };
    let mut files = Vec::new();
    let mut laws = Vec::new();
    for key in ["n_u", "n_cr"] {
        files.push(entry(&json[key]).with_context(|| format!("{}: no {key}", path.display()))?);
    }
    let model = match &json["model"] {
        serde_json::Value::Null => None,
        m => {
            let (file, crc) = entry(m).with_context(|| format!("{}: model", path.display()))?;
            files.push((file.clone(), crc));
            Some(file)
        }
    };
    for c in json["controllers"].as_array().into_iter().flatten() {
        laws.push(
            c["law"]
                .as_str()
                .with_context(|| format!("{}: a controller without a law", path.display()))?
                .to_owned(),
        );
        files.push(
            entry(&c["file"]).with_context(|| format!("{}: controller file", path.display()))?,
        );
    }
    ensure!(!laws.is_empty(), "{}: no controllers", path.display());
    Ok(Trained {
        dir: dir.to_owned(),
        laws,
        files,
        model,
    })
}

fn initramfs(
    hil: &Path,
    modules: &Path,
    binaries: &[PathBuf],
    trained: &Trained,
    rig: Option<&Path>,
) -> Result<PathBuf> {
    let stage = hil.join("initramfs");
    let _ = std::fs::remove_dir_all(&stage);
    std::fs::create_dir_all(&stage)?;
    copy_into(&stage, Path::new("/bin/busybox"), "/bin/busybox")
        .context("busybox-static is needed (`cargo xtask setup`)")?;
    copy_into(&stage, &root().join("xtask/guest/init"), "/init")?;
    copy_into(&stage, &root().join("xtask/guest/m4"), "/m4")?;
    copy_into(&stage, &root().join("xtask/guest/rig"), "/rig-cycle")?;
    // tmux (the rig boot's scope scenario) wants a UTF-8 locale and its terminal's
    // description.
    copy_tree(
        &stage,
        Path::new("/usr/lib/locale/C.utf8"),
        "/usr/lib/locale/C.utf8",
    )
    .context("glibc's C.utf8 locale is needed by tmux in the guest")?;
    for term in ["tmux", "tmux-256color"] {
        copy_into(
            &stage,
            &Path::new("/lib/terminfo/t").join(term),
            &format!("/lib/terminfo/t/{term}"),
        )
        .context("tmux's terminfo entries are needed (`cargo xtask setup`: ncurses-base)")?;
    }
    if let Some(dir) = rig {
        copy_tree(&stage, dir, "/rig")?;
    }
    // The rig boot trains in the guest and snapshots the scope to a PNG: the report's plots
    // need a font.
    copy_tree(&stage, Path::new("/etc/fonts"), "/etc/fonts")?;
    copy_tree(
        &stage,
        Path::new("/usr/share/fonts/truetype/dejavu"),
        "/usr/share/fonts/truetype/dejavu",
    )
    .context("the DejaVu fonts are needed (`cargo xtask setup`)")?;
    for (name, path) in [
        ("can", "kernel/net/can/can.ko"),
        ("can-dev", "kernel/drivers/net/can/dev/can-dev.ko"),
        ("can-raw", "kernel/net/can/can-raw.ko"),
        ("vcan", "kernel/drivers/net/can/vcan.ko"),
        ("slcan", "kernel/drivers/net/can/slcan/slcan.ko"),
        ("can-isotp", "kernel/net/can/can-isotp.ko"),
    ] {
        copy_into(&stage, &modules.join(path), &format!("/modules/{name}.ko"))?;
    }
    let mut libs = Vec::new();
    for binary in binaries {
        let name = binary.file_name().context("binary without a name")?;
        copy_into(
            &stage,
            binary,
            &format!("/usr/bin/{}", name.to_string_lossy()),
        )?;
        libs.extend(libraries(binary)?);
    }
    libs.sort();
    libs.dedup();
    for lib in &libs {
        copy_into(&stage, lib, &lib.to_string_lossy())?;
    }
    copy_into(
        &stage,
        &trained.dir.join("deployment.json"),
        "/trained/deployment.json",
    )?;
    for (file, _) in &trained.files {
        copy_into(&stage, &trained.dir.join(file), &format!("/trained/{file}"))?;
    }
    std::fs::write(stage.join("trained/laws"), trained.laws.join("\n") + "\n")?;
    std::fs::create_dir_all(stage.join("hil"))?;
    std::fs::write(stage.join("hil/load"), stack::load_file())?;
    std::fs::write(stage.join("hil/nodes"), stack::nodes_file(trained))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(stage.join("init"), std::fs::Permissions::from_mode(0o755))?;
    }
    let image = hil.join("initrd.cpio.gz");
    exec(Command::new("sh").arg("-c").arg(format!(
        "cd '{}' && find . | cpio -o -H newc --quiet | gzip -1 > '{}'",
        stage.display(),
        image.display()
    )))?;
    Ok(image)
}

/// The guest under `timeout`: Debian's kernel, the initramfs, `extra` appended to the
/// kernel command line (the console is the first serial port).
fn qemu_x86(vmlinuz: &Path, initrd: &Path, timeout: u64, extra: &str) -> Command {
    let mut cmd = Command::new("timeout");
    cmd.arg(timeout.to_string())
        .arg("qemu-system-x86_64")
        .args(["-accel", "tcg", "-m", "512", "-nographic", "-no-reboot"])
        .arg("-kernel")
        .arg(vmlinuz)
        .arg("-initrd")
        .arg(initrd)
        .arg("-append")
        .arg(format!("console=ttyS0 quiet panic=-1 {extra}").trim_end())
        .stdin(Stdio::null());
    cmd
}

fn boot(vmlinuz: &Path, initrd: &Path, timeout: u64) -> Result<String> {
    let mut cmd = qemu_x86(vmlinuz, initrd, timeout, "");
    eprintln!("$ {}", display(&cmd));
    let out = cmd.output().context("cannot start qemu-system-x86_64")?;
    let console = String::from_utf8_lossy(&out.stdout).replace('\r', "");
    if out.status.code() == Some(124) {
        eprintln!("guest killed after {timeout} s");
    }
    Ok(console)
}

/// `key=value` pairs of the first line of `console` starting with `prefix`.
fn fields(console: &str, prefix: &str) -> Option<HashMap<String, String>> {
    let line = console.lines().find(|l| l.starts_with(prefix))?;
    Some(
        line.split_whitespace()
            .filter_map(|kv| kv.split_once('='))
            .map(|(k, v)| (k.to_owned(), v.to_owned()))
            .collect(),
    )
}

fn number(map: &HashMap<String, String>, key: &str) -> Result<f64> {
    map.get(key)
        .and_then(|v| v.parse().ok())
        .with_context(|| format!("no number {key} in {map:?}"))
}

/// One logged frame: time, id, data.
struct Logged {
    time: f64,
    id: u16,
    data: Vec<u8>,
}

fn parse_log(text: &str) -> Vec<Logged> {
    text.lines()
        .filter_map(|l| {
            let mut parts = l.split_whitespace();
            let time = parts
                .next()?
                .trim_matches(|c| c == '(' || c == ')')
                .parse()
                .ok()?;
            let (id, data) = parts.nth(1)?.split_once('#')?;
            let id = u16::from_str_radix(id, 16).ok()?;
            let data = (0..data.len() / 2)
                .map(|i| u8::from_str_radix(data.get(2 * i..2 * i + 2)?, 16).ok())
                .collect::<Option<Vec<u8>>>()?;
            Some(Logged { time, id, data })
        })
        .collect()
}

/// Bits of a classic CAN data frame with an 11-bit id and `bytes` data bytes: without stuff
/// bits, and with the worst case of one stuff bit per four bits of the stuffed region.
fn frame_bits(bytes: usize) -> (f64, f64) {
    let plain = 47 + 8 * bytes;
    let stuffed = 34 + 8 * bytes;
    (plain as f64, (plain + (stuffed - 1) / 4) as f64)
}

/// ISO-TP frames for `len` bytes: data frames of the 12-bit format.
fn isotp_data_frames(len: usize) -> usize {
    if len <= 7 {
        1
    } else {
        1 + (len - 6).div_ceil(7)
    }
}

struct Report {
    lines: Vec<String>,
    failures: Vec<String>,
    /// What this machine could not do that the check needs (printed again at the end of
    /// the run, never counted as a pass of the property it would have checked).
    warnings: Vec<String>,
}

impl Report {
    fn new() -> Self {
        Self {
            lines: Vec::new(),
            failures: Vec::new(),
            warnings: Vec::new(),
        }
    }

    /// A limit of the machine, not of the product: printed as `WARN` here and again at the
    /// end of the run.
    fn warn(&mut self, what: String) {
        self.lines.push(format!("  WARN {what}"));
        self.warnings.push(what);
    }

    fn check(&mut self, ok: bool, what: String) {
        if ok {
            self.lines.push(format!("  ok   {what}"));
        } else {
            self.lines.push(format!("  FAIL {what}"));
            self.failures.push(what);
        }
    }
}

/// The torque dumps of the console: `HIL-TORQUES name` … `HIL-TORQUES-END`, as bit patterns.
fn torque_dumps(console: &str) -> HashMap<String, Vec<String>> {
    let mut dumps = HashMap::new();
    let mut current: Option<(String, Vec<String>)> = None;
    for line in console.lines() {
        if let Some(name) = line.strip_prefix("HIL-TORQUES ") {
            current = Some((name.trim().to_owned(), Vec::new()));
        } else if line.starts_with("HIL-TORQUES-END") {
            if let Some((name, words)) = current.take() {
                dumps.insert(name, words);
            }
        } else if let Some((_, words)) = current.as_mut() {
            words.extend(line.split_whitespace().map(str::to_owned));
        }
    }
    dumps
}

/// The wire code of a law (`shared::control::ControllerId`).
fn law_code(law: &str) -> Option<u8> {
    ["pd", "nctc", "lqr", "nctc-i", "nctc-arm"]
        .iter()
        .position(|l| *l == law)
        .map(|i| i as u8)
}

/// The last 30 lines of `console`, for error messages.
fn tail(console: &str) -> String {
    let lines: Vec<&str> = console.lines().collect();
    lines[lines.len().saturating_sub(30)..].join("\n")
}

/// Fail unless the guest booted (`HIL-BOOT ok` and `ready`), set up and finished.
fn check_finished(console: &str, ready: &str, what: &str) -> Result<()> {
    ensure!(
        console.contains("HIL-BOOT ok") && console.contains(ready),
        "the guest did not boot to {what}; console tail:\n{}",
        tail(console)
    );
    if let Some(l) = console.lines().find(|l| l.starts_with("HIL-FAIL")) {
        bail!("guest setup failed: {l}");
    }
    ensure!(
        console.contains("HIL-DONE"),
        "the guest did not finish its scenarios (timeout?); console tail:\n{}",
        tail(console)
    );
    Ok(())
}

/// Every tool's exit status: the steps of `must_fail` must fail, every other step pass.
fn check_steps(console: &str, must_fail: &[&str], r: &mut Report) {
    for line in console.lines().filter(|l| l.starts_with("HIL-STEP ")) {
        let mut parts = line.split_whitespace().skip(1);
        let (Some(name), Some(rc)) = (parts.next(), parts.next()) else {
            continue;
        };
        let expect_fail = must_fail.contains(&name);
        let passed = (rc == "rc=0") != expect_fail;
        // Every failure, and every step that must fail, gets a line; the rest are counted.
        if !passed || expect_fail {
            r.check(
                passed,
                format!(
                    "step {name}: {rc}{}",
                    if expect_fail { " (must fail)" } else { "" }
                ),
            );
        }
    }
    let steps = console
        .lines()
        .filter(|l| l.starts_with("HIL-STEP "))
        .count();
    r.lines.push(format!(
        "  ok   {steps} guest steps ran (failures listed above)"
    ));
}

/// The `candump -L` captures `names` out of the console, into `hil/NAME.log`, each checked
/// against the DBC with `neurocan check-log`.
fn check_logs(
    console: &str,
    names: &[&str],
    hil: &Path,
    neurocan: &Path,
    r: &mut Report,
) -> Result<HashMap<String, Vec<Logged>>> {
    let mut logs = HashMap::new();
    for name in names {
        let begin = format!("HIL-LOG-BEGIN {name}\n");
        let text = console
            .split_once(&begin)
            .and_then(|(_, rest)| rest.split_once(&format!("HIL-LOG-END {name}")))
            .map(|(log, _)| log.to_owned())
            .with_context(|| format!("no {name} capture on the console"))?;
        let path = hil.join(format!("{name}.log"));
        std::fs::write(&path, &text)?;
        let checked = Command::new(neurocan)
            .arg("check-log")
            .arg(&path)
            .output()
            .context("cannot run neurocan check-log")?;
        r.check(
            checked.status.success(),
            format!(
                "{name}: candump -L log ({} frames) agrees with the DBC{}",
                text.lines().count(),
                if checked.status.success() {
                    String::new()
                } else {
                    format!(": {}", String::from_utf8_lossy(&checked.stderr).trim())
                }
            ),
        );
        logs.insert((*name).to_owned(), parse_log(&text));
    }
    Ok(logs)
}

/// The CRC `deployment.json` gives `file` (empty if it names no such file).
fn crc_of(trained: &Trained, file: &str) -> String {
    trained
        .files
        .iter()
        .find(|(f, _)| f == file)
        .map(|(_, c)| c.clone())
        .unwrap_or_default()
}

/// Every `[STEP] UPLOAD` line of the deploy steps (`step(law)` names them) uploaded the file
/// `deployment.json` names with its CRC; returns `(role, fields)` of each.
fn check_uploads(
    console: &str,
    step: impl Fn(&str) -> String,
    trained: &Trained,
    r: &mut Report,
) -> Vec<(String, HashMap<String, String>)> {
    let mut uploads = Vec::new();
    for law in &trained.laws {
        let prefix = format!("[{}] UPLOAD", step(law));
        for line in console.lines().filter(|l| l.starts_with(&prefix)) {
            let Some(u) = fields(line, &prefix) else {
                continue;
            };
            let role = u.get("role").cloned().unwrap_or_default();
            let file = match role.as_str() {
                "n_u" => "n_u.ncan".to_owned(),
                "n_cr" => "n_cr.ncan".to_owned(),
                "model" => trained.model.clone().unwrap_or_default(),
                _ => format!("controller-{law}.ncan"),
            };
            let crc = u.get("crc").cloned().unwrap_or_default();
            let want = crc_of(trained, &file);
            r.check(
                crc == want,
                format!(
                    "{}: uploaded {file} with CRC {crc} (deployment.json: {want})",
                    step(law)
                ),
            );
            uploads.push((role, u));
        }
    }
    uploads
}

/// `neurocan scenario --check-report` of one controller and experiment on the in-process
/// bus: whether it passed (with the reason if not), its stdout, and the torques it wrote to
/// `path`.
fn in_process(
    neurocan: &Path,
    trained: &Trained,
    law: &str,
    experiment: &str,
    path: &Path,
) -> Result<(std::result::Result<(), String>, String, Vec<String>)> {
    let local = Command::new(neurocan)
        .args(["scenario", "--check-report", "--dir"])
        .arg(&trained.dir)
        .args(["--law", law, "--experiment", experiment, "--torques"])
        .arg(path)
        .output()
        .context("cannot run neurocan scenario")?;
    let verdict = if local.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&local.stderr).trim().to_owned())
    };
    let torques = std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(str::to_owned)
        .collect();
    Ok((
        verdict,
        String::from_utf8_lossy(&local.stdout).into_owned(),
        torques,
    ))
}

/// `got` equals `want` bit for bit (and is not empty).
fn check_torques(r: &mut Report, what: String, got: &[String], want: &[String]) {
    let first = got.iter().zip(want).position(|(a, b)| a != b);
    r.check(
        !got.is_empty() && got.len() == want.len() && first.is_none(),
        format!(
            "{what} bit for bit ({} vs {} steps{})",
            got.len(),
            want.len(),
            first.map_or(String::new(), |k| format!(
                ", first difference at step {k}: {} vs {}",
                got[k], want[k]
            ))
        ),
    );
}

/// The node's watchdog trip in `log`: the first actuator frame with the watchdog flag, sent
/// with the sequence number of the last sensor frame the node had; it must carry zero torque
/// and come after the bound and within the slack of that sensor frame (a sensor frame that
/// was still on its way when the node tripped does not count).
fn check_watchdog(r: &mut Report, name: &str, log: &[Logged], bound_ms: f64) {
    let trip = log.iter().find(|f| {
        f.id == 0x031 && f.data.len() == 8 && f.data.get(5).is_some_and(|b| b & 0x10 != 0)
    });
    let Some(trip) = trip else {
        r.check(
            false,
            format!("{name}: no zero-torque watchdog frame after the plant stopped"),
        );
        return;
    };
    // Sensor frames carry their sequence number in byte 7, actuator frames in byte 4.
    let seq = trip.data.get(4).copied();
    let sensor = log
        .iter()
        .rev()
        .find(|f| f.id == 0x021 && f.time <= trip.time && f.data.get(7).copied() == seq);
    match sensor {
        Some(sensor) => {
            // Not before the bound: the node had the frame no earlier than it was sent. Not
            // later than the slack after it, timed from the node's answer to that frame: the
            // answer left when the node had the frame, and came back the way the watchdog
            // frame comes, so the link's delays (a serial line a slow machine's emulated M4
            // falls behind on) are not counted as the watchdog's.
            let gap_ms = (trip.time - sensor.time) * 1000.0;
            let answer = log.iter().rev().find(|f| {
                f.id == 0x031
                    && f.time >= sensor.time
                    && f.time <= trip.time
                    && f.data.get(4).copied() == seq
                    && f.data.get(5).is_some_and(|b| b & 0x10 == 0)
            });
            let late_ms = answer.map_or(gap_ms, |a| (trip.time - a.time) * 1000.0);
            let zero = trip.data.get(..4) == Some(&[0, 0, 0, 0]);
            r.check(
                zero && gap_ms > bound_ms && late_ms <= bound_ms + WATCHDOG_SLACK_MS,
                format!(
                    "{name}: zero torque {gap_ms:.1} ms after the last sensor frame the node had was sent, {late_ms:.1} ms after {} (bound {bound_ms} ms, slack {WATCHDOG_SLACK_MS} ms)",
                    if answer.is_some() { "the node's answer to it" } else { "it (no answer seen)" }
                ),
            );
        }
        None => r.check(
            false,
            format!(
                "{name}: the watchdog frame answers no sensor frame of the capture (seq {seq:?})"
            ),
        ),
    }
}

/// A `LATENCY` line's figures in words.
fn latency_figures(l: &HashMap<String, String>) -> String {
    format!(
        "sensor-to-actuator latency p50 {} us, p99 {} us, max {} us; {} deadline misses in {} periods",
        l.get("p50_us").map_or("?", String::as_str),
        l.get("p99_us").map_or("?", String::as_str),
        l.get("max_us").map_or("?", String::as_str),
        l.get("deadline_misses").map_or("?", String::as_str),
        number(l, "answered").unwrap_or(0.0) + number(l, "deadline_misses").unwrap_or(0.0),
    )
}

/// The node's periodic telemetry: the kinds `Status`, `Counters`, `ModelInfo` and
/// `Heartbeat` of `neurocan_shared::can::MessageKind` (id = kind << 4 | node), the only
/// frames on the bus once the last closed-loop run has stopped.
const TELEMETRY_KINDS: std::ops::RangeInclusive<u16> = 0x07..=0x0A;

/// Whether two captures of the same bus agree: one is the other frame for frame, apart
/// from telemetry the longer one caught after the other recorder was stopped (the two
/// are killed together, and a recorder a loaded guest has fallen behind loses what its
/// socket still holds). `Some(n)`: they agree, and the longer has `n` frames of telemetry
/// more; `None` if they do not, or are both empty.
fn same_capture(a: &[(u16, Vec<u8>)], b: &[(u16, Vec<u8>)]) -> Option<usize> {
    let (short, long) = if a.len() <= b.len() { (a, b) } else { (b, a) };
    let tail = long.strip_prefix(short)?;
    let agree = !short.is_empty()
        && tail
            .iter()
            .all(|(id, _)| TELEMETRY_KINDS.contains(&(id >> 4)));
    agree.then_some(tail.len())
}

/// The scheduler's wakeup preemption the guest reported from scenario `name` on
/// (`HIL-SCHED name FEATURE`): `Some(true)` on, `Some(false)` off, `None` if it did not say
/// or could not read the kernel's scheduler features.
fn wakeup_preemption(console: &str, name: &str) -> Option<bool> {
    let prefix = format!("HIL-SCHED {name} ");
    match console
        .lines()
        .find_map(|l| l.strip_prefix(&prefix))?
        .trim()
    {
        "WAKEUP_PREEMPTION" => Some(true),
        "NO_WAKEUP_PREEMPTION" => Some(false),
        _ => None,
    }
}

/// The bus's own cost (`neurocan round-trip` in the guest, before any node starts): round
/// trips per second in each layout, and what the quiet lockstep step spends beyond the
/// two-process round trip (the plant's and the node's computation, and the step's second
/// frame). Each layout must have run and printed its figures.
fn report_round_trips(
    console: &str,
    quiet_rate: Option<f64>,
    f: &mut String,
    r: &mut Report,
) -> Result<()> {
    let mut parts = Vec::new();
    let mut two_processes = None;
    for layout in ROUND_TRIP_LAYOUTS {
        let Some(m) = fields_of(console, &format!("[round-trip-{layout}] ROUNDTRIP")) else {
            r.check(false, format!("round-trip-{layout}: no ROUNDTRIP line"));
            continue;
        };
        let per_s = number(&m, "per_s")?;
        let each = number(&m, "us_each")?;
        if layout == "two-processes" {
            two_processes = Some(each);
        }
        parts.push(format!("{layout} {per_s:.0}/s ({each:.0} µs)"));
    }
    if parts.is_empty() {
        return Ok(());
    }
    let _ = write!(
        f,
        "  vcan round trip in the guest, one frame each way and nothing computed (wakeup preemption off): {}",
        parts.join(", ")
    );
    if let (Some(floor), Some(rate)) = (two_processes, quiet_rate.filter(|r| *r > 0.0)) {
        let step = 1e6 / rate;
        let _ = write!(
            f,
            "; a quiet lockstep step takes {step:.0} µs, {:.0} µs more than the two-process round trip (the computation and the step's reference frame)",
            step - floor
        );
    }
    let _ = writeln!(f);
    Ok(())
}

/// The layouts the guest's round-trip scenario runs (`neurocan round-trip --layout`).
const ROUND_TRIP_LAYOUTS: [&str; 3] = ["one-thread", "two-threads", "two-processes"];

/// The lockstep scenarios ran without wakeup preemption and the real-time ones with it
/// (the guest's `preemption`); a kernel that does not let the guest set it is a `WARN`,
/// since the lockstep figures are then taken with it on.
fn check_preemption(console: &str, r: &mut Report) {
    let expected = [
        ("round-trip", false),
        ("quiet-preempt", true),
        ("four-nodes", false),
        ("end", true),
    ];
    let mut unknown = Vec::new();
    for (name, on) in expected {
        match wakeup_preemption(console, name) {
            Some(state) => r.check(
                state == on,
                format!("scheduler: wakeup preemption from {name} on: {state}, expected {on}"),
            ),
            None => unknown.push(name),
        }
    }
    if !unknown.is_empty() {
        r.warn(format!(
            "scheduler: the guest could not read or set wakeup preemption for {} (no \
             /sys/kernel/debug/sched/features); the lockstep figures were taken with it on",
            unknown.join(", ")
        ));
    }
}

/// The median of `v` (NaN if empty).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The torques of the vcan boot's closed-loop runs (`LAW-EXPERIMENT`: fw-sim's), kept for
/// the Cortex-M4 boot's comparison.
struct VcanResult {
    report: Report,
    fw_sim_torques: HashMap<String, Vec<String>>,
    /// Median lockstep steps per second over vcan.
    lockstep_rate: f64,
}

fn judge(console: &str, hil: &Path, neurocan: &Path, trained: &Trained) -> Result<VcanResult> {
    let mut r = Report::new();
    check_finished(console, "HIL-BOOT ok", "vcan0")?;
    check_steps(console, &["corrupt", "commit-nothing"], &mut r);
    let logs = check_logs(
        console,
        &[
            "closed-loop",
            "record",
            "corrupt-upload",
            "watchdog",
            "isotp",
        ],
        hil,
        neurocan,
        &mut r,
    )?;
    // `neurocan record` logged exactly what candump logged while both ran.
    let frames = |name: &str| -> Vec<(u16, Vec<u8>)> {
        logs[name].iter().map(|f| (f.id, f.data.clone())).collect()
    };
    let (dumped, recorded) = (frames("closed-loop"), frames("record"));
    let tail = same_capture(&dumped, &recorded);
    r.check(
        tail.is_some(),
        format!(
            "record: neurocan record logged the same {} frames as candump ({} recorded, {} by candump; the longer log's last {} frames, all telemetry, came after the other was stopped)",
            dumped.len().min(recorded.len()),
            recorded.len(),
            dumped.len(),
            tail.map_or_else(|| "?".to_owned(), |n| n.to_string())
        ),
    );
    // The uploaded files are the deployment's.
    let uploads = check_uploads(console, |law| format!("deploy-{law}"), trained, &mut r);
    // Every closed-loop run: guest torques = in-process torques, in-process = report row.
    let dumps = torque_dumps(console);
    let mut guest_rates = Vec::new();
    let mut local_rates = Vec::new();
    let mut local_dumps = HashMap::new();
    for law in &trained.laws {
        for experiment in ["setpoint", "servo"] {
            let name = format!("{law}-{experiment}");
            let guest = fields_of(console, &format!("[plant-{name}] METRICS"));
            let torques_path = hil.join(format!("{name}.torques"));
            let (verdict, stdout, local_torques) =
                in_process(neurocan, trained, law, experiment, &torques_path)?;
            r.check(
                verdict.is_ok(),
                format!(
                    "{name}: in-process run equals the report's row{}",
                    verdict.err().map_or(String::new(), |e| format!(": {e}"))
                ),
            );
            let guest_torques = dumps.get(&name).cloned().unwrap_or_default();
            check_torques(
                &mut r,
                format!("{name}: vcan torques equal the in-process torques"),
                &guest_torques,
                &local_torques,
            );
            local_dumps.insert(name.clone(), local_torques);
            if let Some(g) = guest {
                guest_rates.push(number(&g, "steps_per_s").unwrap_or(0.0));
            }
            if let Some(l) = fields(&stdout, "METRICS") {
                local_rates.push(number(&l, "steps_per_s").unwrap_or(0.0));
            }
        }
    }
    // What the node reports after the runs: the last controller's law and CRC.
    let last = trained.laws.last().cloned().unwrap_or_default();
    let status = console
        .lines()
        .find(|l| l.starts_with("[status] MODEL role=controller"))
        .unwrap_or("");
    let want = crc_of(trained, &format!("controller-{last}.ncan"));
    r.check(
        status.contains(&format!("active_crc={want}")) && status.contains(&format!("law={last}")),
        format!("status: the node reports controller {last} {want}: {status}"),
    );

    // Corrupted upload.
    let corrupt_said = console
        .lines()
        .filter(|l| l.starts_with("[corrupt]"))
        .collect::<Vec<_>>()
        .join(" ");
    r.check(
        corrupt_said.contains("(code 8)"),
        format!("corrupt-upload: refused with the CRC code 8: {corrupt_said}"),
    );
    let n_u = crc_of(trained, "n_u.ncan");
    let active = console
        .lines()
        .find(|l| l.starts_with("[status-after] MODEL role=n_u"))
        .unwrap_or("");
    r.check(
        active.contains(&format!("active_crc={n_u}")),
        format!("corrupt-upload: n_u still {n_u}: {active}"),
    );
    let code = law_code(&last).unwrap_or(0xFF);
    let running = logs["corrupt-upload"]
        .iter()
        .filter(|f| f.id == 0x031 && f.data.len() == 8)
        .filter(|f| f.data[6] & 0x0F == code && f.data[6] >> 4 == 2)
        .count();
    r.check(
        running >= 40,
        format!("corrupt-upload: {running} actuator frames from {last} after the refusal"),
    );
    // Watchdog bound.
    check_watchdog(&mut r, "watchdog", &logs["watchdog"], WATCHDOG_BOUND_MS);

    // The monitor decodes live frames (the faulted node's telemetry and heartbeat).
    let monitored: Vec<&str> = console
        .lines()
        .filter(|l| l.starts_with("[monitor]"))
        .collect();
    let decoded = monitored
        .iter()
        .filter(|l| l.contains("node 1: Status("))
        .count();
    r.check(
        decoded >= 5 && monitored.iter().all(|l| !l.contains("not NeuroCAN")),
        format!(
            "monitor: {} frames shown, {decoded} decoded status frames",
            monitored.len()
        ),
    );
    // Real time.
    let latency = fields_of(console, "[plant-rt] LATENCY");
    r.check(
        latency
            .as_ref()
            .is_some_and(|l| number(l, "answered").unwrap_or(0.0) > 0.0),
        format!("real-time: the plant got answers at 100 Hz: {latency:?}"),
    );
    // Figures.
    let mut f = String::new();
    let (plain, worst) = frame_bits(8);
    let _ = writeln!(f, "figures (classic CAN, 8-byte frames: {plain} bits without stuffing, {worst} worst case; 500 kbit/s):");
    for (file, crc) in &trained.files {
        let _ = writeln!(f, "  uploaded {file}: CRC {crc}");
    }
    let mut seen = Vec::new();
    for (role, u) in &uploads {
        if seen.contains(role) {
            continue;
        }
        seen.push(role.clone());
        let bytes = number(u, "bytes")? as usize;
        let data = number(u, "data_frames")?;
        let flow = number(u, "flow_frames")?;
        // begin + its status + the end status, all 8 bytes.
        let total = data + flow + 3.0;
        let bound = isotp_data_frames(bytes) as f64 + 1.0;
        let _ = writeln!(
            f,
            "  upload {role}: {bytes} B, {data} data + {flow} flow + 3 control = {total} frames: {:.2}-{:.2} ms at 500 kbit/s; ISO-TP lower bound {bound} frames = {:.2}-{:.2} ms; measured in the guest {:.1} ms",
            total * plain / BIT_RATE * 1e3,
            total * worst / BIT_RATE * 1e3,
            bound * plain / BIT_RATE * 1e3,
            bound * worst / BIT_RATE * 1e3,
            number(u, "seconds")? * 1e3,
        );
    }
    let lockstep_rate = median(&mut guest_rates);
    let _ = writeln!(
        f,
        "  lockstep closed loop over vcan in the guest: median {lockstep_rate:.0} steps/s over {} runs, candump and neurocan record reading every frame, wakeup preemption off (in-process bus on the host: median {:.0} steps/s)",
        guest_rates.len(),
        median(&mut local_rates)
    );
    let mut quiet_rate = None;
    match (
        fields_of(console, "[plant-quiet] METRICS"),
        fields_of(console, "[plant-quiet-preempt] METRICS"),
    ) {
        (Some(quiet), Some(preempt)) => {
            let rate = number(&quiet, "steps_per_s")?;
            quiet_rate = Some(rate);
            let _ = writeln!(
                f,
                "  lockstep with nothing else reading the bus (plant-quiet, {last} servo, wakeup preemption off): {rate:.0} steps/s; the same with wakeup preemption on (plant-quiet-preempt): {:.0} steps/s",
                number(&preempt, "steps_per_s")?
            );
        }
        _ => r.check(
            false,
            "plant-quiet, plant-quiet-preempt: no METRICS line".into(),
        ),
    }
    report_round_trips(console, quiet_rate, &mut f, &mut r)?;
    check_preemption(console, &mut r);
    if let Some(l) = &latency {
        let _ = writeln!(
            f,
            "  real time at 100 Hz over vcan ({last}): {}",
            latency_figures(l)
        );
    }
    // The real-time loop at 0, 1 and 2 samples of sensor delay: figures, not checks (a law
    // designed without a delay predictor may rightly fall with a delay).
    for (d, step) in [(0, "plant-rt"), (1, "plant-rt-d1"), (2, "plant-rt-d2")] {
        if let Some(m) = fields_of(console, &format!("[{step}] METRICS")) {
            let get = |k: &str| m.get(k).map_or("?", String::as_str);
            let _ = writeln!(
                f,
                "  real time, {d} sample(s) of delay ({last}, setpoint): stayed up {}, settling {} s, final |beta| {} rad, lost {}",
                get("stayed_up"),
                get("settling_s"),
                get("final_abs_beta"),
                get("lost"),
            );
        }
    }
    if let Some(p2) = fields_of(console, "[plant2] METRICS") {
        let _ = writeln!(
            f,
            "  corrupt-upload: 1 upload refused (code 8), {} sensor frames resent in the following run",
            number(&p2, "lost")?
        );
    }
    stack::judge(
        console,
        trained,
        &logs["isotp"],
        &dumps,
        &local_dumps,
        &mut r,
        &mut f,
    );
    r.lines.push(f);
    Ok(VcanResult {
        report: r,
        fw_sim_torques: dumps,
        lockstep_rate,
    })
}

/// `key=value` pairs of the first console line starting with `prefix`.
fn fields_of(console: &str, prefix: &str) -> Option<HashMap<String, String>> {
    fields(console, prefix)
}

pub fn run(args: HilArgs) -> Result<()> {
    let start = Instant::now();
    let root = root();
    let hil = root.join("target/hil");
    std::fs::create_dir_all(&hil)?;
    let boots = if args.boot.is_empty() {
        vec![Boot::Vcan, Boot::M4, Boot::Rig]
    } else {
        args.boot.clone()
    };
    let host = build_host()?;
    let trained = read_trained(&artefacts(&host)?)?;
    let node_elf = if boots.contains(&Boot::M4) {
        Some(m4::node_image()?)
    } else {
        None
    };
    let binaries = [
        host.fw_sim.clone(),
        host.neurocan.clone(),
        PathBuf::from("/usr/bin/candump"),
        PathBuf::from("/usr/bin/cangen"),
        PathBuf::from("/usr/bin/slcand"),
        PathBuf::from("/usr/bin/isotpsend"),
        PathBuf::from("/usr/bin/isotpsniffer"),
        PathBuf::from("/usr/bin/tmux"),
    ];
    for b in &binaries {
        ensure!(
            b.exists(),
            "{}: missing (build it, or install can-utils)",
            b.display()
        );
    }
    let (vmlinuz, modules) = kernel(&hil)?;
    let prepared = if boots.contains(&Boot::Rig) {
        Some(rig::prepare(&hil, &host.neurocan)?)
    } else {
        None
    };
    let initrd = initramfs(
        &hil,
        &modules,
        &binaries,
        &trained,
        prepared.as_ref().map(|p| p.guest_dir.as_path()),
    )?;
    let mut failures = Vec::new();
    let mut warnings: Vec<String> = Vec::new();
    let mut times = Vec::new();
    let mut vcan = None;
    let mut figure_lines: Vec<String> = Vec::new();
    if boots.contains(&Boot::Vcan) {
        let booted = Instant::now();
        let console = boot(&vmlinuz, &initrd, args.timeout)?;
        times.push(format!(
            "vcan guest {:.1} s",
            booted.elapsed().as_secs_f64()
        ));
        std::fs::write(hil.join("console.log"), &console)?;
        let result = judge(&console, &hil, &host.neurocan, &trained)
            .with_context(|| format!("console saved in {}", hil.join("console.log").display()))?;
        println!("vcan boot (fw-sim on vcan0):");
        for line in &result.report.lines {
            println!("{line}");
        }
        failures.extend(result.report.failures.iter().cloned());
        warnings.extend(result.report.warnings.iter().cloned());
        figure_lines.extend(result.report.lines.iter().cloned());
        vcan = Some(result);
    }
    if let Some(elf) = &node_elf {
        let outcome = m4::boot(&hil, &vmlinuz, &initrd, elf, args.timeout)?;
        times.push(format!("Cortex-M4 guest {:.1} s", outcome.guest_secs));
        let console_path = hil.join("console-m4.log");
        std::fs::write(&console_path, &outcome.console)?;
        let fw_sim = vcan.as_ref().map(|v| (&v.fw_sim_torques, v.lockstep_rate));
        let report = m4::judge(&outcome, &hil, &host.neurocan, &trained, fw_sim)
            .with_context(|| format!("console saved in {}", console_path.display()))?;
        println!("Cortex-M4 boot (firmware/qemu's node image on slcan0):");
        for line in &report.lines {
            println!("{line}");
        }
        failures.extend(report.failures);
        warnings.extend(report.warnings);
        figure_lines.extend(report.lines);
    }
    if let Some(prepared) = &prepared {
        let (console, secs) = rig::boot(&vmlinuz, &initrd, args.timeout.max(2400))?;
        times.push(format!("rig guest {secs:.1} s"));
        let console_path = hil.join("console-rig.log");
        std::fs::write(&console_path, &console)?;
        let report = rig::judge(&console, &host.neurocan, prepared)
            .with_context(|| format!("console saved in {}", console_path.display()))?;
        println!(
            "rig boot (issue 22's cycle on vcan0 against {}):",
            prepared
                .rigs
                .iter()
                .map(|r| format!("tests/rigs/{}", r.spec.file))
                .collect::<Vec<_>>()
                .join(" and ")
        );
        for line in &report.lines {
            println!("{line}");
        }
        failures.extend(report.failures);
        warnings.extend(report.warnings);
    }
    // `cargo xtask bench --vcan` reads the figures from here.
    std::fs::write(hil.join("figures.txt"), figure_lines.join("\n"))?;
    println!(
        "hil: trained folder {}, {}, tier {:.1} s; consoles and logs in {}",
        trained.dir.display(),
        times.join(", "),
        start.elapsed().as_secs_f64(),
        hil.display()
    );
    for w in &warnings {
        eprintln!("WARNING: hil: {w}");
    }
    if !failures.is_empty() {
        bail!(
            "{} hil check(s) failed: {}",
            failures.len(),
            failures.join("; ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wakeup_preemption_is_read_per_scenario() {
        let console = "HIL-SCHED round-trip NO_WAKEUP_PREEMPTION\n\
                       HIL-SCHED quiet-preempt WAKEUP_PREEMPTION\n\
                       HIL-SCHED end unknown\n";
        assert_eq!(wakeup_preemption(console, "round-trip"), Some(false));
        assert_eq!(wakeup_preemption(console, "quiet-preempt"), Some(true));
        assert_eq!(wakeup_preemption(console, "end"), None);
        assert_eq!(wakeup_preemption(console, "four-nodes"), None);
        let mut r = Report::new();
        check_preemption(console, &mut r);
        assert!(r.failures.is_empty(), "{:?}", r.failures);
        assert_eq!(r.warnings.len(), 1, "four-nodes and end unknown: one WARN");
        let mut r = Report::new();
        check_preemption("HIL-SCHED round-trip WAKEUP_PREEMPTION\n", &mut r);
        assert_eq!(r.failures.len(), 1, "on where it must be off fails");
    }

    #[test]
    fn round_trips_are_reported_per_layout_and_against_the_quiet_step() {
        let console = "[round-trip-one-thread] ROUNDTRIP layout=one-thread round_trips=3000 seconds=0.3 per_s=10000.0 us_each=100.0\n\
                       [round-trip-two-threads] ROUNDTRIP layout=two-threads round_trips=3000 seconds=0.6 per_s=5000.0 us_each=200.0\n\
                       [round-trip-two-processes] ROUNDTRIP layout=two-processes round_trips=3000 seconds=2.4 per_s=1250.0 us_each=800.0\n";
        let (mut f, mut r) = (String::new(), Report::new());
        report_round_trips(console, Some(1000.0), &mut f, &mut r).unwrap();
        assert!(r.failures.is_empty(), "{:?}", r.failures);
        assert!(f.contains("two-processes 1250/s (800 µs)"), "{f}");
        // 1000 steps/s is 1000 µs a step, 200 µs above the two-process round trip.
        assert!(f.contains("takes 1000 µs, 200 µs more"), "{f}");
        let missing = console.lines().take(2).collect::<Vec<_>>().join("\n");
        let (mut f, mut r) = (String::new(), Report::new());
        report_round_trips(&missing, Some(1000.0), &mut f, &mut r).unwrap();
        assert_eq!(r.failures.len(), 1, "a layout that did not run fails");
        assert!(!f.contains("takes"), "no floor, no comparison: {f}");
    }

    #[test]
    fn captures_agree_only_frame_for_frame_up_to_a_telemetry_tail() {
        let frame = |id: u16, b: u8| (id, vec![b]);
        let both = vec![frame(0x21, 1), frame(0x31, 2), frame(0x71, 3)];
        let mut longer = both.clone();
        longer.extend([frame(0x71, 4), frame(0x81, 5), frame(0xA1, 6)]);
        assert_eq!(same_capture(&both, &both), Some(0));
        assert_eq!(same_capture(&both, &longer), Some(3));
        assert_eq!(same_capture(&longer, &both), Some(3));
        // A control frame after the other stopped, a lost frame inside, or nothing at all.
        let mut control_tail = both.clone();
        control_tail.push(frame(0x31, 7));
        assert_eq!(same_capture(&both, &control_tail), None);
        let lost = vec![frame(0x21, 1), frame(0x71, 3), frame(0x71, 4)];
        assert_eq!(same_capture(&lost, &longer), None);
        assert_eq!(same_capture(&[], &[]), None);
    }

    fn words(w: &[&str]) -> Vec<String> {
        w.iter().map(|s| (*s).to_owned()).collect()
    }

    #[test]
    fn torques_must_be_equal_in_every_bit() {
        let mut r = Report::new();
        let want = words(&["3f800000", "bf800000"]);
        check_torques(&mut r, "same".into(), &want, &want);
        check_torques(
            &mut r,
            "one bit".into(),
            &words(&["3f800000", "bf800001"]),
            &want,
        );
        check_torques(&mut r, "none".into(), &[], &[]);
        check_torques(&mut r, "short".into(), &want[..1], &want);
        assert_eq!(r.failures.len(), 3, "{:?}", r.failures);
        assert!(r.failures[0].contains("first difference at step 1: bf800001 vs bf800000"));
    }

    #[test]
    fn an_uploaded_model_is_checked_against_the_deployments_model() {
        let trained = Trained {
            dir: PathBuf::new(),
            laws: words(&["pd"]),
            files: vec![
                ("controller-pd.ncan".into(), "0x00000001".into()),
                ("identifier_upright.ncan".into(), "0x00000002".into()),
            ],
            model: Some("identifier_upright.ncan".into()),
        };
        let line =
            |role: &str, crc: &str| format!("[deploy-pd] UPLOAD file=f role={role} crc={crc}");
        let mut r = Report::new();
        let console = [
            line("model", "0x00000002"),
            line("controller", "0x00000001"),
        ]
        .join("\n");
        let uploads = check_uploads(&console, |law| format!("deploy-{law}"), &trained, &mut r);
        assert_eq!(uploads.len(), 2);
        assert!(r.failures.is_empty(), "{:?}", r.failures);
        // The controller's CRC where the model's belongs fails.
        let console = line("model", "0x00000001");
        check_uploads(&console, |law| format!("deploy-{law}"), &trained, &mut r);
        assert_eq!(r.failures.len(), 1, "{:?}", r.failures);
        assert!(r.failures[0].contains("identifier_upright.ncan"));
    }

    fn frame(time: f64, id: u16, data: &[u8]) -> Logged {
        Logged {
            time,
            id,
            data: data.to_vec(),
        }
    }

    fn sensor(time: f64, seq: u8) -> Logged {
        frame(time, 0x021, &[0, 0, 0, 0, 0, 0, 0, seq])
    }

    fn trip(time: f64, seq: u8) -> Logged {
        frame(time, 0x031, &[0, 0, 0, 0, seq, 0x30, 0x44, 0])
    }

    #[test]
    fn the_watchdog_is_timed_from_the_sensor_frame_it_had_last() {
        // Sensor 6 reached the guest after the node had tripped on sensor 5's age.
        let late = [sensor(0.0, 5), sensor(0.060, 6), trip(0.075, 5)];
        let mut r = Report::new();
        check_watchdog(&mut r, "late", &late, 50.0);
        assert!(r.failures.is_empty(), "{:?}", r.failures);
        let early = [sensor(0.0, 5), trip(0.030, 5)];
        check_watchdog(&mut r, "early", &early, 50.0);
        let tardy = [sensor(0.0, 5), trip(0.2, 5)];
        check_watchdog(&mut r, "tardy", &tardy, 50.0);
        check_watchdog(&mut r, "none", &[sensor(0.0, 5)], 50.0);
        let torque = [
            sensor(0.0, 5),
            frame(0.075, 0x031, &[1, 0, 0, 0, 5, 0x30, 0x44, 0]),
        ];
        check_watchdog(&mut r, "torque", &torque, 50.0);
        assert_eq!(r.failures.len(), 4, "{:?}", r.failures);
    }

    fn answer(time: f64, seq: u8) -> Logged {
        frame(time, 0x031, &[1, 0, 0, 0, seq, 0x20, 0x44, 0])
    }

    #[test]
    fn the_watchdog_is_late_only_counted_from_the_nodes_answer() {
        // The link delayed sensor 5 by 120 ms on its way to the node (its answer came back
        // 125 ms after it was sent): the trip 50 ms after that answer is on time.
        let slow_link = [sensor(0.0, 5), answer(0.125, 5), trip(0.175, 5)];
        let mut r = Report::new();
        check_watchdog(&mut r, "slow link", &slow_link, 50.0);
        assert!(r.failures.is_empty(), "{:?}", r.failures);
        // Counted from the answer it is still too late, and never early from the sensor.
        let tardy = [sensor(0.0, 5), answer(0.002, 5), trip(0.2, 5)];
        check_watchdog(&mut r, "tardy", &tardy, 50.0);
        let early = [sensor(0.0, 5), answer(0.001, 5), trip(0.040, 5)];
        check_watchdog(&mut r, "early", &early, 50.0);
        // An answer to another frame does not count.
        let other = [sensor(0.0, 5), answer(0.125, 4), trip(0.175, 5)];
        check_watchdog(&mut r, "other", &other, 50.0);
        assert_eq!(r.failures.len(), 3, "{:?}", r.failures);
    }
}
