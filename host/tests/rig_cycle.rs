//! Issue 22 item 4 on the in-process bus: `neurocan cycle` (its library entry,
//! [`cycle::run_on`]) closes identification and design on a rig it never reads.
//!
//! Two rigs (`common::rig`): the QUBE (`tests/rigs/qube-heavy.toml`: pendulum
//! +15 %, arm friction ×2, winding resistance +8 %, with one extra sample of sensor delay)
//! and a worn thesis-lab rig (`tests/rigs/thesis-lab-worn.toml`: pendulum +10 %, arm
//! friction +50 %, hinge friction ×2). Only the simulator reads a rig's file: the bootstrap
//! logs, and a plant thread that answers the node's actuator frames over the bus for each
//! record run, released 5° from upright when the cycle starts the run's excitation. The
//! firmware node is the same code as on the MCU (`spawn_node`). The cycle trains design-0
//! from the rig's open-loop logs and drop records, records ten excited closed-loop runs from
//! the bus (candump -L), identifies from those logs only and trains design-1; a second cycle
//! records with design-1 and trains design-2.
//!
//! Checked against bounds the issue states, not against this code's output: design-1 differs
//! from design-0 in every deployed net, its config names the closed-loop logs and nothing of
//! the rig. On the QUBE rig, design-1's LQR meets the goal against the oracle design
//! (made from the rig's true equations): the servo run stays up, the arm drift is below
//! 0.1 rad/s, and settling time, servo RMS and largest recoverable angle (`neurocan scenario
//! --recoverable`) are each within 10 % of the oracle's (better counts as within). The second
//! cycle's design-2 meets the same goal against design-1 (a second cycle is no worse). The
//! same on the thesis-lab rig.
//! The NCTC+LQR-arm figures are printed, not asserted.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use neurocan_firmware::node::NodeConfig;
use neurocan_host::can::bus::{Bus as SimBus, Endpoint};
use neurocan_host::can::sim::spawn_node;
use neurocan_host::can::tools::{self, PlantOptions};
use neurocan_host::can::CanLink;
use neurocan_host::cycle::{self, Bus, CycleOptions, LogTime};
use neurocan_host::pipeline::ExperimentConfig;
use neurocan_shared::can::{ControllerId, ExcitationCommand, Message, NodeId};
use neurocan_shared::excitation::{ExcitationSignal, ExcitationSpec};

mod common;

use common::rig::{Rig, QUBE, THESIS_LAB};
use common::{neurocan, scratch};

/// The in-process bus: every link is a new endpoint.
struct InProcess(SimBus);

impl Bus for InProcess {
    type Link = Endpoint;
    fn command(&self) -> anyhow::Result<Endpoint> {
        Ok(self.0.endpoint())
    }
    fn capture(&self) -> anyhow::Result<Endpoint> {
        Ok(self.0.endpoint())
    }
}

/// Record runs per cycle, and the samples each adds.
const RUNS: usize = 10;
const CYCLES: usize = 2;
const PERIODS: u16 = 500;

/// The excitation seed of the record runs (the goals held for 101, 201 and 301, with and
/// without the delay: issue 22's note).
const SEED: u16 = 101;

/// `RIG_DELAY` and `RIG_SEED` override the rig's delay ([`Rig::delay`]) and [`SEED`], to
/// measure the cycle on another loop or seed by hand (`RIG_DELAY=0 RIG_SEED=201 cargo test
/// -p neurocan-host --test rig_cycle -- --nocapture` prints the tables). CI sets neither.
fn knob<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn delay(rig: &Rig) -> u8 {
    knob("RIG_DELAY", rig.delay)
}

