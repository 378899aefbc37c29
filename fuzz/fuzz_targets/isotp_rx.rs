//! cargo-fuzz entry of `neurocan_tests::fuzz::isotp_rx` (tests/src/fuzz/isotp_rx.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/isotp_rx/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::isotp_rx::run(data));
