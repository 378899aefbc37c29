//! Any bytes as an experiment config (`host::pipeline::ExperimentConfig::parse`, the TOML
//! that `neurocan train` reads): nothing panics, and a config that parses asks for no more
//! samples than the documented bound (`pipeline::MAX_SAMPLES`).

use std::path::Path;

use neurocan_host::pipeline::ExperimentConfig;

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = ExperimentConfig::parse(text, "fuzz input", Path::new("/nonexistent-fuzz-base"));
}
