//! `neurocan simulate` and `neurocan train` from the outside: outputs and error messages.
use std::path::PathBuf;
use std::process::Command;

use neurocan_host::data::read_csv;

fn neurocan(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_neurocan"))
        .args(args)
        .output()
        .expect("neurocan runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("neurocan-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn simulate_writes_a_trajectory_in_the_documented_format() {
    let out = temp("sim.csv");
    let (ok, _, err) = neurocan(&[
        "simulate",
        "--plant",
        "qube-servo-2",
        "--x0",
        "0,0.1,0,0",
        "--input",
        "sine:amplitude=0.01,frequency=1",
        "--duration",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let t = read_csv(std::io::BufReader::new(std::fs::File::open(&out).unwrap())).unwrap();
    assert_eq!(t.len(), 101);
    assert_eq!(t.q[0], [0.0, 0.1]);
    // Started near upright with a tiny input: the pendulum falls away from upright.
    assert!(t.q[100][1].abs() > 0.1);

    // A logged input CSV is accepted too.
    let (ok, _, err) = neurocan(&[
        "simulate",
        "--plant",
        "first-order",
        "--input",
        out.to_str().unwrap(),
        "--duration",
        "0.5",
        "--out",
        temp("fo.csv").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
}

#[test]
fn bad_arguments_are_named() {
    let out = temp("bad.csv");
    let out = out.to_str().unwrap();
    let (ok, _, err) = neurocan(&[
        "simulate",
        "--plant",
        "segway",
        "--input",
        "zero",
        "--duration",
        "1",
        "--out",
        out,
    ]);
    assert!(
        !ok && err.contains("segway") && err.contains("thesis-lab"),
        "{err}"
    );
    let (ok, _, err) = neurocan(&[
        "simulate",
        "--input",
        "zero",
        "--duration",
        "1",
        "--dt",
        "0",
        "--out",
        out,
    ]);
    assert!(!ok && err.contains("--dt"), "{err}");
    let (ok, _, err) = neurocan(&[
        "simulate",
        "--input",
        "zero",
        "--duration",
        "-1",
        "--out",
        out,
    ]);
    assert!(!ok && err.contains("--duration"), "{err}");
    let (ok, _, err) = neurocan(&[
        "simulate",
        "--input",
        "chirp:amplitude=1,f_end=2",
        "--duration",
        "1",
        "--out",
        out,
    ]);
    assert!(!ok && err.contains("f_start"), "{err}");
    let params = temp("p.toml");
    std::fs::write(&params, "pendulum_mass = \"heavy\"\n").unwrap();
    let (ok, _, err) = neurocan(&[
        "simulate",
        "--params",
        params.to_str().unwrap(),
        "--input",
        "zero",
        "--duration",
        "1",
        "--out",
        out,
    ]);
    assert!(
        !ok && err.contains("pendulum_mass") && err.contains("p.toml"),
        "{err}"
    );
    let config = temp("c.toml");
    std::fs::write(&config, "[training]\nmax_epochs = \"many\"\n").unwrap();
    let (ok, _, err) = neurocan(&["train", "--config", config.to_str().unwrap(), "--quiet"]);
    assert!(
        !ok && err.contains("max_epochs") && err.contains("c.toml"),
        "{err}"
    );
}
