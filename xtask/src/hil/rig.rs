//! The rig boot of `cargo xtask hil`: issue 22's cycle over the guest kernel's vcan0, against
//! rig plants whose parameters no design step reads.
//!
//! Two rigs ([`RIGS`]), in turn on the same node: the QUBE (`tests/rigs/qube-heavy.toml`:
//! pendulum +15 %, arm friction ×2, winding resistance +8 %, and one extra sample of sensor
//! delay, declared in the configs' `[control]` because a parameter file cannot hold it) and a
//! worn thesis-lab rig (`tests/rigs/thesis-lab-worn.toml`: pendulum +10 %, arm friction
//! +50 %, hinge friction ×2). On the host, [`prepare`] writes each rig's bootstrap data with
//! `tests/rigs/bootstrap.sh` and trains design-0 from them and the oracle design from the
//! rig's true equations. The guest (`xtask/guest/rig`) runs fw-sim and, per rig, `neurocan
//! cycle --from design-0`, answers each record run with `neurocan plant --params` on the rig,
//! and then runs setpoint and servo from 15° of design-0's and design-1's LQR and
//! NCTC+LQR-arm on the rig.
//!
//! Checks, per rig: every guest step passed; the cycle recorded [`RUNS`] excited runs and
//! printed design-1's CRCs, which differ from design-0's in both nets and the LQR file. The
//! issue's goals (the servo run stays up, each figure within 10 % of the oracle's, arm drift
//! below 0.1 rad/s) are printed as a table with each shortfall named (`SHORT`): goals
//! reported, not checks, because this boot is one draw of the guest's timing and seeds;
//! `host/tests/rig_cycle.rs` asserts them on the in-process bus over several seeds.
//!
//! The boot ends with the scope scenario ([`super::scope`]), here because this boot runs
//! QEMU's `max` CPU, which the snapshot's plotting needs.
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{ensure, Context, Result};

use super::{check_finished, check_steps, fields, number, qemu_x86, Report};
use crate::util::{display, exec, root};

/// Record runs of each rig's cycle.
pub const RUNS: u32 = 10;

/// A rig of the boot.
#[derive(Clone, Copy, Debug)]
pub struct RigSpec {
    /// The guest folder's name (`/rig/NAME`) and the steps' infix.
    pub name: &'static str,
    /// The parameter file under `tests/rigs`.
    pub file: &'static str,
    /// Extra samples of sensor delay in the rig's loop.
    pub delay: u8,
    /// The cycle's excitation amplitude, in the plant input's unit (V or N·m).
    pub amplitude: f32,
}

/// The boot's rigs: the amplitudes and delays of `host/tests/common/rig.rs`.
pub const RIGS: [RigSpec; 2] = [
    RigSpec {
        name: "qube",
        file: "qube-heavy.toml",
        delay: 1,
        amplitude: 4.0,
    },
    RigSpec {
        name: "thesis-lab",
        file: "thesis-lab-worn.toml",
        delay: 0,
        amplitude: 6.0,
    },
];

/// The designs and laws the guest runs on the rig.
const DESIGNS: [&str; 2] = ["design-0", "design-1"];
const LAWS: [&str; 2] = ["lqr", "nctc-arm"];

/// One rig made ready: its oracle design (host only) and parameter file.
pub struct PreparedRig {
    pub spec: RigSpec,
    pub oracle: PathBuf,
    pub rig: PathBuf,
}

/// The guest's `/rig` folder, and each rig made ready.
pub struct Prepared {
    pub guest_dir: PathBuf,
    pub rigs: Vec<PreparedRig>,
}

/// Write each rig's bootstrap data, design-0 and oracle under `hil/rig`.
pub fn prepare(hil: &Path, neurocan: &Path) -> Result<Prepared> {
    let work = hil.join("rig");
    let _ = std::fs::remove_dir_all(&work);
    let guest_dir = work.join("guest");
    let mut rigs = Vec::new();
    for spec in RIGS {
        let dir = guest_dir.join(spec.name);
        let rig = root().join("tests/rigs").join(spec.file);
        exec(
            Command::new("bash")
                .arg(root().join("tests/rigs/bootstrap.sh"))
                .arg(&rig)
                .arg(&dir)
                .env("NEUROCAN", neurocan)
                .env("DELAY", spec.delay.to_string()),
        )?;
        let oracle = work.join(format!("oracle-{}", spec.name));
        for (config, out) in [
            (dir.join("bootstrap.toml"), dir.join("design-0")),
            (dir.join("oracle.toml"), oracle.clone()),
        ] {
            exec(
                Command::new(neurocan)
                    .args(["train", "--quiet", "--config"])
                    .arg(&config)
                    .arg("--out")
                    .arg(&out),
            )?;
        }
        std::fs::write(dir.join("runs"), format!("{RUNS}\n"))?;
        std::fs::write(dir.join("delay"), format!("{}\n", spec.delay))?;
        std::fs::write(dir.join("amplitude"), format!("{}\n", spec.amplitude))?;
        rigs.push(PreparedRig { spec, oracle, rig });
    }
    let names: Vec<&str> = RIGS.iter().map(|r| r.name).collect();
    std::fs::write(guest_dir.join("rigs"), format!("{}\n", names.join(" ")))?;
    Ok(Prepared { guest_dir, rigs })
}

