//! `neurocan soak`: the firmware node and a real-time plant for many control steps on the
//! simulated-clock wire, with every fault at each rate asked for (see `host::can::soak`).
use anyhow::{bail, Result};
use clap::Args;

use crate::can::soak::{self, SoakOptions};

/// Most steps one rate may run (a day of the 100 Hz loop).
pub const MAX_STEPS: u64 = 10_000_000;

/// Arguments of `neurocan soak`.
#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Control steps per rate (10 ms each, simulated).
    #[arg(long, default_value_t = 1_000_000)]
    pub steps: u64,
    /// Fault rates in percent, comma separated: each of drop, duplicate, corrupt, reorder
    /// and delay hits a frame with this chance.
    #[arg(long, value_delimiter = ',', default_values_t = [1.0, 5.0, 10.0])]
    pub rates: Vec<f64>,
    /// Which faults act (default: all five).
    #[arg(long, value_delimiter = ',', default_values_t = ["drop".to_owned(), "duplicate".to_owned(), "corrupt".to_owned(), "reorder".to_owned(), "delay".to_owned()])]
    pub faults: Vec<String>,
    /// Seed of the faults.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Run `neurocan soak`: one line per rate; fails on the first broken invariant.
pub fn run(args: SoakArgs) -> Result<()> {
    if args.steps == 0 || args.steps > MAX_STEPS {
        bail!("--steps {}: expected 1 to {MAX_STEPS}", args.steps);
    }
    for &rate in &args.rates {
        if !(rate.is_finite() && (0.0..=50.0).contains(&rate)) {
            bail!("--rates: {rate} % is not a rate in [0, 50]");
        }
    }
    for &rate in &args.rates {
        let started = std::time::Instant::now();
        let mut options = SoakOptions::new(args.steps, rate / 100.0, args.seed);
        let all = options.rates;
        options.rates = crate::can::lockstep::FaultRates {
            delay_us: all.delay_us,
            ..Default::default()
        };
        for fault in &args.faults {
            match fault.as_str() {
                "drop" => options.rates.drop = all.drop,
                "duplicate" => options.rates.duplicate = all.duplicate,
                "corrupt" => options.rates.corrupt = all.corrupt,
                "reorder" => options.rates.reorder = all.reorder,
                "delay" => options.rates.delay = all.delay,
                other => bail!(
                    "--faults: `{other}` is not one of drop, duplicate, corrupt, reorder, delay"
                ),
            }
        }
        let report = soak::soak(&options).map_err(|e| anyhow::anyhow!("rate {rate} %: {e}"))?;
        println!(
            "{} seconds={:.1}",
            soak::summary(rate / 100.0, &report),
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
