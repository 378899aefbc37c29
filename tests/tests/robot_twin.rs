//! The host half of the robot traces: `neurocan_firmware::robot::trace` run on x86-64 must
//! print what the same code printed on the emulated Cortex-M4F, bit for bit (as
//! `twin.rs` does for the pendulum).
//!
//! The golden files `firmware/qemu/golden/robot-*.txt` are written by the QEMU image
//! (`cargo xtask qemu --overwrite`) and compared by `cargo xtask qemu`; this test compares
//! the host's run with the same files, so host == golden == target.
//!
//! The image embeds three model files from `firmware/qemu/golden/`:
//! - `robot-dmp-discrete.ncan`, `robot-dmp-rhythmic.ncan`: what
//!   `neurocan_host::robot::dmp::golden_files` learns from its analytic demonstrations;
//!   `primitive_files_are_current` checks the stored files are exactly that;
//! - `robot-adaptive-ik.ncan`: the differential net trained by
//!   `neurocan_host::robot::adaptive_ik` (quick config, seed 1). Retraining takes long in a
//!   test build, so the check is what the file must do: drive the nominal arm along the
//!   path within a bound, and be worse on the changed arm until adapted.
//!
//! `NEUROCAN_BLESS=1` rewrites the model files (deliberately; then `cargo xtask qemu
//! --overwrite` refreshes the traces).
use std::fmt::Write;
use std::path::PathBuf;

use neurocan_firmware::nn::Mlp;
use neurocan_firmware::robot::differential_ik::DifferentialIk;
use neurocan_firmware::robot::dmp::{MovementPrimitive, Phase};
use neurocan_firmware::robot::trace::{
    self, AdaptationHeader, DmpHeader, DmpScenario, ADAPTATION, ADAPTIVE_HIDDEN, DISCRETE_KERNELS,
    DOFS, RHYTHMIC_KERNELS, RHYTHMIC_START,
};
use neurocan_host::robot::adaptive_ik;
use neurocan_host::robot::config::AdaptiveIkConfig;
use neurocan_host::robot::{dmp, Spread};
use neurocan_shared::model::decode;

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../firmware/qemu/golden")
}

