//! A rig's recorded data reach what gets deployed: logs and near-upright drop records of a
//! rig that differs from the configured plant (`tests/rigs/qube-heavy.toml`, read by the
//! simulator that writes the logs and by nothing else) change the deployed nets and
//! controllers, and the report says what the design was made from and that its "true"
//! comparisons are against the configured plant, not the rig. The identifier kept from
//! those angle-only logs simulates the rig's own held-out log to at least 85 % per angle.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;

use common::{neurocan, scratch};

const SUITE: &str = "rig_design";

fn rig_params() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/rigs/qube-heavy.toml")
}

/// Simulate one angles-only rig log as a QUBE logs it (2,048-count encoder, 0.5 mrad).
fn rig_log(dir: &Path, name: &str, x0: &str, input: &str, duration: &str, seed: u64) {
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

/// A QUBE config (nominal plant) with `recorded` appended; the demos off, start at 15°.
fn config(dir: &Path, name: &str, recorded: &str) -> PathBuf {
    let text = format!(
        "# The servo run on the rig's design falls (see issue 22's note): not what this tests.\n\
         failures_expected = true\n\
         [plant]\nname = \"qube-servo-2\"\nparams = \"qube-servo-2-voltage.toml\"\n\
         [excitation]\namplitudes = [1.0, 2.0, 3.0, 4.0, 5.0]\n\
         signal = {{ kind = \"thesis\", amplitude = 1.0, f_start = 0.3, f_end = 2.0, wobble = 0.3, seed = 0 }}\n\
         [demos]\nenabled = false\n[control]\nstart_deg = 15.0\n{recorded}"
    );
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn train(config: &Path, out: &Path) -> Output {
    neurocan(&[
        "train",
        "--quiet",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

/// The summary's held-out simulation fits `[α, β]` (%): "… fits α A % and β B %".
fn held_out_fits(report: &str) -> [f64; 2] {
    let line = report
        .lines()
        .find(|l| l.starts_with("- Identification:"))
        .expect("summary line");
    let number_after = |key: &str| -> f64 {
        let at = line.find(key).unwrap_or_else(|| panic!("{key} in {line}")) + key.len();
        line[at..]
            .split_whitespace()
            .next()
            .and_then(|w| w.parse().ok())
            .unwrap_or_else(|| panic!("a number after {key} in {line}"))
    };
    [number_after("fits α "), number_after("and β ")]
}

fn bytes_of(out: &Path, file: &str) -> Vec<u8> {
    std::fs::read(out.join(file)).unwrap()
}

#[test]
fn a_rigs_logs_and_drop_records_change_what_gets_deployed() {
    let dir = scratch(SUITE, "deployed");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/qube-servo-2-voltage.toml"),
        dir.join("qube-servo-2-voltage.toml"),
    )
    .unwrap();
    for a in 1..=5u64 {
        rig_log(
            &dir,
            &format!("log{a}.csv"),
            "0,3.141592653589793,0,0",
            &format!("thesis:amplitude={a},f_start=0.3,f_end=2.0,wobble=0.3,seed={a}"),
            "8.1",
            a,
        );
    }
    let mut drops = Vec::new();
    for k in 0..20u64 {
        // Released at up to ±0.4 rad from upright, spinning a little, motor driven.
        let beta = (k as f64 * 0.37).sin() * 0.4;
        let rate = (k as f64 * 1.3).cos() * 2.0;
        let name = format!("drop{k}.csv");
        rig_log(
            &dir,
            &name,
            &format!("0,{beta},0,{rate}"),
            &format!("aprbs:amplitude=10,min_hold=2,max_hold=6,seed={k}"),
            "0.6",
            100 + k,
        );
        drops.push(format!("\"{name}\""));
    }
    // The rig's own held-out log: the [test] signal's kind and amplitude, another seed.
    rig_log(
        &dir,
        "heldout.csv",
        "0,3.141592653589793,0,0",
        "thesis:amplitude=3,f_start=0.3,f_end=2.0,wobble=0.3,seed=99",
        "5.01",
        77,
    );
    let logs = "format = \"csv\"\nfiles = [\"log1.csv\", \"log2.csv\", \"log3.csv\", \"log4.csv\", \"log5.csv\"]\ntest = \"heldout.csv\"\n";
    let nominal = config(&dir, "nominal.toml", "");
    let rig = config(
        &dir,
        "rig.toml",
        &format!("[data.recorded]\n{logs}upright = [{}]\n", drops.join(", ")),
    );
    let (nominal_out, rig_out) = (dir.join("run-nominal"), dir.join("run-rig"));
    for (config, out) in [(&nominal, &nominal_out), (&rig, &rig_out)] {
        let run = train(config, out);
        assert!(
            out.join("deployment.json").is_file(),
            "{}: {}",
            config.display(),
            String::from_utf8_lossy(&run.stderr)
        );
    }
    for file in [
        "identifier_upright.ncan",
        "n_u.ncan",
        "n_cr.ncan",
        "controller-lqr.ncan",
        "controller-nctc-arm.ncan",
    ] {
        assert!(
            bytes_of(&nominal_out, file) != bytes_of(&rig_out, file),
            "{file}: the rig's data did not change it"
        );
    }
    let report = std::fs::read_to_string(rig_out.join("report.md")).unwrap();
    assert!(
        report.contains("20 recorded near-upright records"),
        "{report}"
    );
    assert!(
        report.contains("not the rig"),
        "names what it compares against"
    );
    // Issue 22 item 3: from angle-only QUBE logs the kept identifier simulates the rig's own
    // held-out log to at least 85 % on each angle.
    assert!(report.contains("the rig's own held-out log `heldout.csv`"));
    let fits = held_out_fits(&report);
    assert!(
        fits.iter().all(|&f| f >= 85.0),
        "held-out simulation fit on the rig's own log: {fits:?}"
    );

    // Too few drop records: a clear error naming the figure, not a useless model.
    let few = config(
        &dir,
        "few.toml",
        &format!("[data.recorded]\n{logs}upright = [\"drop0.csv\", \"drop1.csv\"]\n"),
    );
    let run = train(&few, &dir.join("run-few"));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains("2 record(s)") && stderr.contains("at least 5"),
        "{stderr}"
    );
}
