//! cargo-fuzz entry of `neurocan_tests::fuzz::candump` (tests/src/fuzz/candump.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/candump/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::candump::run(data));
