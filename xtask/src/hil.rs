//! `cargo xtask hil`: vcan hardware-in-the-loop scenarios in a QEMU Linux guest, on the
//! artefacts of a real training run.
//!
//! This machine's kernel has no CAN, so the tier boots Debian's own kernel (downloaded with
//! `apt-get download`, unpacked with `dpkg -x`, never installed; cached in `target/hil/`)
//! under `qemu-system-x86_64 -accel tcg` with an initramfs holding busybox, the CAN modules
//! (`can`, `can-dev`, `can-raw`, `vcan`, in that order), `fw-sim`, `neurocan`, `candump`, their
//! shared libraries, and the trained folder ([`crate::trained::artefacts`]: `out/` when it is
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
//! - **real-time**: the last controller at 100 Hz, one sensor frame per period: the
//!   sensor-to-actuator latency over vcan (p50, p99, max) and the deadline misses (printed).
//! - **corrupt-upload**: a corrupted net is refused with the CRC error code, commit finds
//!   nothing staged, the active n_u keeps its CRC and the controller keeps running.
//! - **watchdog**: the plant (real time) stops; fw-sim must send zero torque with the
//!   watchdog flag after its bound (5 periods) and within [`WATCHDOG_SLACK_MS`] of it.
//!
//! The tier fails if the guest does not boot, does not finish within the timeout, or any
//! check fails. It prints the figures: upload frames and bus time at 500 kbit/s against the
//! ISO-TP lower bound, lockstep steps per second in the guest, latency, frames lost.
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{bail, ensure, Context, Result};
use clap::Args;

use crate::trained::{artefacts, build_host};
use crate::util::{display, exec, root};

/// How late after its bound the watchdog frame may come: fw-sim polls every 1 ms, but the
/// TCG guest shares two host cores with builds (measured 2-13 ms late).
const WATCHDOG_SLACK_MS: f64 = 100.0;
/// The watchdog bound of fw-sim's default configuration: 5 periods of 10 ms.
const WATCHDOG_BOUND_MS: f64 = 50.0;
/// Nominal bit rate for the bus-time figures.
const BIT_RATE: f64 = 500_000.0;

#[derive(Debug, Args)]
pub struct HilArgs {
    /// Seconds before the guest is killed.
    #[arg(long, default_value_t = 300)]
    timeout: u64,
}

impl Default for HilArgs {
    fn default() -> Self {
        Self { timeout: 300 }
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
    })
}

