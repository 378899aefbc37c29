//! # neurocan-host
//!
//! The host side of NeuroCAN: everything that needs `std`. It trains networks in f64,
//! turns them into model files (the one place f64 weights are rounded to f32), simulates
//! plants, runs the experiments and reports, and talks to firmware over SocketCAN.
//!
//! - [`mod@reference`]: the f64 reference MLP and its export to a model file.
//! - [`plant`], [`signals`], [`data`]: plants by name, excitation signals, data sets and CSV.
//! - [`train`], [`identify`], [`study`]: Levenberg–Marquardt and friends, the identifier of
//!   the thesis, and Appendix E's comparisons.
//! - [`control`]: inverse nets, controller design, closed-loop experiments.
//! - [`fs`]: atomic file writes (temporary file, then rename).
//! - [`demo`]: the network family and the robot neurocontrollers, one demo each.
//! - [`robot`]: kinematics, learned and adaptive inverse kinematics, head stabilisation,
//!   motion planning, movement primitives: the robot demos.
//! - [`family`]: the lecture's network family (perceptron … growing neural gas): training,
//!   model files and demos.
//! - [`pipeline`], [`report`]: the main job (`neurocan train`) and its Markdown/PNG report;
//!   [`findings`]: its table against the thesis' conclusions.
//! - [`can`]: SocketCAN tools, the in-process bus with fault injection, the plant node.
//! - [`scope`]: a node's loop as the bus shows it, live or from a log (`neurocan scope`,
//!   `neurocan plot`).
//! - [`cli`]: the `neurocan` command line.
#![deny(unsafe_code)]

pub mod can;
pub mod cli;
pub mod control;
pub mod cycle;
pub mod data;
pub mod demo;
pub mod family;
pub mod findings;
pub mod fs;
pub mod identify;
pub mod manifest;
pub mod output;
pub mod pipeline;
pub mod plant;
pub mod reference;
pub mod report;
pub mod robot;
pub mod scope;
pub mod signals;
pub mod study;
pub mod train;
