//! `neurocan cycle`: identify and design a rig in closed loop over CAN (`crate::cycle`).
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::builder::PossibleValuesParser;
use clap::Args;
use neurocan_shared::can::{ControllerId, NodeId};

use super::can::{excitation_spec, law_parser, seconds_parser, ExciteArgs, EXCITATION_KINDS};
use crate::cycle::{self, CycleOptions, LogTime};

/// Arguments of `neurocan cycle`.
#[derive(Debug, Args)]
pub struct CycleArgs {
    /// The rig's bootstrap config: its `[data.recorded]` names the rig's open-loop logs
    /// (`files`), drop records (`upright`) and held-out log (`test`).
    #[arg(long)]
    config: PathBuf,
    /// Start from this `neurocan train` folder instead of training the bootstrap config.
    #[arg(long)]
    from: Option<PathBuf>,
    /// Output folder: design-0, then cycle-K/ (logs, derived config) and design-K per cycle.
    #[arg(short, long)]
    out: PathBuf,
    /// SocketCAN interface of the rig's node.
    #[arg(long, short, default_value = "vcan0")]
    interface: String,
    /// Node id of the board (0..=15).
    #[arg(long, short, default_value_t = 1, value_parser = clap::value_parser!(u8).range(0..=15))]
    node: u8,
    /// The law that balances the rig while it is excited.
    #[arg(long, value_parser = law_parser(), default_value = "lqr")]
    law: ControllerId,
    /// Cycles (record, identify, design, redeploy).
    #[arg(long, default_value_t = 1)]
    cycles: usize,
    /// Record runs per cycle (run R uses excitation seed + R − 1).
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// The excitation the node adds while it balances (prbs, aprbs, multisine; see
    /// `neurocan excite` for --amplitude, --band, --seed, --periods).
    #[arg(long, value_parser = PossibleValuesParser::new(EXCITATION_KINDS), default_value = "aprbs")]
    excite: String,
    #[command(flatten)]
    excitation: ExciteArgs,
    /// How long each run waits for the rig's first sensor frame (s).
    #[arg(long, default_value_t = 120.0, value_parser = seconds_parser)]
    wait: f64,
    /// The longest a run records (s).
    #[arg(long, default_value_t = 60.0, value_parser = seconds_parser)]
    max_record: f64,
    /// Read the logs by their time stamps (a real-time loop on hardware) instead of sample k
    /// at k · the config's sample period (a lockstep loop, whose stamps are the host's).
    #[arg(long)]
    time_stamps: bool,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// Run `neurocan cycle`.
pub fn run(args: CycleArgs) -> Result<()> {
    let node = NodeId::new(args.node).context("--node: node ids are 0..=15")?;
    let config = crate::pipeline::ExperimentConfig::from_file(&args.config)?;
    let time = if args.time_stamps {
        LogTime::Stamps
    } else {
        LogTime::Sequence(config.data.sample_period)
    };
    cycle::run(&CycleOptions {
        config: args.config,
        from: args.from,
        out: args.out,
        interface: args.interface,
        node,
        law: args.law,
        cycles: args.cycles,
        runs: args.runs,
        excitation: excitation_spec(&args.excite, &args.excitation)?,
        wait: Duration::from_secs_f64(args.wait),
        max_record: Duration::from_secs_f64(args.max_record),
        time,
        progress: !args.quiet,
    })
}
