//! A rig's recorded data reach what gets deployed: logs and near-upright drop records of a
//! rig that differs from the configured plant (`tests/rigs/qube-heavy.toml`, read by the
//! simulator that writes the logs and by nothing else) change the deployed nets and
//! controllers, and the report says what the design was made from and that its "true"
//! comparisons are against the configured plant, not the rig. The identifier kept from
//! those angle-only logs simulates the rig's own held-out log to at least 85 % per angle.

use std::path::Path;
use std::process::Output;

mod common;

use common::rig::{bootstrap_logs, config};
use common::{neurocan, scratch};

const SUITE: &str = "rig_design";

/// The configured plant: the nominal QUBE with the voltage drive (not the rig).
const NOMINAL: &str = "qube-servo-2-voltage.toml";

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
    let (logs, drops) = bootstrap_logs(&dir, 20);
    let nominal = config(&dir, "nominal.toml", NOMINAL, "");
    let rig = config(
        &dir,
        "rig.toml",
        NOMINAL,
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
        NOMINAL,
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
