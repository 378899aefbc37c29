//! The `neurocan` command line: one subcommand module per area, dispatched from [`run`].
use clap::{Parser, Subcommand};

pub mod can;
pub mod demo;
pub mod model;
pub mod simulate;
pub mod study;
pub mod train;

/// NeuroCAN: identify a plant with a neural network, design a neural controller, run it on
/// firmware and test the loop over CAN.
#[derive(Debug, Parser)]
#[command(name = "neurocan", version, about, after_help = EXAMPLES)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The walk from a config to a node, as `neurocan --help` ends.
const EXAMPLES: &str = "\
Examples:
  neurocan train --config host/configs/default.toml --out out   # identify, design, report
  neurocan model inspect out/controller-nctc-arm.ncan           # what a file holds
  neurocan scenario --dir out --law nctc-arm --experiment servo --check-report
  neurocan deploy --dir out --law nctc-arm --interface vcan0    # nets + controller to a node
  neurocan plant --dir out --experiment setpoint --realtime     # the plant as a bus node
  neurocan record -o run.log                                    # candump -L, until Ctrl-C
  neurocan simulate --input thesis:amplitude=4 --duration 8 --angles-only --out rig.csv";

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect, export and import model files.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// CAN tools: upload, commit, abort, mode, status, monitor, record, plant, nets, check-log, scenario.
    #[command(flatten)]
    Can(can::CanCommand),
    /// Run a plant open loop and write its trajectory as CSV.
    Simulate(simulate::SimulateArgs),
    /// Run the experiment pipeline (identification, …) from a TOML config.
    Train(train::TrainArgs),
    /// Reproduce the thesis' Appendix E comparisons as Markdown tables.
    Study(study::StudyArgs),
    /// Run a demo of the network family or the robot neurocontrollers (`list` names them).
    Demo(demo::DemoArgs),
    /// Print the CAN database (DBC) the firmware and the tools speak, built into `neurocan`.
    Dbc,
}

/// Parse the command line and run the subcommand.
pub fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Model(cmd) => model::run(cmd),
        Command::Can(cmd) => can::run(cmd),
        Command::Simulate(args) => simulate::run(args),
        Command::Train(args) => train::run(args),
        Command::Study(args) => study::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Dbc => {
            print!("{}", crate::can::dbc::EMBEDDED);
            Ok(())
        }
    }
}
