//! `neurocan train`: run the experiment pipeline (`host::pipeline`) from a TOML config.
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;

use crate::pipeline::{self, ExperimentConfig};

/// Arguments of `neurocan train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Experiment config (TOML); default: the checked-in host/configs/default.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder (default: the config's `output_dir`, normally `out`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// Run `neurocan train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let mut config = match &args.config {
        Some(path) => ExperimentConfig::from_file(path)?,
        None => ExperimentConfig::default_file(),
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| config.output_dir.clone());
    let started = std::time::Instant::now();
    let result = pipeline::run(config, &out, !args.quiet);
    let elapsed = started.elapsed().as_secs_f64();
    match result {
        Ok(ctx) => {
            println!("report: {}", out.join("report.md").display());
            if let Some(id) = &ctx.identification {
                println!("identifier: {}", id.model_path.display());
            }
            println!("finished in {elapsed:.1} s");
            Ok(())
        }
        Err(e) => {
            eprintln!("partial report: {}", out.join("report.md").display());
            bail!("{e}")
        }
    }
}
