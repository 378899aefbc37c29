//! cargo-fuzz entry of `neurocan_tests::fuzz::frame_decode` (tests/src/fuzz/frame_decode.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/frame_decode/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::frame_decode::run(data));
