//! `cargo xtask train`: the main job, the default experiment end to end.
//!
//! It is exactly `neurocan train --config host/configs/default.toml` (release build, from
//! the workspace root), so the command line and CI run the same thing: data, training,
//! validation through the firmware net, export, report and plots in `out/` (or `--out`).
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::util::{cargo, exec, root};

#[derive(Debug, Args, Default)]
pub struct TrainArgs {
    /// Experiment config (default: host/configs/default.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output folder (default: the config's output_dir, `out`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the config's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: TrainArgs) -> Result<()> {
    let config = args
        .config
        .unwrap_or_else(|| root().join("host/configs/default.toml"));
    let mut cmd = cargo();
    cmd.args([
        "run",
        "--release",
        "--quiet",
        "-p",
        "neurocan-host",
        "--bin",
        "neurocan",
        "--",
        "train",
        "--config",
    ])
    .arg(config);
    if let Some(out) = args.out {
        cmd.arg("--out").arg(out);
    }
    if let Some(seed) = args.seed {
        cmd.arg("--seed").arg(seed.to_string());
    }
    if args.quiet {
        cmd.arg("--quiet");
    }
    exec(&mut cmd)
}
