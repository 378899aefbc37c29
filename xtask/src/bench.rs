//! `cargo xtask bench`: every speed figure of the project in one table.
//!
//! - **Host** (criterion, `host/benches/{inference,lm}.rs`): one forward pass of the golden
//!   `Mlp<5,40,2>` and `Mlp<5,20,1>` with the default (minimax) and the exact kernel, one
//!   `tanh`, and one Levenberg–Marquardt epoch for 501 samples of a 5-40-2 net (the thesis'
//!   case) and for 1001 samples of a 5-100-2 net. The figures are criterion's mean estimates,
//!   read from `target/criterion/*/new/estimates.json`.
//! - **emlearn** (the C MLP of the `emlearn` Python package, compiled with `gcc -O3`): the
//!   same golden `Mlp<5,40,2>` and the same 64 inputs as the Rust forward bench, exported by
//!   `cargo run -p neurocan-host --example emlearn_net` into a C header; the harness is
//!   `host/benches/emlearn/bench.c`, which checks emlearn's outputs against Rust's before it
//!   times them. The ratio uses the Rust pass timed with the harness's own loop (the example's
//!   `--time`), before and after the C run, so both sides see the same load. emlearn is
//!   installed with pip if missing (`cargo xtask setup` does the same); if that fails the
//!   rows say why and the command fails at the end, loudly.
//! - **Cortex-M4** (QEMU, `cargo xtask qemu --skip-board`, which also checks every golden
//!   file): the instruction counts of `target/qemu/report.txt` (linear part per multiply-add,
//!   `tanh`, the NCTC step, the node's poll with NCTC).
//! - **vcan** (`--vcan`: `cargo xtask hil`, a QEMU x86 guest, minutes): the lockstep steps per
//!   second in the guest and the upload frames against the ISO-TP bound, from the tier's
//!   figures (`target/hil/figures.txt`).
//!
//! It prints one table (figure, target, measured, ratio = measured / target, met) and the
//! machine's load from `/proc/loadavg` before and after. It is not a test tier: nothing here
//! fails on a figure, only on a build or a golden mismatch. Timings on this 2-core machine move
//! with what else runs; read them with the load beside them.
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::util::{exec, root};

#[derive(Debug, Args, Default)]
pub struct BenchArgs {
    /// Leave out the host's criterion benches.
    #[arg(long)]
    skip_host: bool,
    /// Leave out the QEMU instruction counts.
    #[arg(long)]
    skip_qemu: bool,
    /// Also run the vcan guest (`cargo xtask hil`, several minutes) for steps per second.
    #[arg(long)]
    vcan: bool,
    /// Criterion's measurement time per bench, seconds.
    #[arg(long, default_value_t = 3)]
    measurement_time: u64,
}

/// Which way a target bounds its figure.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Bound {
    /// The figure must be at most the target.
    AtMost(f64),
    /// The figure must be at least the target.
    AtLeast(f64),
    /// Reported, no target.
    None,
}

/// One row of the table.
#[derive(Clone, Debug)]
struct Row {
    figure: String,
    unit: &'static str,
    bound: Bound,
    measured: Option<f64>,
    /// Why there is no figure, when `measured` is `None`.
    missing: String,
}

impl Row {
    fn new(figure: &str, unit: &'static str, bound: Bound, measured: Result<f64>) -> Self {
        let (measured, missing) = match measured {
            Ok(v) => (Some(v), String::new()),
            Err(e) => (None, format!("{e:#}")),
        };
        Self {
            figure: figure.to_owned(),
            unit,
            bound,
            measured,
            missing,
        }
    }
}

/// A number with at most `digits` decimals, thousands separated.
fn fmt_number(v: f64) -> String {
    let digits = if v.abs() >= 100.0 {
        0
    } else if v.abs() >= 10.0 {
        1
    } else {
        2
    };
    let text = format!("{v:.digits$}");
    let (int, frac) = text.split_once('.').unwrap_or((&text, ""));
    let (sign, int) = int.strip_prefix('-').map_or(("", int), |i| ("-", i));
    let mut grouped = String::new();
    for (k, c) in int.chars().enumerate() {
        if k > 0 && (int.len() - k) % 3 == 0 {
            grouped.push(',');
        }
        grouped.push(c);
    }
    if frac.is_empty() {
        format!("{sign}{grouped}")
    } else {
        format!("{sign}{grouped}.{frac}")
    }
}

