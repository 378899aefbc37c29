//! Helpers the `neurocan` binary's integration tests share: a scratch folder per test and
//! running the binary. (Each test file is its own crate and uses what it needs.)
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// An empty scratch folder `SUITE-TEST` under Cargo's target tmpdir (removed first if an
/// earlier run left it).
pub fn scratch(suite: &str, test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{suite}-{test}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch directory");
    dir
}

/// Run the `neurocan` binary with `args`.
pub fn neurocan(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_neurocan"))
        .args(args)
        .output()
        .expect("neurocan runs")
}
pub mod rig;
