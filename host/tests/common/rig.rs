//! A simulated QUBE rig that differs from the configured plant (`tests/rigs/qube-heavy.toml`,
//! read by the simulator that writes its logs and by nothing else): its angle-only logs as a
//! QUBE logs them, and the bootstrap config that names them.

use std::path::{Path, PathBuf};

use super::neurocan;

/// The rig's parameter file.
pub fn rig_params() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/rigs/qube-heavy.toml")
}

/// Simulate one angles-only rig log as a QUBE logs it (2,048-count encoder, 0.5 mrad).
pub fn rig_log(dir: &Path, name: &str, x0: &str, input: &str, duration: &str, seed: u64) {
    let out = dir.join(name);
    let run = neurocan(&[
        "simulate",
        "--params",
        rig_params().to_str().unwrap(),
        "--x0",
        x0,
        "--input",
        input,
        "--duration",
        duration,
        "--encoder-counts",
        "2048",
        "--angle-noise",
        "0.0005",
        "--seed",
        &seed.to_string(),
        "--angles-only",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
}

/// The bootstrap logs in `dir`: five open-loop logs of the thesis signal at 1–5 V
/// (`log1.csv`…), the held-out `heldout.csv` (3 V, another seed) and `drops` near-upright
/// drop records (`drop0.csv`…, released at up to ±0.4 rad, spinning a little, motor driven).
/// Returns the `[data.recorded]` lines without `upright`, and the drop records' names
/// quoted for a TOML list.
pub fn bootstrap_logs(dir: &Path, drops: u64) -> (String, Vec<String>) {
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/qube-servo-2-voltage.toml"),
        dir.join("qube-servo-2-voltage.toml"),
    )
    .unwrap();
    for a in 1..=5u64 {
        rig_log(
            dir,
            &format!("log{a}.csv"),
            "0,3.141592653589793,0,0",
            &format!("thesis:amplitude={a},f_start=0.3,f_end=2.0,wobble=0.3,seed={a}"),
            "8.1",
            a,
        );
    }
    let mut names = Vec::new();
    for k in 0..drops {
        let beta = (k as f64 * 0.37).sin() * 0.4;
        let rate = (k as f64 * 1.3).cos() * 2.0;
        let name = format!("drop{k}.csv");
        rig_log(
            dir,
            &name,
            &format!("0,{beta},0,{rate}"),
            &format!("aprbs:amplitude=10,min_hold=2,max_hold=6,seed={k}"),
            "0.6",
            100 + k,
        );
        names.push(format!("\"{name}\""));
    }
    rig_log(
        dir,
        "heldout.csv",
        "0,3.141592653589793,0,0",
        "thesis:amplitude=3,f_start=0.3,f_end=2.0,wobble=0.3,seed=99",
        "5.01",
        77,
    );
    let logs = "format = \"csv\"\nfiles = [\"log1.csv\", \"log2.csv\", \"log3.csv\", \"log4.csv\", \"log5.csv\"]\ntest = \"heldout.csv\"\n";
    (logs.to_string(), names)
}

/// A QUBE config in `dir` with `params` as its `[plant]` parameter file and `recorded`
/// appended; the demos off, start at 15°.
pub fn config(dir: &Path, name: &str, params: &str, recorded: &str) -> PathBuf {
    let text = format!(
        "# The servo run on the rig's design falls (see issue 22's note): not what this tests.\n\
         failures_expected = true\n\
         [plant]\nname = \"qube-servo-2\"\nparams = \"{params}\"\n\
         [excitation]\namplitudes = [1.0, 2.0, 3.0, 4.0, 5.0]\n\
         signal = {{ kind = \"thesis\", amplitude = 1.0, f_start = 0.3, f_end = 2.0, wobble = 0.3, seed = 0 }}\n\
         [demos]\nenabled = false\n[control]\nstart_deg = 15.0\n{recorded}"
    );
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}
