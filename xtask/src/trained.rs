//! The trained controllers the test tiers deploy: the artefacts of a real `neurocan train`.
//!
//! [`artefacts`] builds the release `neurocan` and `fw-sim`, then reuses `out/` when it is
//! current (its `deployment.json` was written by the very `neurocan` binary just built, so
//! its controllers are what this code designs: `cargo xtask train` was run on this build),
//! and otherwise runs `neurocan train --config host/configs/ci.toml --out target/trained`
//! (the default experiment without the demos, a few seconds).
//! It prints which folder it uses and why, and the CRC of every file in it.
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result};

use crate::util::{cargo, exec, root};

/// The release binaries of the host side.
pub struct HostBinaries {
    /// `target/release/neurocan`.
    pub neurocan: PathBuf,
    /// `target/release/fw-sim`.
    pub fw_sim: PathBuf,
}

/// Build the release `neurocan` and `fw-sim` (once per tier; cargo skips what is current).
pub fn build_host() -> Result<HostBinaries> {
    exec(cargo().args([
        "build",
        "--release",
        "--package",
        "fw-sim",
        "--package",
        "neurocan-host",
        "--bin",
        "fw-sim",
        "--bin",
        "neurocan",
    ]))?;
    let release = root().join("target/release");
    Ok(HostBinaries {
        neurocan: release.join("neurocan"),
        fw_sim: release.join("fw-sim"),
    })
}

fn crc_of_file(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&bytes);
    Ok(format!("{crc:#010x}"))
}

/// Why `dir` cannot be reused, or `None` if it can.
fn stale_reason(dir: &Path, binary_crc: &str) -> Option<String> {
    let path = dir.join("deployment.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(_) => return Some(format!("{} does not exist", path.display())),
    };
    let json: serde_json::Value = match serde_json::from_str(&text) {
        Ok(json) => json,
        Err(e) => return Some(format!("{}: {e}", path.display())),
    };
    let written_by = json["producer"]["binary_crc"].as_str().unwrap_or("");
    if written_by != binary_crc {
        return Some(format!(
            "{} was written by neurocan {written_by}, the current build is {binary_crc}",
            path.display()
        ));
    }
    None
}

/// The folder of trained controllers to deploy (see the module doc).
pub fn artefacts(host: &HostBinaries) -> Result<PathBuf> {
    let binary_crc = crc_of_file(&host.neurocan)?;
    let out = root().join("out");
    let dir = match stale_reason(&out, &binary_crc) {
        None => {
            eprintln!(
                "trained: reusing {} (written by this neurocan build)",
                out.display()
            );
            out
        }
        Some(reason) => {
            let dir = root().join("target/trained");
            eprintln!(
                "trained: not reusing out/ ({reason}); training into {}",
                dir.display()
            );
            // Always trained afresh (seconds): ci.toml may have changed since the last run.
            exec(
                Command::new(&host.neurocan)
                    .current_dir(root())
                    .args([
                        "train",
                        "--quiet",
                        "--config",
                        "host/configs/ci.toml",
                        "--out",
                    ])
                    .arg(&dir),
            )?;
            dir
        }
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "ncan"))
        .collect();
    files.sort();
    for file in &files {
        let bytes = std::fs::read(file)?;
        let crc = bytes
            .len()
            .checked_sub(4)
            .map(|at| u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]))
            .unwrap_or(0);
        eprintln!(
            "trained: {} {} bytes, CRC {crc:#010x}",
            file.file_name().unwrap_or_default().to_string_lossy(),
            bytes.len()
        );
    }
    Ok(dir)
}
