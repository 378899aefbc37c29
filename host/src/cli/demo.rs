//! `neurocan demo NAME|all|list`: run demos (see `crate::demo`) and write their report.
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::demo::{self, DemoContext, DEMOS};
use crate::output::Staging;
use crate::report::Report;

/// Arguments of `neurocan demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// The demo to run, `all`, or `list` to print the names.
    pub name: String,
    /// Output folder for `report.md` and the PNGs.
    #[arg(short, long, default_value = "out/demos")]
    pub out: PathBuf,
    /// The short version (what `cargo xtask train` runs).
    #[arg(long)]
    pub quick: bool,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Run `neurocan demo`.
pub fn run(args: DemoArgs) -> Result<()> {
    if args.name == "list" {
        for d in DEMOS {
            println!("{:<20} {}", d.name, d.summary);
        }
        return Ok(());
    }
    let chosen: Vec<&demo::Demo> = if args.name == "all" {
        DEMOS.iter().collect()
    } else {
        match demo::find(&args.name) {
            Some(d) => vec![d],
            None => bail!(
                "unknown demo `{}` (known: {}, all, list)",
                args.name,
                DEMOS.iter().map(|d| d.name).collect::<Vec<_>>().join(", ")
            ),
        }
    };
    // Written into a staging folder and published over `--out` at the end, only if `--out`
    // is new, empty or an earlier run's (see `crate::output`).
    let staging = Staging::new(&args.out)?;
    let ctx = DemoContext {
        out_dir: staging.path().to_owned(),
        quick: args.quick,
        seed: args.seed,
    };
    let mut report = Report::new("NeuroCAN demos");
    for d in chosen {
        let started = std::time::Instant::now();
        let section = (d.run)(&ctx).with_context(|| format!("demo {}", d.name))?;
        eprintln!("demo {}: {:.1} s", d.name, started.elapsed().as_secs_f64());
        report.push(section);
    }
    report
        .write(staging.path())
        .with_context(|| format!("{}: cannot write report.md", args.out.display()))?;
    staging.write_manifest()?;
    let out = staging.publish()?;
    println!("report: {}", out.join("report.md").display());
    Ok(())
}
