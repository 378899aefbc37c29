//! `cargo xtask hil`: vcan hardware-in-the-loop (filled in by the CAN work).
use anyhow::{bail, Result};
use clap::Args;

#[derive(Debug, Args, Default)]
pub struct HilArgs {}

pub fn run(_args: HilArgs) -> Result<()> {
    bail!("cargo xtask hil is not built yet")
}
