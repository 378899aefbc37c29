//! `cargo xtask qemu`: the Cortex-M4 image under QEMU (filled in by the target work).
use anyhow::{bail, Result};
use clap::Args;

#[derive(Debug, Args, Default)]
pub struct QemuArgs {}

pub fn run(_args: QemuArgs) -> Result<()> {
    bail!("cargo xtask qemu is not built yet")
}
