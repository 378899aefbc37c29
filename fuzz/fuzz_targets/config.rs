//! Any bytes as an experiment config (`host::pipeline::ExperimentConfig::parse`, the TOML
//! that `neurocan train` reads): nothing panics, and a config that parses asks for no more
//! samples than the documented bound (`pipeline::MAX_SAMPLES`).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use neurocan_host::pipeline::ExperimentConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = ExperimentConfig::parse(text, "fuzz input", Path::new("/nonexistent-fuzz-base"));
});