/// Boot the guest on the rig scenario; the console.
pub fn boot(vmlinuz: &Path, initrd: &Path, timeout: u64) -> Result<(String, f64)> {
    let mut cmd = qemu_x86(vmlinuz, initrd, timeout, "neurocan.hil=rig");
    // Training in the guest: on QEMU's default qemu64 CPU, `neurocan train` died of an
    // illegal instruction after the first plot; `max` is every feature TCG emulates.
    // One vCPU: with two (-smp 2, one host thread each) the trainings took 490 and 474 s
    // in CI against 523 and 399 s on one, on a run whose other guests were a third faster;
    // the training's parallel part is small (1.27x on two host threads) and TCG pays for
    // the second vCPU.
    cmd.args(["-cpu", "max"]);
    eprintln!("$ {}", display(&cmd));
    let started = Instant::now();
    let out = cmd.output().context("cannot start qemu-system-x86_64")?;
    if out.status.code() == Some(124) {
        eprintln!("rig guest killed after {timeout} s");
    }
    Ok((
        String::from_utf8_lossy(&out.stdout).replace('\r', ""),
        started.elapsed().as_secs_f64(),
    ))
}

/// One closed loop's figures on the rig.
struct Figures {
    settling: Option<f64>,
    drift: f64,
    stayed_up: bool,
    servo_rms: f64,
}

impl Figures {
    fn from(setpoint: &HashMap<String, String>, servo: &HashMap<String, String>) -> Result<Self> {
        Ok(Self {
            settling: setpoint.get("settling_s").and_then(|s| s.parse().ok()),
            drift: number(setpoint, "arm_drift")?,
            stayed_up: servo.get("stayed_up").map(String::as_str) == Some("true"),
            servo_rms: number(servo, "rms_error_deg")?,
        })
    }

    fn row(&self, design: &str, law: &str) -> String {
        format!(
            "  | {design} | {law} | {} | {:.3} | {} | {:.2} |",
            self.settling
                .map_or("never".to_owned(), |s| format!("{s:.2}")),
            self.drift,
            if self.stayed_up { "up" } else { "falls" },
            self.servo_rms
        )
    }

    /// The goals against the oracle's figures: each shortfall named.
    fn shortfalls(&self, oracle: &Figures) -> Vec<String> {
        let mut short = Vec::new();
        match (self.settling, oracle.settling) {
            (Some(s), Some(o)) if s > 1.1 * o => short.push(format!(
                "settling {s:.2} s > 110 % of the oracle's {o:.2} s"
            )),
            (None, Some(_)) => short.push("never settles".into()),
            _ => {}
        }
        if self.drift >= 0.1 {
            short.push(format!("arm drift {:.3} rad/s ≥ 0.1", self.drift));
        }
        if !self.stayed_up {
            short.push("falls in the servo run".into());
        } else if self.servo_rms > 1.1 * oracle.servo_rms {
            short.push(format!(
                "servo RMS {:.2}° > 110 % of the oracle's {:.2}°",
                self.servo_rms, oracle.servo_rms
            ));
        }
        short
    }
}

/// The oracle's figures: `neurocan scenario --rig` on the host (the same plant and delay).
fn oracle_figures(neurocan: &Path, prepared: &PreparedRig, law: &str) -> Result<Figures> {
    let mut metrics = Vec::new();
    for experiment in ["setpoint", "servo"] {
        let mut cmd = Command::new(neurocan);
        cmd.args(["scenario", "--law", law, "--experiment", experiment])
            .args([
                "--start-deg",
                "15",
                "--delay",
                &prepared.spec.delay.to_string(),
            ])
            .arg("--dir")
            .arg(&prepared.oracle)
            .arg("--rig")
            .arg(&prepared.rig);
        let out = cmd
            .output()
            .with_context(|| format!("cannot start {}", display(&cmd)))?;
        let stdout = String::from_utf8_lossy(&out.stdout);
        metrics.push(
            fields(&stdout, "METRICS")
                .with_context(|| format!("{}: no METRICS line", display(&cmd)))?,
        );
    }
    Figures::from(&metrics[0], &metrics[1])
}