/// The rig as a plant node: for every excitation start on the bus, one lockstep run from 5°
/// that outlasts the excitation a little. Returns the runs it answered.
fn rig_plant(
    rig: &Rig,
    mut link: Endpoint,
    node: NodeId,
    bootstrap: &Path,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<usize> {
    let (pendulum, _) = neurocan_host::plant::furuta(None, Some(&rig.params_path())).unwrap();
    let integrator = ExperimentConfig::from_file(bootstrap).unwrap().integrator();
    let options = PlantOptions {
        steps: u32::from(PERIODS) + 30,
        initial: [0.0, 5f64.to_radians(), 0.0, 0.0],
        reference: None,
        delay: delay(rig),
        ..PlantOptions::default()
    };
    std::thread::spawn(move || {
        let mut runs = 0;
        while !stop.load(Ordering::Relaxed) {
            let Some(frame) = link.recv(Duration::from_millis(20)).unwrap() else {
                continue;
            };
            if let Ok((_, Message::Excitation(ExcitationCommand::Start(_)))) =
                Message::decode_frame(&frame)
            {
                tools::run_plant(
                    &mut link,
                    node,
                    &pendulum,
                    &integrator,
                    &options,
                    |_, _, _| {},
                )
                .expect("the rig's run");
                runs += 1;
            }
        }
        runs
    })
}

/// The `KEY=value` fields of the line starting with `tag` that `neurocan scenario` of `law`
/// in `dir` on the rig prints, run with `args` beside the rig and its delay.
fn scenario_on_rig(
    rig: &Rig,
    dir: &Path,
    law: &str,
    args: &[&str],
    tag: &str,
) -> std::collections::HashMap<String, String> {
    let params = rig.params_path();
    let delay = delay(rig).to_string();
    let mut all = vec![
        "scenario",
        "--dir",
        dir.to_str().unwrap(),
        "--law",
        law,
        "--rig",
        params.to_str().unwrap(),
        "--delay",
        &delay,
    ];
    all.extend_from_slice(args);
    let run = neurocan(&all);
    let stdout = String::from_utf8_lossy(&run.stdout);
    let line = stdout
        .lines()
        .find(|l| l.starts_with(tag))
        .unwrap_or_else(|| panic!("no {tag}: {stdout}{}", String::from_utf8_lossy(&run.stderr)));
    line.split_whitespace()
        .filter_map(|w| w.split_once('='))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// `neurocan scenario` of `law` in `dir` on the rig from 15°: its METRICS fields.
fn on_rig(
    rig: &Rig,
    dir: &Path,
    law: &str,
    experiment: &str,
) -> std::collections::HashMap<String, String> {
    let args = ["--start-deg", "15", "--experiment", experiment];
    scenario_on_rig(rig, dir, law, &args, "METRICS")
}

/// `neurocan scenario --recoverable` of `law` in `dir` on the rig: the largest recoverable
/// angle (deg), `None` if not even 5°.
fn recoverable_on_rig(rig: &Rig, dir: &Path, law: &str) -> Option<f64> {
    scenario_on_rig(rig, dir, law, &["--recoverable"], "RECOVERABLE")["deg"]
        .parse()
        .ok()
}

fn number(fields: &std::collections::HashMap<String, String>, key: &str) -> f64 {
    fields[key].parse().unwrap_or(f64::INFINITY)
}

#[test]
fn the_qube_rig_with_one_sample_of_delay_meets_the_goals_after_one_cycle() {
    cycle_meets_the_goals(&QUBE, &Goal::ALL);
}

/// The worn thesis-lab rig met every goal on seeds 101, 201 and 301 once the tuning scored
/// runs that leave the design model's data on its linearisation too (before, design-1's LQR
/// saturated from 15° and settled in 1.55 s against the oracle's 0.85 s on two of them).
#[test]
fn the_worn_thesis_lab_rig_meets_the_goals_after_one_cycle() {
    cycle_meets_the_goals(&THESIS_LAB, &Goal::ALL);
}

/// The whole cycle on `rig` (bootstrap, two cycles of record runs, redesign), then the
/// goals: design-1's LQR against the oracle's (those in `asserted`; any other shortfall is
/// printed as `SHORT`), design-2's against design-1's (all of them).
fn cycle_meets_the_goals(rig: &Rig, asserted: &[Goal]) {
    let dir = scratch("rig_cycle", rig.name);
    let (logs, drops) = rig.bootstrap_logs(&dir, 20);
    let bootstrap = rig.config(
        &dir,
        "bootstrap.toml",
        rig.nominal_params,
        &format!(
            "delay = {}\n[data.recorded]\n{logs}upright = [{}]\n",
            delay(rig),
            drops.join(", ")
        ),
    );
    std::fs::copy(rig.params_path(), dir.join("rig-truth.toml")).unwrap();
    // The oracle knows the rig's equations and its delay (the lines land in `[control]`).
    let oracle = rig.config(
        &dir,
        "oracle.toml",
        Some("rig-truth.toml"),
        &format!("delay = {}\n", delay(rig)),
    );

    let node = NodeId::new(1).unwrap();
    let bus = SimBus::new(7);
    let node_thread = spawn_node(bus.endpoint(), NodeConfig::new(node)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let plant = rig_plant(rig, bus.endpoint(), node, &bootstrap, stop.clone());
    let out = dir.join("cycle");
    let options = CycleOptions {
        config: bootstrap.clone(),
        from: None,
        out: out.clone(),
        interface: "sim".into(),
        node,
        law: ControllerId::Lqr,
        cycles: CYCLES,
        runs: RUNS,
        excitation: ExcitationSpec {
            signal: ExcitationSignal::Aprbs {
                hold_min: 2,
                hold_max: 10,
            },
            amplitude: rig.excitation,
            seed: knob("RIG_SEED", SEED),
            periods: PERIODS,
        },
        wait: Duration::from_secs(20),
        max_record: Duration::from_secs(60),
        time: LogTime::Sequence(
            ExperimentConfig::from_file(&bootstrap)
                .unwrap()
                .data
                .sample_period,
        ),
        progress: false,
    };
    let result = cycle::run_on(&options, &InProcess(bus.clone()));
    stop.store(true, Ordering::Relaxed);
    let answered = plant.join().unwrap();
    node_thread.stop();
    result.expect("the cycle");
    assert_eq!(answered, CYCLES * RUNS, "the rig answered every record run");

    // c. The closed-loop logs, and a design made from them only.
    let derived = std::fs::read_to_string(out.join("cycle-1/config.toml")).unwrap();
    for r in 1..=RUNS {
        let log = out.join(format!("cycle-1/run-{r}.log"));
        assert!(
            std::fs::metadata(&log).unwrap().len() > 0,
            "{}",
            log.display()
        );
        assert!(derived.contains(&format!("run-{r}.log")), "{derived}");
    }
    assert!(!derived.contains(rig.params) && !derived.contains("rig-truth"));
    for file in [
        "n_u.ncan",
        "n_cr.ncan",
        "identifier_upright.ncan",
        "controller-lqr.ncan",
    ] {
        let before = std::fs::read(out.join("design-0").join(file)).unwrap();
        let after = std::fs::read(out.join("design-1").join(file)).unwrap();
        assert_ne!(
            before, after,
            "{file}: the closed-loop logs did not change it"
        );
    }

    // d. On the rig, against the oracle design.
    let oracle_out = dir.join("run-oracle");
    let run = neurocan(&[
        "train",
        "--quiet",
        "--config",
        oracle.to_str().unwrap(),
        "--out",
        oracle_out.to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let mut table = String::new();
    let mut figures = std::collections::HashMap::new();
    for (name, d) in [
        ("design-0", out.join("design-0")),
        ("design-1", out.join("design-1")),
        ("design-2", out.join("design-2")),
        ("oracle", oracle_out.clone()),
    ] {
        for law in ["lqr", "nctc-arm"] {
            let f = Figures::on_rig(rig, &d, law);
            table.push_str(&format!("{name} {law}: {f}\n"));
            figures.insert((name, law), f);
        }
    }
    println!("{} rig:\n{table}", rig.name);
    let lqr = |name| &figures[&(name, "lqr")];
    // After one cycle, against the oracle.
    let short = lqr("design-1").shortfalls(lqr("oracle"));
    for (goal, text) in &short {
        println!("SHORT {} design-1 lqr against the oracle: {text}", rig.name);
        assert!(
            !asserted.contains(goal),
            "{} rig: design-1's LQR against the oracle: {text}\n{table}",
            rig.name
        );
    }
    // A second cycle is no worse than the first.
    let short = lqr("design-2").shortfalls(lqr("design-1"));
    assert!(
        short.is_empty(),
        "{} rig: design-2's LQR against design-1's: {short:?}\n{table}",
        rig.name
    );
}

/// The goals for a design against a reference design.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Goal {
    /// The servo run stays up.
    ServoUp,
    /// Arm drift below 0.1 rad/s.
    Drift,
    /// Settles, in at most 1.1 times the reference's time.
    Settling,
    /// Servo RMS at most 1.1 times the reference's.
    ServoRms,
    /// Largest recoverable angle at least 0.9 times the reference's.
    Recoverable,
}

impl Goal {
    const ALL: [Goal; 5] = [
        Goal::ServoUp,
        Goal::Drift,
        Goal::Settling,
        Goal::ServoRms,
        Goal::Recoverable,
    ];
}

/// One design's figures on the rig (issue 22 item 4).
#[derive(Debug)]
struct Figures {
    /// Setpoint from 15°: time to settle within 1° (s), if it does.
    settling: Option<f64>,
    /// Setpoint: |mean α̇| over the second half (rad/s).
    drift: f64,
    /// Servo: stayed up.
    servo_up: bool,
    /// Servo: RMS tracking error (deg).
    servo_rms: f64,
    /// Largest recoverable angle (deg).
    recoverable: Option<f64>,
}

impl Figures {
    fn on_rig(rig: &Rig, dir: &Path, law: &str) -> Self {
        let sp = on_rig(rig, dir, law, "setpoint");
        let sv = on_rig(rig, dir, law, "servo");
        Self {
            settling: sp["settling_s"].parse().ok(),
            drift: number(&sp, "arm_drift"),
            servo_up: sv["stayed_up"] == "true",
            servo_rms: number(&sv, "rms_error_deg"),
            recoverable: recoverable_on_rig(rig, dir, law),
        }
    }

    /// The goals against `reference`: the servo run stays up, the arm drift is
    /// below 0.1 rad/s, and each figure is within 10 % of the reference's (settling time and
    /// servo RMS at most 1.1 times, the recoverable angle at least 0.9 times; being better
    /// is within). Every shortfall, named.
    fn shortfalls(&self, reference: &Figures) -> Vec<(Goal, String)> {
        let mut short = Vec::new();
        if !self.servo_up {
            short.push((Goal::ServoUp, "falls in the servo run".to_owned()));
        }
        if self.drift >= 0.1 {
            short.push((
                Goal::Drift,
                format!("arm drift {} rad/s (goal < 0.1)", self.drift),
            ));
        }
        match (self.settling, reference.settling) {
            (None, _) => short.push((Goal::Settling, "never settles".to_owned())),
            (Some(s), Some(r)) if s > 1.1 * r => {
                short.push((Goal::Settling, format!("settling {s} s > 1.1 × {r} s")))
            }
            _ => {}
        }
        if self.servo_rms > 1.1 * reference.servo_rms {
            short.push((
                Goal::ServoRms,
                format!(
                    "servo RMS {:.3}° > 1.1 × {:.3}°",
                    self.servo_rms, reference.servo_rms
                ),
            ));
        }
        match (self.recoverable, reference.recoverable) {
            (None, _) => short.push((Goal::Recoverable, "recovers from no angle".to_owned())),
            (Some(a), Some(r)) if a < 0.9 * r => {
                short.push((Goal::Recoverable, format!("recoverable {a}° < 0.9 × {r}°")))
            }
            _ => {}
        }
        short
    }
}

impl std::fmt::Display for Figures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let opt = |v: Option<f64>, unit: &str, none: &str| {
            v.map_or(none.to_owned(), |v| format!("{v:.3}{unit}"))
        };
        write!(
            f,
            "settling {}, drift {:.4} rad/s, servo {} RMS {:.2}°, recoverable {}",
            opt(self.settling, " s", "never"),
            self.drift,
            if self.servo_up { "up" } else { "falls" },
            self.servo_rms,
            opt(self.recoverable, "°", "none")
        )
    }
}
