//! The fuzz harnesses: one module per `cargo fuzz` target of `fuzz/`, each a `run(&[u8])`
//! that panics where an invariant does not hold (the module docs say which).
//!
//! `fuzz/fuzz_targets/NAME.rs` hands libFuzzer's inputs to `NAME::run`; `tests/tests/
//! fuzz_regressions.rs` replays every checked-in input of `fuzz/regressions/NAME/` through the
//! same function on the stable toolchain, so a crash found once stays fixed in `cargo xtask
//! test --tier unit` as well as in the fuzz tier. [`TARGETS`] lists them; a target added here
//! and not there fails that test.
pub mod candump;
pub mod config;
pub mod csv;
pub mod frame_decode;
pub mod isotp_rx;
pub mod model_decode;
pub mod node_frames;
pub mod slcan_lines;
pub mod slcan_node;

/// A harness: one input, a panic where an invariant does not hold.
pub type Harness = fn(&[u8]);

/// Every harness by target name, as `fuzz/Cargo.toml` names the binaries.
pub const TARGETS: &[(&str, Harness)] = &[
    ("candump", candump::run),
    ("config", config::run),
    ("csv", csv::run),
    ("frame_decode", frame_decode::run),
    ("isotp_rx", isotp_rx::run),
    ("model_decode", model_decode::run),
    ("node_frames", node_frames::run),
    ("slcan_lines", slcan_lines::run),
    ("slcan_node", slcan_node::run),
];