fn initramfs(
    hil: &Path,
    modules: &Path,
    binaries: &[PathBuf],
    trained: &Trained,
) -> Result<PathBuf> {
    let stage = hil.join("initramfs");
    let _ = std::fs::remove_dir_all(&stage);
    std::fs::create_dir_all(&stage)?;
    copy_into(&stage, Path::new("/bin/busybox"), "/bin/busybox")
        .context("busybox-static is needed (`cargo xtask setup`)")?;
    copy_into(&stage, &root().join("xtask/guest/init"), "/init")?;
    for (name, path) in [
        ("can", "kernel/net/can/can.ko"),
        ("can-dev", "kernel/drivers/net/can/dev/can-dev.ko"),
        ("can-raw", "kernel/net/can/can-raw.ko"),
        ("vcan", "kernel/drivers/net/can/vcan.ko"),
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

fn boot(vmlinuz: &Path, initrd: &Path, timeout: u64) -> Result<String> {
    let mut cmd = Command::new("timeout");
    cmd.arg(timeout.to_string())
        .arg("qemu-system-x86_64")
        .args(["-accel", "tcg", "-m", "512", "-nographic", "-no-reboot"])
        .arg("-kernel")
        .arg(vmlinuz)
        .arg("-initrd")
        .arg(initrd)
        .args(["-append", "console=ttyS0 quiet panic=-1"])
        .stdin(Stdio::null());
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
}

impl Report {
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

fn judge(console: &str, hil: &Path, neurocan: &Path, trained: &Trained) -> Result<Report> {
    let mut r = Report {
        lines: Vec::new(),
        failures: Vec::new(),
    };
    let tail: String = console
        .lines()
        .rev()
        .take(30)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect::<Vec<_>>()
        .join("\n");
    ensure!(
        console.contains("HIL-BOOT ok"),
        "the guest did not boot to vcan0; console tail:\n{tail}"
    );
    if let Some(l) = console.lines().find(|l| l.starts_with("HIL-FAIL")) {
        bail!("guest setup failed: {l}");
    }
    ensure!(
        console.contains("HIL-DONE"),
        "the guest did not finish its scenarios (timeout?); console tail:\n{tail}"
    );
    // Every tool's exit status.
    let must_fail = ["corrupt", "commit-nothing"];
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
    // Logs: out of the console, into files, checked against the DBC.
    let mut logs = HashMap::new();
    for name in ["closed-loop", "record", "corrupt-upload", "watchdog"] {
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
        logs.insert(name, parse_log(&text));
    }
    // `neurocan record` logged exactly what candump logged.
    let frames = |name: &str| -> Vec<(u16, Vec<u8>)> {
        logs[name].iter().map(|f| (f.id, f.data.clone())).collect()
    };
    let (dumped, recorded) = (frames("closed-loop"), frames("record"));
    r.check(
        dumped == recorded,
        format!(
            "record: neurocan record logged the same {} frames as candump ({} recorded)",
            dumped.len(),
            recorded.len()
        ),
    );
    // The uploaded files are the deployment's.
    let crc_of = |file: &str| {
        trained
            .files
            .iter()
            .find(|(f, _)| f == file)
            .map(|(_, c)| c.clone())
            .unwrap_or_default()
    };
    let mut uploads = Vec::new();
    for law in &trained.laws {
        for line in console
            .lines()
            .filter(|l| l.starts_with(&format!("[deploy-{law}] UPLOAD ")))
        {
            let Some(u) = fields(line, &format!("[deploy-{law}] UPLOAD")) else {
                continue;
            };
            let role = u.get("role").cloned().unwrap_or_default();
            let file = match role.as_str() {
                "n_u" => "n_u.ncan".to_owned(),
                "n_cr" => "n_cr.ncan".to_owned(),
                _ => format!("controller-{law}.ncan"),
            };
            let crc = u.get("crc").cloned().unwrap_or_default();
            r.check(
                crc == crc_of(&file),
                format!(
                    "deploy {law}: uploaded {file} with CRC {crc} (deployment.json: {})",
                    crc_of(&file)
                ),
            );
            uploads.push((role, u));
        }
    }
    // Every closed-loop run: guest torques = in-process torques, in-process = report row.
    let dumps = torque_dumps(console);
    let mut guest_rates = Vec::new();
    let mut local_rates = Vec::new();
    for law in &trained.laws {
        for experiment in ["setpoint", "servo"] {
            let name = format!("{law}-{experiment}");
            let guest = fields_of(console, &format!("[plant-{name}] METRICS"));
            let torques_path = hil.join(format!("{name}.torques"));
            let local = Command::new(neurocan)
                .args(["scenario", "--check-report", "--dir"])
                .arg(&trained.dir)
                .args(["--law", law, "--experiment", experiment, "--torques"])
                .arg(&torques_path)
                .output()
                .context("cannot run neurocan scenario")?;
            let stdout = String::from_utf8_lossy(&local.stdout);
            r.check(
                local.status.success(),
                format!(
                    "{name}: in-process run equals the report's row{}",
                    if local.status.success() {
                        String::new()
                    } else {
                        format!(": {}", String::from_utf8_lossy(&local.stderr).trim())
                    }
                ),
            );
            let local_torques: Vec<String> = std::fs::read_to_string(&torques_path)
                .unwrap_or_default()
                .lines()
                .map(str::to_owned)
                .collect();
            let guest_torques = dumps.get(&name).cloned().unwrap_or_default();
            let first = guest_torques
                .iter()
                .zip(&local_torques)
                .position(|(a, b)| a != b);
            r.check(
                !guest_torques.is_empty()
                    && guest_torques.len() == local_torques.len()
                    && first.is_none(),
                format!(
                    "{name}: vcan torques equal the in-process torques bit for bit ({} vs {} steps{})",
                    guest_torques.len(),
                    local_torques.len(),
                    first.map_or(String::new(), |k| format!(
                        ", first difference at step {k}: {} vs {}",
                        guest_torques[k], local_torques[k]
                    ))
                ),
            );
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
    let want = crc_of(&format!("controller-{last}.ncan"));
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
    let n_u = crc_of("n_u.ncan");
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
    let wd = &logs["watchdog"];
    let last_sensor = wd
        .iter()
        .filter(|f| f.id == 0x021)
        .map(|f| f.time)
        .fold(f64::NAN, f64::max);
    let tripped = wd.iter().find(|f| {
        f.id == 0x031 && f.time > last_sensor && f.data.get(5).is_some_and(|b| b & 0x10 != 0)
    });
    match tripped {
        Some(f) => {
            let gap_ms = (f.time - last_sensor) * 1000.0;
            let zero = f.data.get(..4) == Some(&[0, 0, 0, 0]);
            r.check(
                zero && gap_ms > WATCHDOG_BOUND_MS && gap_ms <= WATCHDOG_BOUND_MS + WATCHDOG_SLACK_MS,
                format!(
                    "watchdog: zero torque {gap_ms:.1} ms after the last sensor frame (bound {WATCHDOG_BOUND_MS} ms, slack {WATCHDOG_SLACK_MS} ms)"
                ),
            );
        }
        None => r.check(
            false,
            "watchdog: no zero-torque watchdog frame after the plant stopped".into(),
        ),
    }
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
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let _ = writeln!(
        f,
        "  lockstep closed loop over vcan in the guest: median {:.0} steps/s over {} runs (in-process bus on the host: median {:.0} steps/s)",
        median(&mut guest_rates),
        guest_rates.len(),
        median(&mut local_rates)
    );
    if let Some(l) = &latency {
        let _ = writeln!(
            f,
            "  real time at 100 Hz over vcan ({last}): sensor-to-actuator latency p50 {} us, p99 {} us, max {} us; {} deadline misses in {} periods",
            l.get("p50_us").map_or("?", String::as_str),
            l.get("p99_us").map_or("?", String::as_str),
            l.get("max_us").map_or("?", String::as_str),
            l.get("deadline_misses").map_or("?", String::as_str),
            number(l, "answered").unwrap_or(0.0) + number(l, "deadline_misses").unwrap_or(0.0),
        );
    }
    if let Some(p2) = fields_of(console, "[plant2] METRICS") {
        let _ = writeln!(
            f,
            "  corrupt-upload: 1 upload refused (code 8), {} sensor frames resent in the following run",
            number(&p2, "lost")?
        );
    }
    r.lines.push(f);
    Ok(r)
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
    let host = build_host()?;
    let trained = read_trained(&artefacts(&host)?)?;
    let binaries = [
        host.fw_sim.clone(),
        host.neurocan.clone(),
        PathBuf::from("/usr/bin/candump"),
    ];
    for b in &binaries {
        ensure!(
            b.exists(),
            "{}: missing (build it, or install can-utils)",
            b.display()
        );
    }
    let (vmlinuz, modules) = kernel(&hil)?;
    let initrd = initramfs(&hil, &modules, &binaries, &trained)?;
    let booted = Instant::now();
    let console = boot(&vmlinuz, &initrd, args.timeout)?;
    let guest_secs = booted.elapsed().as_secs_f64();
    std::fs::write(hil.join("console.log"), &console)?;
    let report = judge(&console, &hil, &host.neurocan, &trained)
        .with_context(|| format!("console saved in {}", hil.join("console.log").display()))?;
    for line in &report.lines {
        println!("{line}");
    }
    // `cargo xtask bench --vcan` reads the figures from here.
    std::fs::write(hil.join("figures.txt"), report.lines.join("\n"))?;
    println!(
        "hil: trained folder {}, guest {guest_secs:.1} s, tier {:.1} s; console and logs in {}",
        trained.dir.display(),
        start.elapsed().as_secs_f64(),
        hil.display()
    );
    if !report.failures.is_empty() {
        bail!(
            "{} hil check(s) failed: {}",
            report.failures.len(),
            report.failures.join("; ")
        );
    }
    Ok(())
}
