//! Control on the host: design the firmware's controllers and run them in closed loop.
//!
//! The controllers themselves are the firmware's (`neurocan_firmware::control`); nothing
//! here re-implements a control law. This module designs their gains and nets and runs the
//! experiments:
//!
//! - [`lqr`]: zero-order-hold discretisation and discrete LQR with a stability check.
//! - [`sim`]: closed-loop harness (plant + firmware controller, noise, one sample of delay).
//! - [`metrics`]: settling time, overshoot, RMS error, peak torque, arm drift, envelope.
pub mod lqr;
pub mod metrics;
pub mod sim;
