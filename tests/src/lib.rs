//! System tests live in `tests/`; the library holds what they share with other crates:
//! [`fuzz`], the harnesses of the `cargo fuzz` targets, which `tests/fuzz_regressions.rs`
//! replays on the stable toolchain.
pub mod fuzz;
