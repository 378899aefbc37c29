//! `cargo xtask flash`: flash the board (filled in by the target work).
use anyhow::{bail, Result};
use clap::Args;

#[derive(Debug, Args, Default)]
pub struct FlashArgs {}

pub fn run(_args: FlashArgs) -> Result<()> {
    bail!("cargo xtask flash is not built yet")
}
