//! `neurocan train`: run the experiment pipeline (`host::pipeline`) from a TOML config.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;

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
    // succeeded, so `out` is never a mix of an old run's files and a new one's.
    let staging = crate::fs::temp_sibling(&out)?;
    let result = pipeline::run(config, &staging, !args.quiet);
    let elapsed = started.elapsed().as_secs_f64();
    let shown =
        |text: String| text.replace(&staging.display().to_string(), &out.display().to_string());
    match result {
        Ok(ctx) => {
            replace_dir(&staging, &out)?;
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
            let kept = replace_dir(&staging, &failed);
            let message = e.to_string().replace(
                &staging.display().to_string(),
                &failed.display().to_string(),
            );
            match kept {
                Ok(()) => eprintln!(
                    "partial report: {} ({} was left as it was)",
                    failed.join("report.md").display(),
                    out.display()
                ),
                Err(k) => eprintln!("the partial run could not be kept: {k:#}"),
            }
            bail!("{message}")
        }
    }
}

/// Move the folder `from` to `to`, replacing a folder already there (moved aside first,
/// then removed, so `to` is either the old folder or the new one).
fn replace_dir(from: &Path, to: &Path) -> Result<()> {
    if to.exists() {
        let old = crate::fs::temp_sibling(to)?;
        std::fs::rename(to, &old)
            .with_context(|| format!("{}: cannot move the old run aside", to.display()))?;
        std::fs::rename(from, to)
            .with_context(|| format!("{}: cannot put the new run in place", to.display()))?;
        std::fs::remove_dir_all(&old)
            .with_context(|| format!("{}: cannot remove the old run", old.display()))?;
    } else {
        std::fs::rename(from, to)
            .with_context(|| format!("{}: cannot put the run in place", to.display()))?;
    }
    Ok(())
}
