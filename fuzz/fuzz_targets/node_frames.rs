//! cargo-fuzz entry of `neurocan_tests::fuzz::node_frames` (tests/src/fuzz/node_frames.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/node_frames/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::node_frames::run(data));
