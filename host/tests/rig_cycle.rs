//! Issue 22 item 4 on the in-process bus: `neurocan cycle` (its library entry,
//! [`cycle::run_on`]) closes identification and design on a rig it never reads.
//!
//! The rig is `tests/rigs/qube-heavy.toml` (pendulum +15 %, arm friction ×2, winding
//! resistance +8 %) with one extra sample of sensor delay. Only the simulator reads it: the
//! bootstrap logs, and a plant thread that answers the node's actuator frames over the bus
//! for each record run, released 5° from upright when the cycle starts the run's
//! excitation. The firmware node is the same code as
//! on the MCU (`spawn_node`). The cycle trains design-0 from the rig's open-loop logs and
//! drop records, records ten excited closed-loop runs from the bus (candump -L), identifies
//! from those logs only and trains design-1; a second cycle records with design-1 and
//! trains design-2.
//!
//! Checked against bounds the issue states, not against this code's output: design-1 differs
//! from design-0 in every deployed net, its config names the closed-loop logs and nothing of
//! the rig. On the rig, design-1's LQR meets the goal against the oracle design
//! (made from the rig's true equations): the servo run stays up, the arm drift is below
//! 0.1 rad/s, and settling time, servo RMS and largest recoverable angle (`neurocan scenario
//! --recoverable`) are each within 10 % of the oracle's (better counts as within). The second
//! cycle's design-2 meets the same goal against design-1 (a second cycle is no worse). The
//! NCTC+LQR-arm figures are printed, not asserted: the oracle's own falls in the servo run.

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

use common::rig::{bootstrap_logs, config, rig_params};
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

/// The rig's extra samples of sensor delay: the QUBE rig has one. The bootstrap and
/// the oracle configs declare it in `[control] delay`, as a user who knows the loop does.
const DELAY: u8 = 1;

/// The excitation seed of the record runs (the goals held for 101, 201 and 301, with and
/// without the delay: issue 22's note).
const SEED: u16 = 101;

/// `RIG_DELAY` and `RIG_SEED` override [`DELAY`] and [`SEED`], to measure the cycle on
/// another loop or seed by hand (`RIG_DELAY=0 RIG_SEED=201 cargo test -p neurocan-host
/// --test rig_cycle -- --nocapture` prints the table). CI sets neither.
fn knob<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn delay() -> u8 {
    knob("RIG_DELAY", DELAY)
}

