//! The identification pipeline end to end on a small experiment: deterministic for a seed,
//! validated through the firmware's f32 net, and stopping cleanly on divergence.
use std::path::{Path, PathBuf};

use neurocan_firmware::nn::Mlp;
use neurocan_host::pipeline::{self, Context, ExperimentConfig, PipelineError};
use neurocan_shared::model::decode;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("neurocan-identify-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn small_config(extra: &str) -> ExperimentConfig {
    let text = format!(
        r#"
seed = 3
[data]
train_samples = 301
validation_samples = 60
test_samples = 60
[excitation]
amplitudes = [2.0, 4.0]
[test]
samples = 301
[network]
hidden = 20
[training]
max_epochs = 30
restarts = 1
{extra}
"#
    );
    ExperimentConfig::parse(&text, "small.toml", Path::new(".")).expect("valid config")
}

#[test]
fn identification_is_deterministic_and_runs_through_the_firmware_net() {
    let (a, b) = (temp_dir("a"), temp_dir("b"));
    // The identification stage alone (later stages have their own tests).
    let identify = |dir: &Path| {
        let mut ctx = Context::new(small_config(""), dir, false).expect("context");
        let id = pipeline::identify(&mut ctx).expect("identification runs");
        ctx.report.write(dir).expect("report written");
        id
    };
    let (ida, idb) = (&identify(&a), &identify(&b));
    // Same seed, same bytes.
    assert_eq!(ida.model_bytes, idb.model_bytes);
    assert_eq!(
        std::fs::read(a.join("identifier.ncan")).unwrap(),
        ida.model_bytes
    );
    for file in [
        "report.md",
        "training.png",
        "simulation.png",
        "data.png",
        "data/cycle-1.csv",
    ] {
        assert!(a.join(file).is_file(), "{file} missing");
    }
    // The file is what the firmware runs: decode and build the fixed-size net.
    let view = decode(&ida.model_bytes).expect("valid model file");
    let fw = Mlp::<5, 20, 2>::from_model(&view).expect("firmware accepts it");
    assert_eq!(fw.model_crc(), view.crc);
    assert!(Mlp::<5, 40, 2>::from_model(&view).is_err());
    // `identifier.ncan` is the kept (best-simulating) cycle's file: the CRC of its row.
    assert_eq!(view.crc, ida.kept_cycle().unwrap().model_crc);
    // The simulation model tracks the plant on the held-out input after the first cycle
    // (weakly nonlinear data): better than 50 % fit on both angles, no divergence.
    let first = &ida.cycles[0];
    eprintln!(
        "cycle 1: simulation fit {:?} %, one-step fit {:?} %",
        first.simulation.angles.fit_percent, first.one_step_test.fit_percent
    );
    assert_eq!(first.simulation.diverged_at, None);
    for fit in first.simulation.angles.fit_percent {
        assert!(fit > 50.0, "simulation fit {fit} %");
    }
    // One-step accelerations on the test block are close.
    for fit in first.one_step_test.fit_percent {
        assert!(fit > 80.0, "one-step fit {fit} %");
    }
    let report = std::fs::read_to_string(a.join("report.md")).unwrap();
    assert!(report.contains("## Identification of the rotary pendulum"));
    assert!(report.contains("simulation.png"));
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn divergence_stops_with_a_clear_message_and_keeps_the_best_weights() {
    let dir = temp_dir("diverge");
    let config = small_config(
        "optimizer = { method = \"steepest-descent\", learning_rate = 1000.0 }\ndivergence_factor = 10.0",
    );
    let err = match pipeline::run(config, &dir, false) {
        Err(e) => e,
        Ok(_) => panic!("a learning rate of 1000 must diverge"),
    };
    assert!(
        matches!(err, PipelineError::Diverged { cycle: 1, .. }),
        "{err}"
    );
    let message = err.to_string();
    assert!(
        message.contains("diverged") && message.contains("best weights"),
        "{message}"
    );
    // The best weights so far are saved and are a valid model.
    let bytes = std::fs::read(dir.join("identifier.ncan")).expect("best weights saved");
    assert!(decode(&bytes).is_ok());
    // The report up to the failure is written and says why it stopped.
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("diverged"), "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn noisy_quantised_measurements_reach_the_training_data() {
    let run = |measurement: &str, name: &str| {
        let text = format!(
            "seed = 3\n[data]\ntrain_samples = 301\nvalidation_samples = 60\ntest_samples = 60\n\
             [data.measurement]\n{measurement}\n[excitation]\namplitudes = [4.0]\n\
             [test]\nsamples = 301\n[network]\nhidden = 20\n[training]\nmax_epochs = 30\nrestarts = 1\n"
        );
        let config =
            ExperimentConfig::parse(&text, "noisy.toml", Path::new(".")).expect("valid config");
        let dir = temp_dir(name);
        let mut ctx = Context::new(config, &dir, false).expect("context");
        let id = pipeline::identify(&mut ctx).expect("identification runs");
        let _ = std::fs::remove_dir_all(&dir);
        id
    };
    let clean = run("", "clean");
    let noisy = run(
        "encoder_counts_per_rev = 2048\nrate_noise = 0.05\naccel_noise = 0.5\nseed = 2",
        "noisy",
    );
    // Angles sit on whole encoder counts.
    let step = 2.0 * std::f64::consts::PI / 2048.0;
    for q in &noisy.cycles[0].data.train.q {
        for a in q {
            assert!(((a / step) - (a / step).round()).abs() < 1e-6);
        }
    }
    // Noise costs one-step accuracy against the (noisy) test block, but the net still beats
    // the mean.
    let (c, n) = (
        clean.cycles[0].one_step_test.fit_percent,
        noisy.cycles[0].one_step_test.fit_percent,
    );
    eprintln!("one-step fit clean {c:?} %, noisy {n:?} %");
    for k in 0..2 {
        assert!(n[k] < c[k] && n[k] > 0.0, "clean {c:?} noisy {n:?}");
    }
}
