//! `cargo xtask fuzz --seconds N`: every cargo-fuzz target in `fuzz/`, one after another,
//! with executions and crashes per target.
//!
//! The targets are the `[[bin]]` entries of `fuzz/Cargo.toml` (a workspace of its own, so
//! libFuzzer and the sanitizer flags never reach the root workspace). Each run starts from
//! the checked-in inputs of `fuzz/regressions/TARGET/` (seeds and every crash input ever
//! found, replayed first: a fixed crash that comes back fails here) and grows its working
//! corpus in `fuzz/corpus/TARGET/` (not checked in). A crash leaves its input in
//! `fuzz/artifacts/TARGET/`; copy it into `regressions/` once it is fixed.
//!
//! `--dev` builds the targets without optimisation (still with AddressSanitizer, debug
//! assertions and libFuzzer's coverage): a fraction of the release build's time and fewer
//! executions a second. The test tier's smoke uses it (its few seconds per target are about
//! the regression inputs and the harnesses, not depth); a campaign keeps the release build.
//!
//! Needs the nightly toolchain and cargo-fuzz (`cargo xtask setup` installs cargo-fuzz);
//! without them this fails and says what is missing, never passes quietly.
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::util::{display, exec, root};

/// The toolchain cargo-fuzz builds with (it needs `-Zsanitizer`).
pub const TOOLCHAIN: &str = "+nightly";

#[derive(Debug, Args)]
pub struct FuzzArgs {
    /// Seconds of fuzzing per target (after the regression inputs are replayed).
    #[arg(long, default_value_t = 60)]
    pub seconds: u64,
    /// Only these targets (default: every target in fuzz/Cargo.toml).
    #[arg(long, value_delimiter = ',')]
    pub target: Vec<String>,
    /// Build and run the targets unoptimised (`cargo fuzz --dev`): quicker to build.
    #[arg(long)]
    pub dev: bool,
}

/// The profile the fuzz targets are built in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Build {
    /// cargo-fuzz's default: optimised, for fuzzing campaigns.
    Release,
    /// `cargo fuzz --dev`: unoptimised, for a quick smoke.
    Dev,
}

impl Build {
    /// The cargo-fuzz arguments that select this build.
    fn args(self) -> &'static [&'static str] {
        match self {
            Build::Release => &[],
            Build::Dev => &["--dev"],
        }
    }
}

/// What one target's run did.
#[derive(Debug)]
pub struct TargetRun {
    /// The target.
    pub name: String,
    /// Inputs executed (libFuzzer's `number_of_executed_units`), if it printed them.
    pub executions: Option<u64>,
    /// Crashes (libFuzzer stops at the first: 0 or 1), with the input's file.
    pub crash: Option<String>,
    /// Wall time of the run (s).
    pub seconds: f64,
}

/// The fuzz crate's directory.
pub fn dir() -> PathBuf {
    root().join("fuzz")
}

/// The `[[bin]]` names of `fuzz/Cargo.toml`, in file order.
pub fn targets(manifest: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_bin = false;
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            in_bin = line == "[[bin]]";
            continue;
        }
        if !in_bin {
            continue;
        }
        if let Some(value) = line.strip_prefix("name").map(str::trim_start) {
            if let Some(name) = value
                .strip_prefix('=')
                .map(str::trim)
                .and_then(|v| v.strip_prefix('"'))
                .and_then(|v| v.strip_suffix('"'))
            {
                out.push(name.to_owned());
            }
        }
    }
    out
}

/// `cargo +nightly …` in the fuzz crate, with the variables of the cargo that runs this
/// xtask removed (they name the stable toolchain).
fn nightly_cargo() -> Command {
    let mut cmd = Command::new("cargo");
    cmd.current_dir(dir())
        .env_remove("CARGO")
        .env_remove("RUSTC")
        .env_remove("RUSTDOC")
        .env_remove("RUSTUP_TOOLCHAIN")
        .arg(TOOLCHAIN);
    cmd
}

