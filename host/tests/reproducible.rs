//! A deployed file's bytes depend only on what it deploys and on named inputs: the same
//! design made from two different folders (config and parameter file copied, run by their
//! absolute paths) gives byte-identical model, controller and deployment files, and none
//! of them holds a path of the machine that made it.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

use common::scratch;

const SUITE: &str = "reproducible";

/// Copy the QUBE config and its parameter file into `dir`, train from there, return `out`.
fn train_in(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    for name in ["qube-servo-2.toml", "qube-servo-2-voltage.toml"] {
        std::fs::copy(configs.join(name), dir.join(name)).unwrap();
    }
    let out = dir.join("run");
    let run = Command::new(env!("CARGO_BIN_EXE_neurocan"))
        .arg("train")
        .arg("--quiet")
        .arg("--config")
        .arg(dir.join("qube-servo-2.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .expect("neurocan runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    out
}

/// The deployed artefacts of a run folder: every model and controller file and the
/// deployment description, by name.
fn artefacts(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            name.ends_with(".ncan") || name == "deployment.json"
        })
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    files.sort();
    files
}

#[test]
fn one_design_made_in_two_folders_has_the_same_bytes_and_no_paths() {
    let root = scratch(SUITE, "two-folders");
    let a = train_in(&root.join("first"));
    let b = train_in(&root.join("second/deeper/folder"));
    for out in [&a, &b] {
        // The report holds timings, so it is not byte-identical; but no path either.
        let report = std::fs::read_to_string(out.join("report.md")).unwrap();
        let root_text = root.display().to_string();
        assert!(
            !report.contains(&root_text) && !report.contains(env!("CARGO_MANIFEST_DIR")),
            "report.md holds a machine path"
        );
    }
    let (a, b) = (artefacts(&a), artefacts(&b));
    let names: Vec<_> = a.iter().map(|(n, _)| n.as_str()).collect();
    for expected in [
        "controller-lqr.ncan",
        "n_u.ncan",
        "identifier.ncan",
        "deployment.json",
    ] {
        assert!(names.contains(&expected), "{expected} written: {names:?}");
    }
    assert_eq!(a.len(), b.len());
    let root_text = root.display().to_string();
    for ((name, bytes_a), (name_b, bytes_b)) in a.iter().zip(&b) {
        assert_eq!(name, name_b);
        assert!(bytes_a == bytes_b, "{name} differs between the two folders");
        let text = String::from_utf8_lossy(bytes_a);
        assert!(
            !text.contains(&root_text) && !text.contains(env!("CARGO_MANIFEST_DIR")),
            "{name} holds a machine path"
        );
    }
}
