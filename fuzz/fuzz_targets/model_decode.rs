//! cargo-fuzz entry of `neurocan_tests::fuzz::model_decode` (tests/src/fuzz/model_decode.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/model_decode/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::model_decode::run(data));