fn read(name: &str) -> Vec<u8> {
    let path = golden_dir().join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

fn bless_or_compare(name: &str, bytes: &[u8]) {
    let path = golden_dir().join(name);
    if std::env::var_os("NEUROCAN_BLESS").is_some() {
        std::fs::write(&path, bytes).unwrap();
    }
    assert!(
        read(name) == bytes,
        "{} is not what the host builds now (NEUROCAN_BLESS=1 rewrites it)",
        path.display()
    );
}

fn assert_same_as_target(name: &str, host: &str) {
    let path = golden_dir().join(format!("{name}.txt"));
    let target = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    for (number, (h, t)) in host.lines().zip(target.lines()).enumerate() {
        assert_eq!(
            h,
            t,
            "{}: line {} differs between host (left) and target (right)",
            path.display(),
            number + 1
        );
    }
    assert_eq!(
        host.lines().count(),
        target.lines().count(),
        "{}: host and target traces differ in length",
        path.display()
    );
}

fn primitive<const N: usize>(name: &str) -> MovementPrimitive<DOFS, N> {
    let bytes = read(name);
    MovementPrimitive::from_model(&decode(&bytes).unwrap()).unwrap()
}

/// The trace as the image prints it, and its rows' phase rates.
fn dmp_trace<const N: usize>(
    primitive: &MovementPrimitive<DOFS, N>,
    scenario: &DmpScenario,
) -> (String, Vec<f32>) {
    let mut text = String::new();
    let mut rates = Vec::new();
    writeln!(
        text,
        "{}",
        DmpHeader {
            scenario,
            model_crc: primitive.model_crc()
        }
    )
    .unwrap();
    trace::run_dmp(primitive, scenario, |row| {
        writeln!(text, "{row}").unwrap();
        rates.push(row.output.phase_rate);
    });
    (text, rates)
}

#[test]
fn primitive_files_are_current() {
    let (discrete, rhythmic) = dmp::golden_files().unwrap();
    bless_or_compare("robot-dmp-discrete.ncan", &discrete.to_bytes().unwrap());
    bless_or_compare("robot-dmp-rhythmic.ncan", &rhythmic.to_bytes().unwrap());
}

#[test]
fn discrete_primitive_trace_is_bit_identical_to_the_cortex_m4() {
    let p = primitive::<DISCRETE_KERNELS>("robot-dmp-discrete.ncan");
    let scenario = trace::discrete_scenario(p.offset().into());
    let (text, rates) = dmp_trace(&p, &scenario);
    // The trace must exercise phase stopping (the hold slows the phase) and end near the
    // moved goal, or it would not pin that arithmetic.
    let (from, to) = scenario.hold;
    assert!(rates[from as usize..to as usize].iter().any(|r| *r < 0.5));
    assert!(rates[..from as usize].iter().all(|r| *r == 1.0));
    assert_same_as_target("robot-dmp-discrete", &text);
}

#[test]
fn rhythmic_primitive_trace_is_bit_identical_to_the_cortex_m4() {
    let p = primitive::<RHYTHMIC_KERNELS>("robot-dmp-rhythmic.ncan");
    let scenario = trace::rhythmic_scenario(RHYTHMIC_START);
    let (text, _) = dmp_trace(&p, &scenario);
    let mut radius = 0.0;
    trace::run_dmp(&p, &scenario, |row| {
        if let Phase::Rhythmic { radius: r, .. } = row.phase {
            radius = r;
        }
    });
    assert!(
        radius > 0.99,
        "the canonical system reached its cycle ({radius})"
    );
    assert_same_as_target("robot-dmp-rhythmic", &text);
}

fn adaptive_net() -> DifferentialIk<ADAPTIVE_HIDDEN> {
    let bytes = read("robot-adaptive-ik.ncan");
    let net: Mlp<7, ADAPTIVE_HIDDEN, 3> = Mlp::from_model(&decode(&bytes).unwrap()).unwrap();
    DifferentialIk::new(net, ADAPTATION)
}

#[test]
fn adaptive_net_fixture_is_a_trained_net() {
    if std::env::var_os("NEUROCAN_BLESS").is_some() {
        let trained = adaptive_ik::train_net(&AdaptiveIkConfig::new(true), 1).unwrap();
        std::fs::write(
            golden_dir().join("robot-adaptive-ik.ncan"),
            trained.model.to_bytes().unwrap(),
        )
        .unwrap();
    }
    let mut ik = adaptive_net();
    let nominal = adaptive_ik::track(&mut ik, &adaptive_ik::nominal_arm(), 1, false).unwrap();
    let error = Spread::of(&adaptive_ik::lap_errors(&nominal, 0));
    // A trained net follows the nominal arm's path to a small fraction of the 10.5 mm
    // between targets: 1 mm is a tenth of it (an untrained net misses by centimetres).
    assert!(error.mean < 1e-3, "nominal tracking error {} m", error.mean);
    let changed = adaptive_ik::track(&mut ik, &adaptive_ik::changed_arm(), 1, false).unwrap();
    let changed = Spread::of(&adaptive_ik::lap_errors(&changed, 0));
    assert!(
        changed.mean > 2.0 * error.mean,
        "the longer link must show ({changed:?})"
    );
}

#[test]
fn adaptation_trace_is_bit_identical_to_the_cortex_m4() {
    let mut ik = adaptive_net();
    let mut text = String::new();
    writeln!(text, "{}", AdaptationHeader::of(&ik)).unwrap();
    let mut errors = Vec::new();
    trace::adaptation(&mut ik, |row| {
        writeln!(text, "{row}").unwrap();
        errors.push(row.0.error);
    })
    .unwrap();
    // Every move adapted, and the second lap tracks better than the first.
    let lap = trace::TRACK_PATH.points as usize;
    let mean = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
    assert!(mean(&errors[lap..]) < mean(&errors[..lap]));
    assert_same_as_target("robot-adaptation", &text);
}
