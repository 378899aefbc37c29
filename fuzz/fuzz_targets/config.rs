//! cargo-fuzz entry of `neurocan_tests::fuzz::config` (tests/src/fuzz/config.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/config/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::config::run(data));
