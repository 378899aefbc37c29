//! Output safety, run as the real binary: a folder writer (`train`, `demo`, `study`)
//! replaces only a folder NeuroCAN wrote itself, and every single-file writer (`model
//! import`, `model export`, `simulate`) refuses a target that is not a regular file and
//! names the file when the disk is full. See `neurocan_host::output` and `neurocan_host::fs`.
//!
//! The device-node and full-disk cases need root (`mknod`, `mount -t tmpfs`). They make
//! their own node and their own tmpfs in a scratch folder, never touch the machine's /dev,
//! and unmount what they mounted. Without root they print that they were skipped and why;
//! with `NEUROCAN_ROOT_TESTS=1` (set by `.ci/run`, which runs as root) not being root fails.

use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use neurocan_shared::model::{Activation, ModelFile};

mod common;

use common::{neurocan, scratch};

const SUITE: &str = "output_safety";

fn path_str(path: &Path) -> &str {
    path.to_str().expect("utf-8 scratch path")
}

/// Asserts a failed run whose error names `path` and says `what`.
fn assert_refused(out: &Output, path: &Path, what: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "must fail: {stderr}");
    assert!(
        stderr.contains(&path.display().to_string()),
        "names {}: {stderr}",
        path.display()
    );
    assert!(stderr.contains(what), "says {what:?}: {stderr}");
}

/// A small binary model and its JSON export, the inputs of the single-file writers.
fn model_and_json(dir: &Path) -> (PathBuf, PathBuf) {
    let weights = (0..(2 * 3 + 3 + 3 + 1)).map(|i| i as f32 * 0.1).collect();
    let model = ModelFile::mlp("safety", 2, 3, 1, Activation::Tanh, true, weights);
    let binary = dir.join("net.ncan");
    std::fs::write(&binary, model.to_bytes().unwrap()).unwrap();
    let json = dir.join("net.json");
    let out = neurocan(&[
        "model",
        "export",
        path_str(&binary),
        "--json",
        "-o",
        path_str(&json),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (binary, json)
}

/// The three single-file writers, each writing to `target`.
fn single_file_writes(binary: &Path, json: &Path, target: &Path) -> Vec<(&'static str, Output)> {
    let t = path_str(target);
    vec![
        (
            "model import",
            neurocan(&["model", "import", path_str(json), "-o", t]),
        ),
        (
            "model export",
            neurocan(&["model", "export", path_str(binary), "--json", "-o", t]),
        ),
        (
            "simulate",
            neurocan(&[
                "simulate",
                "--input",
                "thesis:amplitude=1",
                "--duration",
                "0.1",
                "-o",
                t,
            ]),
        ),
    ]
}

/// Whether this process may make device nodes and mount a tmpfs; panics when the caller
/// demanded root (`NEUROCAN_ROOT_TESTS=1`) and this is not root.
fn root_or_skip(test: &str, needs: &str) -> bool {
    let uid = Command::new("id").arg("-u").output().expect("id runs");
    let is_root = String::from_utf8_lossy(&uid.stdout).trim() == "0";
    if !is_root {
        assert!(
            std::env::var_os("NEUROCAN_ROOT_TESTS").is_none(),
            "{test}: NEUROCAN_ROOT_TESTS is set but this is not root ({needs} needs root)"
        );
        eprintln!("SKIPPED {test}: {needs} needs root (run as root, as CI does)");
    }
    is_root
}

#[test]
fn train_refuses_a_users_folder_and_changes_nothing() {
    let dir = scratch(SUITE, "train-foreign");
    let out = dir.join("thatfolder");
    std::fs::create_dir_all(out.join("src")).unwrap();
    std::fs::write(out.join("precious.txt"), "mine").unwrap();
    std::fs::write(out.join("src/main.c"), "int main;").unwrap();
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/ci.toml");
    let run = neurocan(&["train", "--config", config, "--out", path_str(&out)]);
    assert_refused(&run, &out.join("precious.txt"), "manifest");
    assert_eq!(
        std::fs::read_to_string(out.join("precious.txt")).unwrap(),
        "mine"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("src/main.c")).unwrap(),
        "int main;"
    );
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        names,
        vec!["thatfolder"],
        "no staging folder left next to it"
    );
}

