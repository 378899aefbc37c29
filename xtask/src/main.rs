//! `cargo xtask`: the main job and every test tier, one command each.
//!
//! - `cargo xtask train`: the default experiment end to end (writes `out/`).
//! - `cargo xtask test`: every tier (lint, unit, thumb build, system, QEMU, vcan guest).
//! - `cargo xtask qemu [--overwrite]`: the Cortex-M4 image under QEMU against golden files.
//! - `cargo xtask hil`: hardware-in-the-loop scenarios inside a QEMU Linux guest: fw-sim on
//!   vcan, then the Cortex-M4 image on slcan0 through SLCAN.
//! - `cargo xtask fuzz --seconds N`: every cargo-fuzz target, executions and crashes each.
//! - `cargo xtask flash`: build the board firmware and flash it with probe-rs.
//! - `cargo xtask bench`: every speed figure (criterion, QEMU instruction counts, optionally
//!   vcan) in one table with targets; not a test tier.
//! - `cargo xtask setup`: install what the tiers need on a fresh Debian 12 machine.
use anyhow::Result;
use clap::{Parser, Subcommand};

mod bench;
mod flash;
mod fuzz;
mod hil;
mod image;
mod qemu;
mod setup;
mod test;
mod train;
mod trained;
mod util;

#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about = "NeuroCAN automation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the default experiment end to end: data, training, controllers, report.
    Train(train::TrainArgs),
    /// Run every test tier (or the ones named).
    Test(test::TestArgs),
    /// Build the Cortex-M4 image, run it under QEMU, compare with the golden files.
    Qemu(qemu::QemuArgs),
    /// Run the hardware-in-the-loop scenarios in a QEMU Linux guest (vcan, then the Cortex-M4).
    Hil(hil::HilArgs),
    /// Run every fuzz target for N seconds; executions and crashes per target.
    Fuzz(fuzz::FuzzArgs),
    /// Build the board firmware and flash it with probe-rs.
    Flash(flash::FlashArgs),
    /// Run every benchmark and print one table: figure, target, measured, ratio.
    Bench(bench::BenchArgs),
    /// Install the packages the test tiers need (Debian 12; needs root).
    Setup(setup::SetupArgs),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Train(args) => train::run(args),
        Command::Test(args) => test::run(args),
        Command::Qemu(args) => qemu::run(args),
        Command::Hil(args) => hil::run(args),
        Command::Fuzz(args) => fuzz::run(args),
        Command::Flash(args) => flash::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Setup(args) => setup::run(args),
    }
}
