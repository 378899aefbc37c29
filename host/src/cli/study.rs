//! `neurocan study`: the thesis' Appendix E comparisons as Markdown tables (`host::study`).
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::output::Staging;
use crate::pipeline::ExperimentConfig;
use crate::study::{self, StudyOptions};

/// Arguments of `neurocan study`.
#[derive(Debug, Args)]
pub struct StudyArgs {
    /// Base experiment config (default: host/configs/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder; `study.md`, its figures and the variants' folders go there. It is
    /// replaced whole, and only if it is new, empty or an earlier study's.
    #[arg(short, long, default_value = "out/study")]
    pub out: PathBuf,
    /// Seeds per optimiser/initialisation pair (first-order study).
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// Run `neurocan study`.
pub fn run(args: StudyArgs) -> Result<()> {
    let config = match &args.config {
        Some(path) => ExperimentConfig::from_file(path)?,
        None => ExperimentConfig::default_file(),
    };
    if args.seeds == 0 {
        anyhow::bail!("--seeds: must be at least 1");
    }
    let options = StudyOptions {
        seeds: args.seeds,
        progress: !args.quiet,
        ..StudyOptions::default()
    };
    let started = std::time::Instant::now();
    let staging = Staging::new(&args.out)?;
    study::run(&config, staging.path(), &options)?;
    staging.write_manifest()?;
    let out = staging.publish()?;
    println!("study: {}", out.join("study.md").display());
    println!("finished in {:.1} s", started.elapsed().as_secs_f64());
    Ok(())
}
