//! # neurocan-firmware
//!
//! The code that runs on the microcontroller, and the same code that the host simulation,
//! the QEMU image and the CAN node simulator run: one implementation, never a copy.
//!
//! Rules every module keeps: `no_std`, no heap, sizes fixed at compile time (const
//! generics), no panic on any input, no `unsafe`.
//!
//! - [`control`]: controllers for the rotary pendulum (PD, NCTC, LQR).
//! - [`nn`]: fixed-size networks built from NeuroCAN model files.
//! - [`node`]: the CAN node, generic over the driver and the clock.
//! - [`robot`]: movement primitives, adaptive inverse kinematics and the reaching chain.
//! - [`slcan`]: a CAN driver for the node over a serial line (the adapter side of SLCAN).
//! - [`twin`]: the closed loop of a controller and the plant model, run alike on host and target.
#![no_std]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod control;
pub mod nn;
pub mod node;
pub mod robot;
pub mod slcan;
pub mod twin;
