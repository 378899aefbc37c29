//! A run that fails its checks says so: a banner at the top of the report, and an error from
//! `pipeline::run` (a non-zero exit of `neurocan train`) unless the config expects it.

use neurocan_host::pipeline::{self, ExperimentConfig, PipelineError};

fn config(extra: &str) -> ExperimentConfig {
    // A short run; a torque limit of 0.5 N·m cannot catch the thesis-lab pendulum from 30°
    // (the report's LQR needs a peak of about 26 N·m), so every controller falls.
    let text = format!(
        "{extra}\n[excitation]\namplitudes = [2.0]\n[training]\nmax_epochs = 5\nrestarts = 1\n\
         [control]\ntorque_limit = 0.5\nmax_epochs = 5\ninverse_samples = 200\n\
         [demos]\nenabled = false\n"
    );
    ExperimentConfig::parse(&text, "test", std::path::Path::new(".")).unwrap()
}

#[test]
fn every_controller_falling_fails_the_run_unless_expected() {
    let dir = std::env::temp_dir().join(format!("neurocan-checks-{}", std::process::id()));
    let err = pipeline::run(config(""), &dir, false)
        .map(|_| ())
        .unwrap_err();
    let PipelineError::Checks { failures, .. } = &err else {
        panic!("expected a failed check, got {err}");
    };
    assert!(
        failures
            .iter()
            .any(|f| f.contains("every controller lets the pendulum fall")),
        "{failures:?}"
    );
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let banner = report.lines().nth(2).unwrap_or_default();
    assert!(banner.starts_with("> **Failed**: "), "{banner}");
    assert!(err.to_string().contains("failures_expected"), "{err}");

    let ctx = pipeline::run(config("failures_expected = true"), &dir, false).unwrap();
    assert!(ctx.warnings.iter().any(|w| w.fatal));
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("> **Failed**: "));
    std::fs::remove_dir_all(&dir).ok();
}