/// Judge the rig boot's console: every rig's section.
pub fn judge(console: &str, neurocan: &Path, prepared: &Prepared) -> Result<Report> {
    check_finished(console, "HIL-SCHED rig", "the rig cycle")?;
    let mut r = Report::new();
    check_steps(console, &[], &mut r);
    for rig in &prepared.rigs {
        judge_rig(console, neurocan, rig, &mut r)?;
    }
    super::scope::judge(console, &mut r);
    Ok(r)
}

/// One rig's cycle and figures out of the console.
fn judge_rig(console: &str, neurocan: &Path, prepared: &PreparedRig, r: &mut Report) -> Result<()> {
    let name = prepared.spec.name;
    let cycle = format!("[rig-{name}-cycle]");
    let runs = console
        .lines()
        .filter(|l| l.starts_with(&format!("{cycle} CYCLE-RUN cycle=1")))
        .filter(|l| fields(l, &cycle).is_some_and(|f| f.get("excited").is_some_and(|e| e != "0")))
        .count();
    r.check(
        runs == RUNS as usize,
        format!("{name}: the cycle recorded {runs} of {RUNS} excited closed-loop runs over vcan0"),
    );
    let design = |k: usize| fields(console, &format!("{cycle} DESIGN {k} "));
    let (d0, d1) = (design(0), design(1));
    ensure!(
        d0.is_some() && d1.is_some(),
        "the {name} cycle printed no DESIGN line for design-0 and design-1; console tail:\n{}",
        super::tail(console)
    );
    let (d0, d1) = (d0.unwrap_or_default(), d1.unwrap_or_default());
    let crcs = |d: &HashMap<String, String>| {
        ["n_u", "n_cr", "lqr", "nctc-arm"]
            .iter()
            .map(|k| format!("{k}={}", d.get(*k).map_or("?", String::as_str)))
            .collect::<Vec<_>>()
            .join(" ")
    };
    if let Some(seconds) = console
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{cycle} CYCLE-TRAINED design-1 seconds=")))
    {
        r.lines.push(format!(
            "  {name}: design-1 trained in the guest in {seconds} s"
        ));
    }
    r.lines.push(format!("  {name} design-0 {}", crcs(&d0)));
    r.lines.push(format!("  {name} design-1 {}", crcs(&d1)));
    for key in ["n_u", "n_cr", "lqr"] {
        r.check(
            d0.contains_key(key) && d0.get(key) != d1.get(key),
            format!(
                "{name}: design-1's {key} differs from design-0's (identified from the closed-loop logs)"
            ),
        );
    }
    r.lines.push(format!(
        "  on the rig ({}, {} extra sample(s) of delay), from 15°:",
        prepared.spec.file, prepared.spec.delay
    ));
    r.lines.push(
        "  | design | law | setpoint settling (s) | arm drift (rad/s) | servo | servo RMS (°) |"
            .into(),
    );
    r.lines.push("  |---|---|---|---|---|---|".into());
    let mut after = HashMap::new();
    for design in DESIGNS {
        for law in LAWS {
            let metrics = |experiment: &str| {
                fields(
                    console,
                    &format!("[rig-{name}-{design}-{law}-{experiment}] METRICS"),
                )
                .with_context(|| format!("no METRICS of {name} {design} {law} {experiment}"))
            };
            let figures = Figures::from(&metrics("setpoint")?, &metrics("servo")?)?;
            r.lines.push(figures.row(design, law));
            if design == "design-1" {
                after.insert(law, figures);
            }
        }
    }
    let mut oracle = HashMap::new();
    for law in LAWS {
        let figures = oracle_figures(neurocan, prepared, law)?;
        r.lines.push(figures.row("oracle (host)", law));
        oracle.insert(law, figures);
    }
    for law in LAWS {
        let short = after[law].shortfalls(&oracle[law]);
        if short.is_empty() {
            r.lines.push(format!(
                "  goal met: {name} design-1 {law} within 10 % of the oracle, drift < 0.1"
            ));
        } else {
            r.lines.push(format!(
                "  SHORT of issue 22's goal: {name} design-1 {law}: {}",
                short.join(", ")
            ));
        }
    }
    Ok(())
}
