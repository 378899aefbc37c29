//! `cargo xtask flash`: build the NUCLEO-F446RE firmware, check its budget, flash it.
//!
//! [`build_board`] builds `firmware/nucleo` (release, `thumbv7em-none-eabihf`), prints its
//! flash and RAM use and fails when either exceeds the budget below; `cargo xtask qemu` calls
//! it so the board image is built in CI. `cargo xtask flash` then programs it with
//! `probe-rs download` and resets the chip; without `probe-rs` or without a probe it says how
//! to install or connect one and fails.
//!
//! # Budget (STM32F446RE: 512 KiB flash, 128 KiB SRAM)
//!
//! - Flash: at most [`FLASH_BUDGET`] = 256 KiB for the image, so the upper half of the flash
//!   (sectors 6 and 7, 128 KiB each) stays free for model slots stored in flash.
//! - Static RAM (`.data` + `.bss`, model slots included): at most [`RAM_BUDGET`] = 96 KiB, so
//!   at least 32 KiB remain for the stack (the image's deepest call chain, a control step
//!   with two `Mlp<5, 20, 1>` forward passes, needs a few KiB).
use std::process::Command;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::image::{build_image, image_size, ImageSize};
use crate::util::{display, exec, root};

/// The chip as probe-rs names it.
pub const CHIP: &str = "STM32F446RETx";
/// Flash the image may use (bytes); see the module doc.
pub const FLASH_BUDGET: u64 = 256 * 1024;
/// Static RAM the image may use (bytes); see the module doc.
pub const RAM_BUDGET: u64 = 96 * 1024;
/// Start of the STM32F446's SRAM.
const RAM_ORIGIN: u64 = 0x2000_0000;

#[derive(Debug, Args, Default)]
pub struct FlashArgs {
    /// Build and check the budget only; do not look for a probe.
    #[arg(long)]
    build_only: bool,
    /// Probe to use when several are connected (`probe-rs list` shows `VID:PID[:serial]`).
    #[arg(long)]
    probe: Option<String>,
}

/// Build the board image, print its flash and RAM use and check them against the budget.
/// Returns the path of the ELF file.
pub fn build_board() -> Result<std::path::PathBuf> {
    let elf = build_image(&root().join("firmware/nucleo"), "neurocan-nucleo", &[])?;
    let size = image_size(&elf, RAM_ORIGIN)?;
    println!("{}", budget_line(size));
    check_budget(size)?;
    Ok(elf)
}

fn budget_line(size: ImageSize) -> String {
    format!(
        "nucleo image: flash {} of {} bytes ({:.1} %), static RAM {} of {} bytes ({:.1} %)",
        size.flash,
        FLASH_BUDGET,
        100.0 * size.flash as f64 / FLASH_BUDGET as f64,
        size.ram,
        RAM_BUDGET,
        100.0 * size.ram as f64 / RAM_BUDGET as f64
    )
}

fn check_budget(size: ImageSize) -> Result<()> {
    if size.flash > FLASH_BUDGET {
        bail!(
            "the board image needs {} bytes of flash, over the budget of {FLASH_BUDGET} \
             (xtask/src/flash.rs explains the budget)",
            size.flash
        );
    }
    if size.ram > RAM_BUDGET {
        bail!(
            "the board image needs {} bytes of static RAM, over the budget of {RAM_BUDGET} \
             (xtask/src/flash.rs explains the budget)",
            size.ram
        );
    }
    Ok(())
}

const INSTALL_HINT: &str = "probe-rs is not installed. Install it with \
`cargo install probe-rs-tools --locked` (on Debian it needs `apt-get install libudev-dev \
pkg-config` first), then run `cargo xtask flash` again.";

const CONNECT_HINT: &str = "no debug probe found. Connect the NUCLEO-F446RE's ST-LINK USB \
port (CN1) to this machine, check that `probe-rs list` shows it (on Linux you may need the \
probe-rs udev rules or root), then run `cargo xtask flash` again. firmware/nucleo/README.md \
has the wiring.";

pub fn run(args: FlashArgs) -> Result<()> {
    let elf = build_board()?;
    if args.build_only {
        return Ok(());
    }
    let list = match Command::new("probe-rs").arg("list").output() {
        Ok(output) => output,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!("{INSTALL_HINT}"),
        Err(e) => return Err(e).context("cannot run `probe-rs list`"),
    };
    let listing = String::from_utf8_lossy(&list.stdout);
    if !list.status.success() || !listing.contains('[') {
        bail!(
            "{CONNECT_HINT}\n`probe-rs list` said: {}{}",
            listing.trim(),
            String::from_utf8_lossy(&list.stderr).trim()
        );
    }
    let mut download = Command::new("probe-rs");
    download.args(["download", "--chip", CHIP]);
    if let Some(probe) = &args.probe {
        download.args(["--probe", probe]);
    }
    download.arg(&elf);
    exec(&mut download)?;
    let mut reset = Command::new("probe-rs");
    reset.args(["reset", "--chip", CHIP]);
    if let Some(probe) = &args.probe {
        reset.args(["--probe", probe]);
    }
    exec(&mut reset).with_context(|| format!("flashed, but `{}` failed", display(&reset)))?;
    println!("flashed {} to the {CHIP} and reset it", elf.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_refuses_an_image_over_either_limit() {
        assert!(check_budget(ImageSize {
            flash: FLASH_BUDGET,
            ram: RAM_BUDGET
        })
        .is_ok());
        assert!(check_budget(ImageSize {
            flash: FLASH_BUDGET + 1,
            ram: 0
        })
        .is_err());
        assert!(check_budget(ImageSize {
            flash: 0,
            ram: RAM_BUDGET + 1
        })
        .is_err());
    }
}
