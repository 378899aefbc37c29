//! cargo-fuzz entry of `neurocan_tests::fuzz::slcan_lines` (tests/src/fuzz/slcan_lines.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/slcan_lines/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::slcan_lines::run(data));
