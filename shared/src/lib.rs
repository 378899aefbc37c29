//! # neurocan-shared
//!
//! The contract both sides of NeuroCAN obey. Everything here is `no_std`, allocation-free
//! and panic-free on any input, so the firmware can use it as it is; the `std` feature adds
//! owned types and conveniences for the host.
//!
//! - [`control`]: the control laws and their configurations (what a controller file carries).
//! - [`excitation`]: the identification excitation a node adds to its controller's output.
//! - [`golden`]: golden vector files (inputs, exact output bits) for bit-exact target checks.
//! - [`kinematics`]: rotations, quaternions, Denavit–Hartenberg chains, planar arms.
//! - [`model`]: the NeuroCAN model file (postcard, CRC-32), one format for every network kind.
//! - [`plant`]: plant physics (Furuta pendulum, Appendix E plant, RK4), bit-identical f64.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod can;
pub mod control;
pub mod excitation;
pub mod golden;
pub mod kinematics;
pub mod model;
pub mod plant;
