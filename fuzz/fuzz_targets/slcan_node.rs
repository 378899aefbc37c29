//! cargo-fuzz entry of `neurocan_tests::fuzz::slcan_node` (tests/src/fuzz/slcan_node.rs): the harness
//! and its invariants live there, so that stable `cargo test` replays `regressions/slcan_node/` too.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| neurocan_tests::fuzz::slcan_node::run(data));