fn table(rows: &[Row]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| figure | target | measured | ratio (measured / target) | met |"
    );
    let _ = writeln!(out, "| --- | --- | --- | --- | --- |");
    for row in rows {
        let target = match row.bound {
            Bound::AtMost(t) => format!("≤ {} {}", fmt_number(t), row.unit),
            Bound::AtLeast(t) => format!("≥ {} {}", fmt_number(t), row.unit),
            Bound::None => "—".to_owned(),
        };
        let (measured, ratio, met) = match row.measured {
            None => (format!("not measured: {}", row.missing), "—".into(), "—"),
            Some(m) => {
                let (ratio, met) = match row.bound {
                    Bound::AtMost(t) => {
                        (format!("{:.2}", m / t), if m <= t { "yes" } else { "no" })
                    }
                    Bound::AtLeast(t) => {
                        (format!("{:.2}", m / t), if m >= t { "yes" } else { "no" })
                    }
                    Bound::None => ("—".into(), "—"),
                };
                (format!("{} {}", fmt_number(m), row.unit), ratio, met)
            }
        };
        let _ = writeln!(
            out,
            "| {} | {target} | {measured} | {ratio} | {met} |",
            row.figure
        );
    }
    out
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.trim().to_owned())
        .unwrap_or_else(|e| format!("unreadable ({e})"))
}