/// Fail, saying what to install, unless the nightly toolchain and cargo-fuzz both answer.
pub fn check_tools() -> Result<()> {
    let nightly = nightly_cargo()
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !nightly {
        bail!(
            "FUZZING CANNOT RUN: no nightly toolchain (`cargo +nightly --version` failed); \
             install it with `rustup toolchain install nightly --profile minimal` \
             (`cargo xtask setup` does)"
        );
    }
    let fuzz = nightly_cargo()
        .args(["fuzz", "--version"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !fuzz {
        bail!(
            "FUZZING CANNOT RUN: cargo-fuzz is not installed (`cargo +nightly fuzz --version` \
             failed); install it with `cargo install cargo-fuzz --locked` (`cargo xtask setup` \
             does)"
        );
    }
    Ok(())
}

/// The value of libFuzzer's final `stat::NAME: VALUE` line.
fn stat(stderr: &str, name: &str) -> Option<u64> {
    let key = format!("stat::{name}:");
    stderr
        .lines()
        .rev()
        .find_map(|l| l.trim().strip_prefix(&key).map(str::trim))
        .and_then(|v| v.parse().ok())
}

/// The input file libFuzzer names after a crash.
fn artifact(stderr: &str) -> Option<String> {
    stderr.lines().find_map(|l| {
        l.split_once("Test unit written to ")
            .map(|(_, path)| path.trim().to_owned())
    })
}

fn run_target(name: &str, seconds: u64, build: Build) -> Result<TargetRun> {
    let fuzz = dir();
    let corpus = fuzz.join("corpus").join(name);
    let regressions = fuzz.join("regressions").join(name);
    std::fs::create_dir_all(&corpus)
        .with_context(|| format!("cannot create {}", corpus.display()))?;
    std::fs::create_dir_all(&regressions)
        .with_context(|| format!("cannot create {}", regressions.display()))?;
    let mut cmd = nightly_cargo();
    cmd.args(["fuzz", "run"])
        .args(build.args())
        .arg(name)
        .arg(&corpus)
        .arg(&regressions)
        .args([
            "--",
            &format!("-max_total_time={seconds}"),
            "-print_final_stats=1",
            "-timeout=10",
            "-rss_limit_mb=2048",
        ])
        .stdout(Stdio::inherit())
        .stderr(Stdio::piped());
    eprintln!("$ {}", display(&cmd));
    let started = Instant::now();
    let output = cmd
        .output()
        .with_context(|| format!("cannot start {}", display(&cmd)))?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    let crash = if output.status.success() {
        None
    } else {
        // Show the fuzzer's last words: the panic message and the input.
        let tail: Vec<&str> = stderr.lines().rev().take(40).collect();
        for line in tail.iter().rev() {
            eprintln!("  {name}: {line}");
        }
        Some(artifact(&stderr).unwrap_or_else(|| format!("exit status {}", output.status)))
    };
    Ok(TargetRun {
        name: name.to_owned(),
        executions: stat(&stderr, "number_of_executed_units"),
        crash,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Run the targets for `seconds` each, built as `build`; print one line per target; fail on
/// any crash.
pub fn fuzz(seconds: u64, only: &[String], build: Build) -> Result<Vec<TargetRun>> {
    check_tools()?;
    let manifest_path = dir().join("Cargo.toml");
    let manifest = std::fs::read_to_string(&manifest_path)
        .with_context(|| format!("cannot read {}", manifest_path.display()))?;
    let all = targets(&manifest);
    if all.is_empty() {
        bail!("{}: no [[bin]] fuzz targets", manifest_path.display());
    }
    for name in only {
        if !all.contains(name) {
            bail!(
                "--target {name}: not a target of {} ({})",
                manifest_path.display(),
                all.join(", ")
            );
        }
    }
    let names: Vec<&String> = all
        .iter()
        .filter(|n| only.is_empty() || only.contains(n))
        .collect();
    // One build of every target, so the runs below only link-check.
    exec(nightly_cargo().args(["fuzz", "build"]).args(build.args()))?;
    let mut runs = Vec::new();
    for name in names {
        runs.push(run_target(name, seconds, build)?);
    }
    println!("fuzz: {seconds} s per target, {build:?} build");
    for r in &runs {
        println!(
            "FUZZ target={} executions={} crashes={}{} seconds={:.1}",
            r.name,
            r.executions.map_or("?".to_owned(), |n| n.to_string()),
            u8::from(r.crash.is_some()),
            r.crash
                .as_ref()
                .map_or(String::new(), |c| format!(" input={c}")),
            r.seconds
        );
    }
    let crashed: Vec<&str> = runs
        .iter()
        .filter(|r| r.crash.is_some())
        .map(|r| r.name.as_str())
        .collect();
    if !crashed.is_empty() {
        bail!("fuzz targets crashed: {}", crashed.join(", "));
    }
    Ok(runs)
}

/// `cargo xtask fuzz`.
pub fn run(args: FuzzArgs) -> Result<()> {
    let build = if args.dev { Build::Dev } else { Build::Release };
    fuzz(args.seconds, &args.target, build).map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_are_the_bin_names_only() {
        let manifest = "[package]\nname = \"neurocan-fuzz\"\n\n[[bin]]\nname = \"a\"\npath = \"x\"\n\n[dependencies]\nname = \"no\"\n\n[[bin]]\nname=\"b\"\n";
        assert_eq!(targets(manifest), ["a", "b"]);
    }

    #[test]
    fn final_stats_and_artifact_are_read() {
        let stderr = "#2 INITED\nstat::number_of_executed_units: 12345\nstat::peak_rss_mb: 40\n\
                      artifact_prefix='x'; Test unit written to fuzz/artifacts/t/crash-ab\n";
        assert_eq!(stat(stderr, "number_of_executed_units"), Some(12_345));
        assert_eq!(stat(stderr, "slowest_unit_time_sec"), None);
        assert_eq!(
            artifact(stderr).as_deref(),
            Some("fuzz/artifacts/t/crash-ab")
        );
    }
}
