//! cargo-fuzz entry of `neurocan_tests::fuzz::csv` (tests/src/fuzz/csv.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/csv/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::csv::run(data));
