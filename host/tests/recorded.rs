//! Identification from a rig's log: a CSV written by `neurocan simulate` with encoder
//! quantisation and angle noise, angles only (rates and accelerations derived by the
//! documented Savitzky–Golay filter), identifies the pendulum nearly as well as the clean
//! simulated data do.
use std::path::{Path, PathBuf};
use std::process::Command;

use neurocan_host::pipeline::{self, Context, ExperimentConfig, PipelineError};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("neurocan-recorded-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn simulate(out: &Path, extra: &[&str]) {
    // 801 samples: the config's 501 training + 150 validation + 150 test.
    let mut args = vec![
        "simulate",
        "--input",
        "thesis:amplitude=4,seed=2",
        "--duration",
        "8",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let status = Command::new(env!("CARGO_BIN_EXE_neurocan"))
        .args(&args)
        .output()
        .expect("neurocan runs");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
}

fn identify_from(dir: &Path, file: &str) -> Result<[f64; 2], PipelineError> {
    let text = format!(
        r#"
seed = 5
[data.recorded]
format = "csv"
files = ["{file}"]
[network]
hidden = 20
[training]
max_epochs = 60
restarts = 1
# A rig's accelerations are derived, so the identifier is refined on its own simulation
# against the measured angles (the output error needs no derivative).
model = "prediction-then-simulation"
simulation_fit = "angles"
"#
    );
    let config = ExperimentConfig::parse(&text, "recorded.toml", dir)?;
    let mut ctx = Context::new(config, &dir.join(format!("out-{file}")), false)?;
    let id = pipeline::identify(&mut ctx)?;
    let cycle = id.cycles.last().expect("one cycle per file");
    assert_eq!(cycle.source, format!("recorded {file}"));
    assert_eq!(cycle.simulation.diverged_at, None, "{file}");
    Ok(cycle.simulation.angles.fit_percent)
}

#[test]
fn a_quantised_noisy_angles_only_log_identifies_within_the_margin_of_clean_data() {
    let dir = temp_dir("csv");
    simulate(&dir.join("clean.csv"), &[]);
    // A 4096-count encoder (1.5 mrad steps) and 0.5 mrad of noise; no rates in the file.
    simulate(
        &dir.join("rig.csv"),
        &[
            "--encoder-counts",
            "4096",
            "--angle-noise",
            "0.0005",
            "--seed",
            "7",
            "--angles-only",
        ],
    );
    let header = std::fs::read_to_string(dir.join("rig.csv")).unwrap();
    let header = header.lines().find(|l| !l.starts_with('#')).unwrap();
    assert_eq!(header, "time[s],u[N*m],alpha[rad],beta[rad]");

    let clean = identify_from(&dir, "clean.csv").unwrap();
    let rig = identify_from(&dir, "rig.csv").unwrap();
    // The stated margin: the held-out simulation fit of each angle from the rig's log is
    // within 10 percentage points of the fit from clean data, and above 60 %.
    for c in 0..2 {
        assert!(
            rig[c] > clean[c] - 10.0 && rig[c] > 60.0,
            "coordinate {c}: rig {rig:?} vs clean {clean:?}"
        );
    }
    eprintln!("simulation fit alpha/beta (%): clean {clean:?}, rig log {rig:?}");
}

#[test]
fn a_voltage_log_for_a_torque_driven_plant_is_refused_naming_the_file() {
    let dir = temp_dir("unit");
    simulate(
        &dir.join("qube.csv"),
        &[
            "--plant",
            "qube-servo-2",
            "--params",
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/configs/qube-servo-2-voltage.toml"
            ),
            "--x0",
            "0,3.1,0,0",
        ],
    );
    let e = identify_from(&dir, "qube.csv").unwrap_err().to_string();
    assert!(e.contains("qube.csv"), "{e}");
    assert!(e.contains("u[V]") && e.contains("u[N*m]"), "{e}");
}
