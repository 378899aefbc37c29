//! Board support for QEMU's `mps2-an386` (Cortex-M4F): what the two images of this crate
//! share.
//!
//! - [`console`]: semihosting lines and the exit status (both images).
//! - [`mmio`]: the board's registers, the one module with `unsafe`.
//! - [`uart`]: the CMSDK APB UART as an `embedded-hal-nb` serial port.
//! - [`clock`]: the node's clock and the wake-up timer, and what they mean under `-icount`.
//! - [`idle`]: sleeping between polls.
//!
//! The test image (`src/main.rs`) checks the arithmetic against golden files; the node image
//! (`src/bin/node.rs`) is the firmware node on UART 0 speaking SLCAN, a node on a Linux
//! guest's CAN bus through `slcand` (`cargo xtask hil`).
#![no_std]
#![deny(unsafe_code)]

pub mod clock;
pub mod console;
pub mod idle;
pub mod mmio;
pub mod uart;
