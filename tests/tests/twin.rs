//! The host half of the digital-twin check: `firmware::twin` run on x86-64 must print the
//! trace that the same code printed on the emulated Cortex-M4F, bit for bit.
//!
//! The golden files `firmware/qemu/golden/twin-*.txt` are written by the QEMU image
//! (`cargo xtask qemu --overwrite`) and compared by `cargo xtask qemu`; this test compares the
//! host's trace with the same files, so host == golden == target. A mismatch names the first
//! differing row; the header line names the activation kernel, the first thing to check.
//!
//! The plant is `twin::PLANT`, the built-in `thesis-lab` set; `factory_gains_are_the_host_design`
//! recomputes the factory gains from it with the host's design code.
//!
//! The `nctc-linear` scenario runs NCTC with nets built from the twin plant's linearisation
//! (`neurocan_host::can::nets`), stored as `firmware/qemu/golden/nctc-n_u.ncan` and
//! `nctc-n_cr.ncan` because the image embeds them; `linear_nets_are_current` checks that the
//! stored files are what the host builds (`NEUROCAN_BLESS=1` rewrites them, deliberately, and
//! then `cargo xtask qemu --overwrite` refreshes the trace).
use std::fmt::Write;
use std::path::PathBuf;

use neurocan_firmware::control::{Controller, Lqr, Pd};
use neurocan_firmware::twin::{self, Header, Scenario};
use neurocan_shared::plant::{FurutaPendulum, Integrator};

fn golden(name: &str) -> (PathBuf, String) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../firmware/qemu/golden")
        .join(format!("twin-{name}.txt"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    (path, text)
}

/// The trace exactly as the QEMU image prints it (without the section header).
fn host_trace<C: Controller>(controller: &mut C, scenario: &Scenario) -> String {
    let plant = FurutaPendulum::new(twin::PLANT).expect("built-in plant is valid");
    let mut text = String::new();
    writeln!(text, "{}", Header(scenario)).unwrap();
    twin::run(&plant, &Integrator::DEFAULT, controller, scenario, |row| {
        writeln!(text, "{row}").unwrap();
    })
    .unwrap();
    text
}

fn assert_same_as_target(name: &str, host: &str) {
    let (path, target) = golden(name);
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

#[test]
fn pd_trace_is_bit_identical_to_the_cortex_m4() {
    let mut pd = Pd::new(twin::PD).unwrap();
    let host = host_trace(&mut pd, &twin::tilt("pd"));
    assert_same_as_target("pd", &host);
}

#[test]
fn nctc_trace_is_bit_identical_to_the_cortex_m4() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("golden/mlp_5_20_1.ncan");
    let model = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut nctc = twin::nctc_from_models(&model, &model).unwrap();
    let host = host_trace(&mut nctc, &twin::tilt("nctc"));
    // Both laws must appear, or the trace would not pin the nets' arithmetic.
    assert!(
        host.lines().skip(1).any(|row| row.ends_with("----")),
        "no nominal NCTC step"
    );
    assert!(
        host.lines().skip(1).any(|row| row.ends_with("-ef-")),
        "no fallback step"
    );
    assert_same_as_target("nctc", &host);
}

fn linear_net_paths() -> [PathBuf; 2] {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../firmware/qemu/golden");
    [dir.join("nctc-n_u.ncan"), dir.join("nctc-n_cr.ncan")]
}

#[test]
fn linear_nets_are_current() {
    let plant = FurutaPendulum::new(twin::PLANT).unwrap();
    let (n_u, n_cr) = neurocan_host::can::nets::linear_inverse_nets(&plant, twin::PLANT_NAME);
    for (file, path) in [n_u, n_cr].iter().zip(linear_net_paths()) {
        let bytes = file.to_bytes().unwrap();
        if std::env::var_os("NEUROCAN_BLESS").is_some() {
            std::fs::write(&path, &bytes).unwrap();
        }
        let stored = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            stored == bytes,
            "{} is not what neurocan_host::can::nets builds for twin::PLANT \
             (NEUROCAN_BLESS=1 rewrites it)",
            path.display()
        );
    }
}

#[test]
fn nctc_linear_trace_is_bit_identical_to_the_cortex_m4() {
    let [n_u, n_cr] = linear_net_paths()
        .map(|path| std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())));
    let mut nctc = twin::nctc_from_models(&n_cr, &n_u).unwrap();
    let scenario = twin::tilt("nctc-linear");
    let host = host_trace(&mut nctc, &scenario);
    // These nets hold the pendulum up by themselves, without the fallback.
    let plant = FurutaPendulum::new(twin::PLANT).unwrap();
    let mut fallbacks = 0;
    let last = twin::run(&plant, &Integrator::DEFAULT, &mut nctc, &scenario, |row| {
        fallbacks += usize::from(row.flags.fallback);
    })
    .unwrap()
    .final_state;
    assert_eq!(fallbacks, 0, "NCTC fell back to LQR");
    assert!(last[1].abs() < 0.02, "final tilt {} rad", last[1]);
    assert_same_as_target("nctc-linear", &host);
}

#[test]
fn lqr_trace_is_bit_identical_to_the_cortex_m4() {
    let mut lqr = Lqr::new(twin::LQR).unwrap();
    let host = host_trace(&mut lqr, &twin::tilt("lqr"));
    assert_same_as_target("lqr", &host);
}

/// The factory gains the firmware compiles in are what the host designs for `twin::PLANT`:
/// LQR with `Q = diag(10, 50, 1, 1)`, `R = 1` at 10 ms, PD with the pendulum-error poles at
/// `ω_n = 50 rad/s`, `ζ = 0.9`, both at the plant's torque limit.
#[test]
fn factory_gains_are_the_host_design() {
    use nalgebra::{SMatrix, SVector};
    use neurocan_host::control::design::{linearise, lqr_gains, pd_gains, ErrorPoles};
    let plant = FurutaPendulum::new(twin::PLANT).unwrap();
    let (linear, _) = linearise(&|x: &[f64; 4], u: f64| plant.accelerations(x, u), 1e-4);
    let q = SMatrix::from_diagonal(&SVector::from([10.0, 50.0, 1.0, 1.0]));
    let limit = twin::PLANT.max_torque;
    let (lqr, _) = lqr_gains(&linear, &q, 1.0, f64::from(twin::PERIOD), limit).unwrap();
    let pd = pd_gains(
        &linear,
        ErrorPoles {
            omega: 50.0,
            zeta: 0.9,
        },
        f64::from(twin::PERIOD),
        limit,
    );
    let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * b.abs().max(1.0);
    for (k, (a, b)) in twin::LQR.gains.iter().zip(lqr.gains).enumerate() {
        assert!(close(*a, b), "LQR gain {k}: compiled {a}, designed {b}");
    }
    assert!(
        close(twin::PD.kp, pd.kp) && close(twin::PD.kd, pd.kd),
        "{:?} vs {pd:?}",
        twin::PD
    );
    assert_eq!(twin::LQR.torque_limit, limit as f32);
}
