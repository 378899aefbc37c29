//! The config a cycle trains from: the rig's bootstrap config with its near-upright records
//! replaced by the cycle's closed-loop logs.
//!
//! # The rule a caller relies on
//!
//! The derived config is the bootstrap config's own TOML with three changes, and nothing
//! else: `[data.recorded] upright` names the cycle's candump logs (`upright_format =
//! "candump"`, the logged `node`, `upright_delay` = the bootstrap's `[control] delay` (the
//! loop's sensor delay, so each logged state is paired with the input that moved it), and
//! `period` when the logs are read by sample index), and
//! every relative path the bootstrap names (`[plant] params`, `[data.recorded] files` and
//! `test`) is rewritten relative to the folder the derived config is written to, so the file
//! runs from there with `neurocan train --config` and holds no absolute path the bootstrap did
//! not hold itself. No rig parameter enters it: the plant it names is the bootstrap's.
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context, Result};
use toml::{Table, Value};

/// How the cycle's logs are timed when they are read back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LogTime {
    /// Sample k at k · period (s): a lockstep loop, whose time stamps are the host's and
    /// not the plant's.
    Sequence(f64),
    /// The log's own time stamps (a real-time loop on hardware).
    Stamps,
}

/// The bootstrap config `bootstrap` (read from `bootstrap_dir`) with its near-upright
/// records replaced by `logs` (file names inside `dir`, where the result is written).
pub fn derive(
    bootstrap: &Table,
    bootstrap_dir: &Path,
    dir: &Path,
    logs: &[PathBuf],
    node: u8,
    time: LogTime,
) -> Result<Table> {
    let mut config = bootstrap.clone();
    let delay = bootstrap
        .get("control")
        .and_then(|c| c.get("delay"))
        .and_then(Value::as_integer)
        .unwrap_or(0);
    let dir = std::fs::canonicalize(dir).with_context(|| format!("{}", dir.display()))?;
    let rebase = |value: &mut Value, key: &str| -> Result<()> {
        let Value::String(text) = value else {
            bail!("{key} must be a string (a path)");
        };
        let path = Path::new(text.as_str());
        if path.is_relative() {
            let full = bootstrap_dir.join(path);
            let full = std::fs::canonicalize(&full)
                .with_context(|| format!("{key} = {text:?}: {}", full.display()))?;
            *text = relative(&full, &dir).display().to_string();
        }
        Ok(())
    };
    if let Some(Value::Table(plant)) = config.get_mut("plant") {
        if let Some(params) = plant.get_mut("params") {
            rebase(params, "[plant] params")?;
        }
    }
    let recorded = config
        .get_mut("data")
        .and_then(Value::as_table_mut)
        .and_then(|d| d.get_mut("recorded"))
        .and_then(Value::as_table_mut)
        .context(
            "the bootstrap config has no [data.recorded]: a cycle identifies from the rig's \
             logs (its open-loop logs in `files`, its drop records in `upright`)",
        )?;
    if let Some(Value::Array(files)) = recorded.get_mut("files") {
        for file in files.iter_mut() {
            rebase(file, "[data.recorded] files")?;
        }
    }
    if let Some(test) = recorded.get_mut("test") {
        rebase(test, "[data.recorded] test")?;
    }
    recorded.insert(
        "upright".into(),
        Value::Array(
            logs.iter()
                .map(|l| Value::String(l.display().to_string()))
                .collect(),
        ),
    );
    recorded.insert("upright_format".into(), Value::String("candump".into()));
    recorded.insert("upright_delay".into(), Value::Integer(delay));
    recorded.insert("node".into(), Value::Integer(i64::from(node)));
    match time {
        LogTime::Sequence(period) => {
            recorded.insert("period".into(), Value::Float(period));
        }
        LogTime::Stamps => {
            recorded.remove("period");
        }
    }
    Ok(config)
}

/// `target` relative to `base` (both absolute and canonical).
fn relative(target: &Path, base: &Path) -> PathBuf {
    let target: Vec<Component> = target.components().collect();
    let base: Vec<Component> = base.components().collect();
    let common = target.iter().zip(&base).take_while(|(a, b)| a == b).count();
    let mut out = PathBuf::new();
    for _ in common..base.len() {
        out.push("..");
    }
    for c in &target[common..] {
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_relative_path_climbs_to_the_common_folder() {
        assert_eq!(
            relative(
                Path::new("/a/b/rig/log1.csv"),
                Path::new("/a/b/out/cycle-1")
            ),
            PathBuf::from("../../rig/log1.csv")
        );
        assert_eq!(
            relative(Path::new("/a/x.csv"), Path::new("/a")),
            PathBuf::from("x.csv")
        );
    }

    #[test]
    fn the_derived_config_names_the_logs_and_runs_from_its_folder() {
        let root =
            std::env::temp_dir().join(format!("neurocan-cycle-config-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(root.join("rig")).unwrap();
        std::fs::create_dir_all(root.join("out/cycle-1")).unwrap();
        for f in ["log1.csv", "held.csv", "params.toml"] {
            std::fs::write(root.join("rig").join(f), "x").unwrap();
        }
        let bootstrap: Table = toml::from_str(
            "[plant]\nname = \"qube-servo-2\"\nparams = \"params.toml\"\n\
             [data.recorded]\nformat = \"csv\"\nfiles = [\"log1.csv\"]\ntest = \"held.csv\"\n\
             upright = [\"drop1.csv\"]\n",
        )
        .unwrap();
        let derived = derive(
            &bootstrap,
            &root.join("rig"),
            &root.join("out/cycle-1"),
            &[PathBuf::from("run-1.log")],
            3,
            LogTime::Sequence(0.01),
        )
        .unwrap();
        let recorded = derived["data"]["recorded"].as_table().unwrap();
        assert_eq!(recorded["files"][0].as_str(), Some("../../rig/log1.csv"));
        assert_eq!(recorded["test"].as_str(), Some("../../rig/held.csv"));
        assert_eq!(recorded["upright"][0].as_str(), Some("run-1.log"));
        assert_eq!(recorded["upright_format"].as_str(), Some("candump"));
        assert_eq!(recorded["node"].as_integer(), Some(3));
        assert_eq!(recorded["period"].as_float(), Some(0.01));
        assert_eq!(
            derived["plant"]["params"].as_str(),
            Some("../../rig/params.toml")
        );
        // A bootstrap without recorded data is refused, naming the table.
        let simulated: Table = toml::from_str("[plant]\nname = \"qube-servo-2\"\n").unwrap();
        let error = derive(&simulated, &root, &root, &[], 1, LogTime::Stamps).unwrap_err();
        assert!(error.to_string().contains("[data.recorded]"), "{error}");
        // A missing file is named.
        let mut broken = bootstrap.clone();
        broken["data"]["recorded"]["test"] = Value::String("gone.csv".into());
        let error = derive(&broken, &root.join("rig"), &root, &[], 1, LogTime::Stamps).unwrap_err();
        assert!(format!("{error:#}").contains("gone.csv"), "{error:#}");
        let _ = std::fs::remove_dir_all(&root);
    }
}