/// Criterion's mean estimate (ns) of bench `id`: its directory under `target/criterion`,
/// `group/name` for a benchmark group, else the bench's name with every `/` written as `_`
/// (criterion's own spelling: `mlp_5_40_2/minimax` is stored as `mlp_5_40_2_minimax`).
fn criterion_mean_ns(id: &str) -> Result<f64> {
    let path = root()
        .join("target/criterion")
        .join(id)
        .join("new/estimates.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    json["mean"]["point_estimate"]
        .as_f64()
        .with_context(|| format!("{}: no mean.point_estimate", path.display()))
}

fn run_host(measurement_time: u64) -> Result<()> {
    let time = measurement_time.to_string();
    exec(crate::util::cargo().args([
        "bench",
        "--package",
        "neurocan-host",
        "--bench",
        "inference",
        "--bench",
        "lm",
        "--",
        "--warm-up-time",
        "1",
        "--measurement-time",
        &time,
    ]))
}

fn host_rows() -> Vec<Row> {
    let ns = |id: &str| criterion_mean_ns(id);
    let ms = |id: &str| criterion_mean_ns(id).map(|v| v / 1e6);
    vec![
        Row::new(
            "host `Mlp<5,40,2>` forward, minimax (default) kernel",
            "ns",
            Bound::None,
            ns("mlp_5_40_2_minimax"),
        ),
        Row::new(
            "host `Mlp<5,40,2>` forward, exact kernel",
            "ns",
            Bound::None,
            ns("mlp_5_40_2_exact"),
        ),
        Row::new(
            "host `Mlp<5,20,1>` forward, minimax kernel",
            "ns",
            Bound::None,
            ns("mlp_5_20_1_minimax"),
        ),
        Row::new(
            "host tanh, minimax kernel",
            "ns",
            Bound::None,
            ns("tanh_minimax"),
        ),
        Row::new(
            "host tanh, exact kernel",
            "ns",
            Bound::None,
            ns("tanh_exact"),
        ),
        Row::new(
            "host LM epoch, 501 samples, 5-40-2",
            "ms",
            Bound::AtMost(2.0),
            ms("lm_epoch_501x5-40-2"),
        ),
        Row::new(
            "  of which JᵀJ and Jᵀe",
            "ms",
            Bound::None,
            ms("normal_equations_501x5-40-2"),
        ),
        Row::new(
            "  of which damped Cholesky solve, 320 weights (faer, one trial)",
            "ms",
            Bound::None,
            ms("cholesky_320"),
        ),
        Row::new(
            "host LM epoch, 1001 samples, 5-100-2",
            "ms",
            Bound::None,
            ms("large/lm_epoch_1001x5-100-2"),
        ),
    ]
}

/// What the emlearn comparison measured: ns per forward, all with the same loop (64 inputs
/// in turn, median of 9 rounds of [`EMLEARN_PASSES`]), Rust timed before and after the C
/// harness so that the three runs share the machine's load.
struct EmlearnFigures {
    emlearn: f64,
    minimax: f64,
    exact: f64,
}

/// Passes per round of the emlearn comparison.
const EMLEARN_PASSES: &str = "1000000";

/// Run `cmd`, echo its output, fail on a failure; its stdout.
fn output(cmd: &mut std::process::Command) -> Result<String> {
    eprintln!("$ {}", crate::util::display(cmd));
    let out = cmd
        .output()
        .with_context(|| format!("cannot run {}", crate::util::display(cmd)))?;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    eprint!("{text}{}", String::from_utf8_lossy(&out.stderr));
    if !out.status.success() {
        bail!("{} failed ({})", crate::util::display(cmd), out.status);
    }
    Ok(text)
}

/// Export the golden net, build the emlearn harness with `gcc -O3`, time Rust, emlearn, Rust.
fn run_emlearn() -> Result<EmlearnFigures> {
    let include = crate::setup::emlearn_include_dir()?;
    let dir = root().join("target/emlearn");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let example = || {
        let mut cmd = crate::util::cargo();
        cmd.args([
            "run",
            "--quiet",
            "--release",
            "--package",
            "neurocan-host",
            "--example",
            "emlearn_net",
            "--",
        ]);
        cmd
    };
    exec(example().arg(dir.join("net.h")))?;
    let binary = dir.join("bench");
    exec(
        std::process::Command::new("gcc")
            .args(["-O3", "-o"])
            .arg(&binary)
            .arg("-I")
            .arg(&include)
            .arg("-I")
            .arg(&dir)
            .arg(root().join("host/benches/emlearn/bench.c"))
            .arg("-lm"),
    )?;
    let rust = || -> Result<(f64, f64)> {
        let text = output(example().args(["--time", EMLEARN_PASSES]))?;
        Ok((
            report_number(&text, "rust minimax ns per forward", "forward:")?,
            report_number(&text, "rust exact ns per forward", "forward:")?,
        ))
    };
    let before = rust()?;
    let text = output(std::process::Command::new(&binary).arg(EMLEARN_PASSES))?;
    let emlearn = report_number(&text, "emlearn ns per forward", "forward:")?;
    let after = rust()?;
    Ok(EmlearnFigures {
        emlearn,
        minimax: (before.0 + after.0) / 2.0,
        exact: (before.1 + after.1) / 2.0,
    })
}

fn emlearn_rows(figures: &Result<EmlearnFigures>) -> Vec<Row> {
    let get = |f: fn(&EmlearnFigures) -> f64| match figures {
        Ok(v) => Ok(f(v)),
        Err(e) => Err(anyhow::anyhow!("emlearn comparison SKIPPED: {e:#}")),
    };
    vec![
        Row::new(
            "emlearn C MLP 5-40-2 forward (gcc -O3, glibc `tanhf`), harness loop",
            "ns",
            Bound::None,
            get(|f| f.emlearn),
        ),
        Row::new(
            "host `Mlp<5,40,2>` forward, minimax kernel, same loop",
            "ns",
            Bound::None,
            get(|f| f.minimax),
        ),
        Row::new(
            "host `Mlp<5,40,2>` speed-up over emlearn, minimax (default) kernel",
            "×",
            Bound::AtLeast(3.0),
            get(|f| f.emlearn / f.minimax),
        ),
        Row::new(
            "host `Mlp<5,40,2>` speed-up over emlearn, exact kernel (libm-crate `tanhf`)",
            "×",
            Bound::None,
            get(|f| f.emlearn / f.exact),
        ),
    ]
}

/// The first number after `key` on the first line of `report` containing `line`.
fn report_number(report: &str, line: &str, key: &str) -> Result<f64> {
    let text = report
        .lines()
        .find(|l| l.contains(line))
        .with_context(|| format!("target/qemu/report.txt has no line with {line:?}"))?;
    let rest = text
        .split_once(key)
        .with_context(|| format!("report line {text:?} has no {key:?}"))?
        .1;
    let number: String = rest
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.' || *c == ',')
        .filter(|c| *c != ',')
        .collect();
    let number = number.trim_end_matches('.');
    number
        .parse()
        .with_context(|| format!("report line {text:?}: no number after {key:?}"))
}

fn qemu_rows(report: &Result<String>) -> Vec<Row> {
    let get = |line: &str, key: &str| match report {
        Ok(r) => report_number(r, line, key),
        Err(e) => Err(anyhow::anyhow!("{e:#}")),
    };
    vec![
        Row::new(
            "M4 `Mlp<5,40,2>` linear part per multiply-add",
            "instr",
            Bound::AtMost(2.5),
            get("Mlp<5,40,2> forward (minimax kernel)", "multiply-adds,"),
        ),
        Row::new(
            "M4 `Mlp<5,20,1>` linear part per multiply-add",
            "instr",
            Bound::AtMost(2.5),
            get("Mlp<5,20,1> forward (minimax kernel)", "multiply-adds,"),
        ),
        Row::new(
            "M4 tanh, minimax (default) kernel",
            "instr",
            Bound::AtMost(35.0),
            get("tanh (minimax kernel", "alone):"),
        ),
        Row::new(
            "M4 tanh, exact kernel (libm)",
            "instr",
            Bound::None,
            get("tanh (exact kernel", "alone):"),
        ),
        Row::new(
            "M4 `Mlp<5,40,2>` forward, minimax kernel",
            "instr",
            Bound::None,
            get("Mlp<5,40,2> forward (minimax kernel)", "kernel):"),
        ),
        Row::new(
            "M4 NCTC step (two `Mlp<5,20,1>`)",
            "instr",
            Bound::AtMost(2500.0),
            get("nctc (two Mlp<5,20,1>", "control step:"),
        ),
        Row::new(
            "M4 node poll: sensor frame -> NCTC -> actuator frame",
            "instr",
            Bound::AtMost(3500.0),
            get("node (Nctc)", "actuator frame:"),
        ),
        Row::new(
            "M4 node poll with PD",
            "instr",
            Bound::None,
            get("node (Pd)", "actuator frame:"),
        ),
    ]
}

/// The figures line of the hil tier that holds `marker`, then the first number after `key`.
fn hil_rows(figures: &Result<String>) -> Vec<Row> {
    let get = |line: &str, key: &str| match figures {
        Ok(f) => report_number(f, line, key),
        Err(e) => Err(anyhow::anyhow!("{e:#}")),
    };
    vec![
        Row::new(
            "vcan lockstep in the QEMU x86 guest",
            "steps/s",
            Bound::AtLeast(5000.0),
            get("lockstep closed loop over vcan", "median"),
        ),
        Row::new(
            "vcan lockstep in the guest, nothing else reading",
            "steps/s",
            Bound::None,
            get("lockstep with nothing else reading", "preemption off):"),
        ),
        Row::new(
            "the same with the guest's wakeup preemption on",
            "steps/s",
            Bound::None,
            get(
                "lockstep with nothing else reading",
                "(plant-quiet-preempt):",
            ),
        ),
        Row::new(
            "vcan round trip in the guest, nothing computed, two processes (the lockstep's floor)",
            "round trips/s",
            Bound::None,
            get("vcan round trip in the guest", "two-processes"),
        ),
        Row::new(
            "the same round trip, two threads of one process",
            "round trips/s",
            Bound::None,
            get("vcan round trip in the guest", "two-threads"),
        ),
        Row::new(
            "the same round trip, one thread writing and reading both sockets",
            "round trips/s",
            Bound::None,
            get("vcan round trip in the guest", "one-thread"),
        ),
        Row::new(
            "in-process bus lockstep on the host",
            "steps/s",
            Bound::None,
            get("lockstep closed loop over vcan", "on the host: median"),
        ),
    ]
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

pub fn run(args: BenchArgs) -> Result<()> {
    let before = loadavg();
    let mut rows = Vec::new();
    let mut errors = Vec::new();
    if args.skip_host {
        rows.extend(host_rows().into_iter().map(|mut r| {
            r.measured = None;
            r.missing = "--skip-host".into();
            r
        }));
        rows.extend(emlearn_rows(&Err(anyhow::anyhow!("--skip-host"))));
    } else {
        if let Err(e) = run_host(args.measurement_time) {
            errors.push(format!("host benches: {e:#}"));
        }
        rows.extend(host_rows());
        let emlearn = run_emlearn();
        if let Err(e) = &emlearn {
            eprintln!("\n*** emlearn comparison SKIPPED: {e:#}\n");
            errors.push(format!("emlearn comparison skipped: {e:#}"));
        }
        rows.extend(emlearn_rows(&emlearn));
    }
    if args.skip_qemu {
        rows.extend(qemu_rows(&Err(anyhow::anyhow!("--skip-qemu"))));
    } else {
        let report = crate::qemu::run(crate::qemu::QemuArgs::skip_board())
            .and_then(|()| read(&root().join("target/qemu/report.txt")));
        if let Err(e) = &report {
            errors.push(format!("qemu: {e:#}"));
        }
        rows.extend(qemu_rows(&report));
    }
    if args.vcan {
        let figures = crate::hil::run(Default::default())
            .and_then(|()| read(&root().join("target/hil/figures.txt")));
        if let Err(e) = &figures {
            errors.push(format!("vcan: {e:#}"));
        }
        rows.extend(hil_rows(&figures));
    } else {
        rows.extend(hil_rows(&Err(anyhow::anyhow!(
            "--vcan runs the guest (cargo xtask hil)"
        ))));
    }
    let after = loadavg();
    let text = format!(
        "{}\nload (/proc/loadavg) before: {before}; after: {after}; {} cores\n",
        table(&rows),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let path = root().join("target/bench.md");
    std::fs::write(&path, &text).with_context(|| format!("cannot write {}", path.display()))?;
    println!("\n{text}(written to {})", path.display());
    if !errors.is_empty() {
        bail!(
            "{} part(s) did not run: {}",
            errors.len(),
            errors.join("; ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_grouped_and_rounded() {
        assert_eq!(fmt_number(4316.0), "4,316");
        assert_eq!(fmt_number(1234567.4), "1,234,567");
        assert_eq!(fmt_number(7.94), "7.94");
        assert_eq!(fmt_number(25.06), "25.1");
        assert_eq!(fmt_number(-0.5), "-0.50");
    }

    #[test]
    fn report_numbers_are_found_after_their_key() {
        let report = "Mlp<5,40,2> forward (minimax kernel): 3,096.00 instructions = linear part \
                      1,100.00 (280 multiply-adds, 3.92 per multiply-add) + 40 activations\n\
                      tanh (minimax kernel, alone): 24.50 instructions per call\n";
        let line = "Mlp<5,40,2> forward (minimax kernel)";
        assert_eq!(report_number(report, line, "kernel):").unwrap(), 3096.0);
        assert_eq!(report_number(report, line, "multiply-adds,").unwrap(), 3.92);
        assert_eq!(
            report_number(report, "tanh (minimax", "alone):").unwrap(),
            24.5
        );
        assert!(report_number(report, "nctc", "step:").is_err());
    }

    #[test]
    fn the_table_says_met_or_not() {
        let rows = [
            Row::new("a", "instr", Bound::AtMost(2.5), Ok(2.0)),
            Row::new("b", "steps/s", Bound::AtLeast(5000.0), Ok(1208.0)),
            Row::new("c", "ns", Bound::None, Err(anyhow::anyhow!("skipped"))),
        ];
        let t = table(&rows);
        assert!(
            t.contains("| a | ≤ 2.50 instr | 2.00 instr | 0.80 | yes |"),
            "{t}"
        );
        assert!(
            t.contains("| b | ≥ 5,000 steps/s | 1,208 steps/s | 0.24 | no |"),
            "{t}"
        );
        assert!(t.contains("not measured: skipped"), "{t}");
    }
}
