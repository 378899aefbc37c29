//! `neurocan train`: run the experiment pipeline (`host::pipeline`) from a TOML config.
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;

use crate::output::Staging;
use crate::pipeline::{self, ExperimentConfig};
use crate::report::plot::FigureFormat;

/// Arguments of `neurocan train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Experiment config (TOML); default: the checked-in host/configs/default.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder (default: the config's `output_dir`, normally `out`).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Override the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Image format of the report's line charts (overrides the config's `[report] figures`).
    #[arg(long, value_enum)]
    pub figures: Option<FigureFormat>,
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
    if let Some(figures) = args.figures {
        config.report.figures = figures;
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| config.output_dir.clone());
    let started = std::time::Instant::now();
    // The run writes into a fresh folder next to `out` and replaces `out` only when it
    // succeeded, so `out` is never a mix of an old run's files and a new one's; and only if
    // `out` is new, empty or an earlier run's (see `crate::output`), checked before the run.
    let staging = Staging::new(&out)?;
    let staged = staging.path().to_owned();
    let result = pipeline::run(config, &staged, !args.quiet);
    let elapsed = started.elapsed().as_secs_f64();
    let shown =
        |text: String| text.replace(&staged.display().to_string(), &out.display().to_string());
    match result {
        Ok(ctx) => {
            staging.publish()?;
            println!("report: {}", out.join("report.md").display());
            if let Some(id) = &ctx.identification {
                println!("identifier: {}", shown(id.model_path.display().to_string()));
            }
            println!("finished in {elapsed:.1} s");
            Ok(())
        }
        Err(e) => {
            let mut failed = out.clone().into_os_string();
            failed.push(".failed");
            let failed = PathBuf::from(failed);
            let message = e
                .to_string()
                .replace(&staged.display().to_string(), &failed.display().to_string());
            match staging.publish_to(&failed) {
                Ok(_) => eprintln!(
                    "partial report: {} ({} was left as it was)",
                    failed.join("report.md").display(),
                    out.display()
                ),
                Err(k) => eprintln!("the partial run was left in {} ({k})", staged.display()),
            }
            bail!("{message}")
        }
    }
}
