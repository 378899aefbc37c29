//! `cargo xtask train`: the main job (filled in by the identification work).
use anyhow::{bail, Result};
use clap::Args;

#[derive(Debug, Args, Default)]
pub struct TrainArgs {}

pub fn run(_args: TrainArgs) -> Result<()> {
    bail!("cargo xtask train is not built yet")
}
