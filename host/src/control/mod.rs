//! Control on the host: design the firmware's controllers and run them in closed loop.
//!
//! The controllers themselves are the firmware's (`neurocan_firmware::control`); nothing
//! here re-implements a control law. This module designs their gains and nets and runs the
//! experiments:
//!
//! - [`deploy`]: controller files and `deployment.json`, what a node and the tools load.
//! - [`design`]: linearisation and gains (PD, NCTC, NCTC+I, NCTC with arm feedback, LQR).
//! - [`experiment`]: setpoint and servo runs, robustness cases, the results table.
//! - [`identified`]: the identification net as an acceleration model (the data source).
//! - [`inverse`]: samples from the identified model, LM training of `n_u` and `n_CR`.
//! - [`linear_check`]: identified against true linearisation: table, Bode, LQR step.
//! - [`lqr`]: zero-order-hold discretisation and discrete LQR with a stability check.
//! - [`pipeline_stage`]: the `control` stage of `cargo xtask train`.
//! - [`report`]: model files, gains, tables and plots for the pipeline's report.
//! - [`sim`]: closed-loop harness (plant + firmware controller, noise, one sample of delay).
//! - [`stage`]: the controller stage of `cargo xtask train` (design, nets, experiments).
//! - [`upright`]: a second identification around upright (the region the controllers use).
//! - [`metrics`]: settling time, overshoot, RMS error, peak torque, arm drift, envelope.
pub mod deploy;
pub mod design;
pub mod experiment;
pub mod identified;
pub mod inverse;
pub mod linear_check;
pub mod lqr;
pub mod metrics;
pub mod pipeline_stage;
pub mod report;
pub mod sim;
pub mod stage;
pub mod upright;