/// The rig as a plant node: for every excitation start on the bus, one lockstep run from 5°
/// that outlasts the excitation a little. Returns the runs it answered.
fn rig_plant(
    mut link: Endpoint,
    node: NodeId,
    bootstrap: &Path,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<usize> {
    let (pendulum, _) = neurocan_host::plant::furuta(None, Some(&rig_params())).unwrap();
    let integrator = ExperimentConfig::from_file(bootstrap).unwrap().integrator();
    let options = PlantOptions {
        steps: u32::from(PERIODS) + 30,
        initial: [0.0, 5f64.to_radians(), 0.0, 0.0],
        reference: None,
        delay: delay(),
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

/// `neurocan scenario` of `law` in `dir` on the rig from 15°: its METRICS fields.
fn on_rig(dir: &Path, law: &str, experiment: &str) -> std::collections::HashMap<String, String> {
    let run = neurocan(&[
        "scenario",
        "--dir",
        dir.to_str().unwrap(),
        "--law",
        law,
        "--rig",
        rig_params().to_str().unwrap(),
        "--start-deg",
        "15",
        "--experiment",
        experiment,
        "--delay",
        &delay().to_string(),
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    let line = stdout
        .lines()
        .find(|l| l.starts_with("METRICS"))
        .unwrap_or_else(|| {
            panic!(
                "no METRICS: {stdout}{}",
                String::from_utf8_lossy(&run.stderr)
            )
        });
    line.split_whitespace()
        .filter_map(|w| w.split_once('='))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// `neurocan scenario --recoverable` of `law` in `dir` on the rig: the largest recoverable
/// angle (deg), `None` if not even 5°.
fn recoverable_on_rig(dir: &Path, law: &str) -> Option<f64> {
    let run = neurocan(&[
        "scenario",
        "--dir",
        dir.to_str().unwrap(),
        "--law",
        law,
        "--rig",
        rig_params().to_str().unwrap(),
        "--recoverable",
        "--delay",
        &delay().to_string(),
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    let deg = stdout
        .lines()
        .find_map(|l| l.strip_prefix("RECOVERABLE "))
        .and_then(|l| l.split_whitespace().find_map(|w| w.strip_prefix("deg=")))
        .unwrap_or_else(|| {
            panic!(
                "no RECOVERABLE: {stdout}{}",
                String::from_utf8_lossy(&run.stderr)
            )
        });
    deg.parse().ok()
}

fn number(fields: &std::collections::HashMap<String, String>, key: &str) -> f64 {
    fields[key].parse().unwrap_or(f64::INFINITY)
}

#[test]
fn one_cycle_on_an_unseen_rig_redesigns_from_its_closed_loop_logs() {
    let dir = scratch("rig_cycle", "one");
    let (logs, drops) = bootstrap_logs(&dir, 20);
    let nominal = "qube-servo-2-voltage.toml";
    let bootstrap = config(
        &dir,
        "bootstrap.toml",
        nominal,
        &format!(
            "delay = {}\n[data.recorded]\n{logs}upright = [{}]\n",
            delay(),
            drops.join(", ")
        ),
    );
    std::fs::copy(rig_params(), dir.join("rig-truth.toml")).unwrap();
    // The oracle knows the rig's equations and its delay (the lines land in `[control]`).
    let oracle = config(
        &dir,
        "oracle.toml",
        "rig-truth.toml",
        &format!("delay = {}\n", delay()),
    );

    let node = NodeId::new(1).unwrap();
    let bus = SimBus::new(7);
    let node_thread = spawn_node(bus.endpoint(), NodeConfig::new(node)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let plant = rig_plant(bus.endpoint(), node, &bootstrap, stop.clone());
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
            amplitude: 4.0,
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
    assert!(!derived.contains("qube-heavy") && !derived.contains("rig-truth"));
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
            let f = Figures::on_rig(&d, law);
            table.push_str(&format!("{name} {law}: {f}\n"));
            figures.insert((name, law), f);
        }
    }
    println!("{table}");
    let lqr = |name| &figures[&(name, "lqr")];
    // After one cycle, against the oracle.
    lqr("design-1")
        .no_worse_than(lqr("oracle"))
        .unwrap_or_else(|short| panic!("design-1's LQR against the oracle: {short}\n{table}"));
    // A second cycle is no worse than the first.
    lqr("design-2")
        .no_worse_than(lqr("design-1"))
        .unwrap_or_else(|short| panic!("design-2's LQR against design-1's: {short}\n{table}"));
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
    fn on_rig(dir: &Path, law: &str) -> Self {
        let sp = on_rig(dir, law, "setpoint");
        let sv = on_rig(dir, law, "servo");
        Self {
            settling: sp["settling_s"].parse().ok(),
            drift: number(&sp, "arm_drift"),
            servo_up: sv["stayed_up"] == "true",
            servo_rms: number(&sv, "rms_error_deg"),
            recoverable: recoverable_on_rig(dir, law),
        }
    }

    /// The goal against `reference`: the servo run stays up, the arm drift is below
    /// 0.1 rad/s, and each figure is within 10 % of the reference's (settling time and servo
    /// RMS at most 1.1 times, the recoverable angle at least 0.9 times; being better is
    /// within). Every shortfall named.
    fn no_worse_than(&self, reference: &Figures) -> Result<(), String> {
        let mut short = Vec::new();
        if !self.servo_up {
            short.push("falls in the servo run".to_owned());
        }
        if self.drift >= 0.1 {
            short.push(format!("arm drift {} rad/s (goal < 0.1)", self.drift));
        }
        match (self.settling, reference.settling) {
            (None, _) => short.push("never settles".to_owned()),
            (Some(s), Some(r)) if s > 1.1 * r => {
                short.push(format!("settling {s} s > 1.1 × {r} s"))
            }
            _ => {}
        }
        if self.servo_rms > 1.1 * reference.servo_rms {
            short.push(format!(
                "servo RMS {}° > 1.1 × {}°",
                self.servo_rms, reference.servo_rms
            ));
        }
        match (self.recoverable, reference.recoverable) {
            (None, _) => short.push("recovers from no angle".to_owned()),
            (Some(a), Some(r)) if a < 0.9 * r => {
                short.push(format!("recoverable {a}° < 0.9 × {r}°"))
            }
            _ => {}
        }
        if short.is_empty() {
            Ok(())
        } else {
            Err(short.join("; "))
        }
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
