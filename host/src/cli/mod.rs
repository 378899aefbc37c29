//! The `neurocan` command line: one subcommand module per area, dispatched from [`run`].
use clap::{Parser, Subcommand};

pub mod can;
pub mod cycle;
pub mod demo;
pub mod model;
pub mod scope;
pub mod simulate;
pub mod soak;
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
  neurocan plot run.log -o run.png --node 1                     # the recorded run's traces
  neurocan scope -i vcan0 --node 1                              # the loop live (q quits)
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
    /// Identify and design a rig in closed loop over CAN: from the rig's logs, deploy, balance
    /// it under a known excitation and record, identify from those records, redesign,
    /// redeploy; printing each design's CRCs.
    ///
    /// Example: `neurocan cycle --config rig.toml --out rig-cycle -i can0 --cycles 2`.
    Cycle(cycle::CycleArgs),
    /// Reproduce the thesis' Appendix E comparisons as Markdown tables.
    Study(study::StudyArgs),
    /// Soak the firmware node: millions of control steps with faults, uploads and watchdog
    /// pauses on a simulated clock, invariants checked at every tick.
    Soak(soak::SoakArgs),
    /// Run a demo of the network family or the robot neurocontrollers (`list` names them).
    Demo(demo::DemoArgs),
    /// Draw a recorded run (`candump -L` log) of one node as the report's figures.
    ///
    /// Example: `neurocan plot run.log -o run.png --node 1 --limit 2.5`.
    Plot(scope::PlotArgs),
    /// Watch a node's loop live on a SocketCAN interface (read only), or replay a log, in a
    /// terminal view: traces, law and CRCs, mode, counters, latency, deadline misses.
    ///
    /// Keys: p pause, +/- time base, n/N node, s snapshot (PNG + candump log), q quit.
    /// Example: `neurocan scope -i vcan0 --node 1`, `neurocan scope --log run.log --speed 2`.
    Scope(scope::ScopeArgs),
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
        Command::Cycle(args) => cycle::run(args),
        Command::Study(args) => study::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Soak(args) => soak::run(args),
        Command::Plot(args) => scope::plot(args),
        Command::Scope(args) => scope::scope(args),
        Command::Dbc => {
            print!("{}", crate::can::dbc::EMBEDDED);
            Ok(())
        }
    }
}

/// The one line `neurocan` prints for an error: the message, then each cause the message
/// does not already say (`path: cannot read: No such file or directory`). Many of the
/// product's errors name their source in their own message (`{path}: {source}`), so joining
/// the whole chain would print the OS error twice.
pub fn error_line(error: &anyhow::Error) -> String {
    let mut line = error.to_string();
    for cause in error.chain().skip(1) {
        let cause = cause.to_string();
        if !line.contains(&cause) {
            line.push_str(": ");
            line.push_str(&cause);
        }
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_os_error_is_printed_once() {
        let missing = std::fs::read("/nonexistent/neurocan").unwrap_err();
        let os = missing.to_string();
        let error = anyhow::Error::new(crate::pipeline::PipelineError::Io {
            path: "/nonexistent/neurocan".into(),
            source: missing,
        });
        let line = error_line(&error);
        assert_eq!(line.matches(&os).count(), 1, "{line}");
        // A context that does not repeat its cause keeps it.
        let error = anyhow::Error::new(std::io::Error::other("disk full")).context("out/a.ncan");
        assert_eq!(error_line(&error), "out/a.ncan: disk full");
    }
}