#[test]
fn demo_replaces_its_own_folder_and_refuses_it_once_a_user_added_a_file() {
    let dir = scratch(SUITE, "demo-own");
    let out = dir.join("demos");
    let demo = |out: &Path| neurocan(&["demo", "perceptron", "--quick", "--out", path_str(out)]);
    let first = demo(&out);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    assert!(out.join("manifest.json").is_file());
    let again = demo(&out);
    assert!(
        again.status.success(),
        "own folder: {}",
        String::from_utf8_lossy(&again.stderr)
    );
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let refused = demo(&out);
    assert_refused(&refused, &out.join("notes.txt"), "manifest");
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
}

#[test]
fn single_file_writers_refuse_folders_fifos_and_links_to_them() {
    let dir = scratch(SUITE, "not-a-file");
    let (binary, json) = model_and_json(&dir);
    let folder = dir.join("a-folder");
    std::fs::create_dir(&folder).unwrap();
    std::fs::write(folder.join("keep.txt"), "mine").unwrap();
    let fifo = dir.join("a-fifo");
    let made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo runs");
    assert!(made.success());
    let link = dir.join("link-to-folder");
    std::os::unix::fs::symlink(&folder, &link).unwrap();
    let dangling_dir_link = dir.join("link-to-fifo");
    std::os::unix::fs::symlink(&fifo, &dangling_dir_link).unwrap();
    for (target, what) in [
        (&folder, "folder"),
        (&fifo, "FIFO"),
        (&link, "folder"),
        (&dangling_dir_link, "FIFO"),
    ] {
        for (command, run) in single_file_writes(&binary, &json, target) {
            assert_refused(&run, target, what);
            let _ = command;
        }
    }
    assert_eq!(
        std::fs::read_to_string(folder.join("keep.txt")).unwrap(),
        "mine"
    );
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
}

#[test]
fn single_file_writers_replace_a_regular_file_and_write_through_a_link_to_one() {
    let dir = scratch(SUITE, "regular");
    let (binary, json) = model_and_json(&dir);
    let file = dir.join("old.ncan");
    std::fs::write(&file, "old").unwrap();
    let link = dir.join("link.ncan");
    std::os::unix::fs::symlink(&file, &link).unwrap();
    for target in [&file, &link] {
        for (command, run) in single_file_writes(&binary, &json, target) {
            assert!(
                run.status.success(),
                "{command} -o {}: {}",
                target.display(),
                String::from_utf8_lossy(&run.stderr)
            );
        }
    }
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(
        std::fs::read(&file).unwrap().len() > 3,
        "the link's target was written"
    );
}

#[test]
fn writers_refuse_a_device_node_and_leave_it_a_device() {
    if !root_or_skip("writers_refuse_a_device_node", "mknod") {
        return;
    }
    let dir = scratch(SUITE, "device");
    let (binary, json) = model_and_json(&dir);
    // A node of our own with /dev/full's numbers (char 1:7), in the scratch folder.
    let node = dir.join("full-node");
    let made = Command::new("mknod")
        .arg(&node)
        .args(["c", "1", "7"])
        .status()
        .expect("mknod runs");
    assert!(made.success());
    for (_, run) in single_file_writes(&binary, &json, &node) {
        assert_refused(&run, &node, "character device");
    }
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/ci.toml");
    let train = neurocan(&["train", "--config", config, "--out", path_str(&node)]);
    assert_refused(&train, &node, "not a folder");
    assert!(std::fs::symlink_metadata(&node)
        .unwrap()
        .file_type()
        .is_char_device());
    std::fs::remove_file(&node).unwrap();
}

#[test]
fn a_full_disk_fails_and_names_the_file() {
    if !root_or_skip("a_full_disk_fails_and_names_the_file", "mount -t tmpfs") {
        return;
    }
    let dir = scratch(SUITE, "full");
    let (binary, json) = model_and_json(&dir);
    let disk = dir.join("tiny");
    std::fs::create_dir(&disk).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
        .arg(&disk)
        .status()
        .expect("mount runs");
    assert!(mounted.success(), "mount -t tmpfs failed");
    // Fill it to the brim (dd stops with "No space left on device").
    let _ = Command::new("dd")
        .arg("if=/dev/zero")
        .arg(format!("of={}", disk.join("fill").display()))
        .arg("bs=4096")
        .output();
    let target = disk.join("out.ncan");
    let runs = single_file_writes(&binary, &json, &target);
    let leftovers: Vec<_> = std::fs::read_dir(&disk)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let unmounted = Command::new("umount").arg(&disk).status();
    for (_, run) in &runs {
        assert_refused(run, &target, "No space left on device");
    }
    assert_eq!(leftovers, vec!["fill"], "no temporary or partial file left");
    assert!(unmounted.expect("umount runs").success());
}
