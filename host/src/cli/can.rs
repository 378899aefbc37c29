//! `neurocan upload|commit|abort|mode|excite|status|monitor|record|plant|deploy|nets|
//! check-log|scenario|round-trip|twin`: the CAN tools on a SocketCAN interface, the in-process scenario and the
//! host twin of a deployment.
//!
//! Closed-loop runs print one `METRICS key=value …` line (numbers in full precision, and the
//! CRC-32 of the torque sequence's bits), which `cargo xtask hil` compares between the vcan
//! guest, the in-process run and the report.
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Args, Subcommand};
use neurocan_firmware::control::AnyController;
use neurocan_firmware::node::NodeConfig;
use neurocan_firmware::twin::{self, Header};
use neurocan_shared::can::{
    ControllerId, ExcitationCommand, ExcitationKind, ExcitationSignal, ExcitationSpec, MessageKind,
    ModeCommand, ModelRole, NodeId,
};
use neurocan_shared::excitation::ExcitationError;
use neurocan_shared::model::{self, controller::decode_controller, NetworkKind};
use neurocan_shared::plant::{furuta_set, FurutaPendulum};

use crate::can::bus::Bus;
use crate::can::dbc::Database;
use crate::can::round_trip::{self, Layout};
use crate::can::sim::{
    deploy, recoverable_angle, regenerate_applied, run_scenario, spawn_node, trace_of,
};
use crate::can::tools::{self, PlantOptions, PlantRun};
use crate::can::{log, nets, CanLink, SocketLink};
use crate::control::deploy::{DeployedController, Deployment};
use crate::control::experiment::{Experiment, ExperimentSettings, Plant};
use crate::control::metrics::{metrics, Metrics};

/// Interface and node, common to every CAN tool.
#[derive(Debug, Args, Clone)]
pub struct Target {
    /// SocketCAN interface.
    #[arg(long, short, default_value = "vcan0")]
    interface: String,
    /// Node id of the board (0..=15).
    #[arg(long, short, default_value_t = 1, value_parser = clap::value_parser!(u8).range(0..=15))]
    node: u8,
}

impl Target {
    fn node(&self) -> Result<NodeId> {
        NodeId::new(self.node).with_context(|| format!("--node {}: node ids are 0..=15", self.node))
    }

    fn open(&self) -> Result<(SocketLink, NodeId)> {
        let node = self.node()?;
        Ok((SocketLink::open(&self.interface)?, node))
    }
}

pub(crate) fn law_parser() -> impl TypedValueParser<Value = ControllerId> {
    PossibleValuesParser::new(ControllerId::ALL.map(ControllerId::name))
        .map(|name| ControllerId::from_name(&name).unwrap_or_default())
}

fn experiment_parser() -> impl TypedValueParser<Value = Experiment> {
    PossibleValuesParser::new(Experiment::ALL.map(Experiment::name))
        .map(|name| Experiment::from_name(&name).unwrap_or(Experiment::Setpoint))
}

fn layout_parser() -> impl TypedValueParser<Value = Layout> {
    PossibleValuesParser::new(Layout::ALL.map(Layout::name))
        .map(|name| Layout::from_name(&name).unwrap_or(Layout::TwoProcesses))
}

fn role_parser() -> impl TypedValueParser<Value = ModelRole> {
    PossibleValuesParser::new(ModelRole::ALL.map(ModelRole::name)).map(|name| {
        ModelRole::ALL
            .into_iter()
            .find(|r| r.name() == name)
            .unwrap_or(ModelRole::Controller)
    })
}

/// Where the plant node's plant and experiment come from.
#[derive(Debug, Args, Clone)]
pub struct PlantArgs {
    /// A folder written by `neurocan train`: its plant, integrator and experiments.
    #[arg(long, conflicts_with_all = ["config", "plant"])]
    dir: Option<PathBuf>,
    /// A training config: the plant, integrator and experiments it defines.
    #[arg(long, conflicts_with = "plant")]
    config: Option<PathBuf>,
    /// Which experiment of --dir or --config to run.
    #[arg(long, value_parser = experiment_parser())]
    experiment: Option<Experiment>,
    /// Without --dir or --config: a built-in Furuta parameter set, a 0.1 rad tilt, 300
    /// periods (the factory controllers' plant by default).
    #[arg(long, default_value = twin::PLANT_NAME)]
    plant: String,
    /// Control periods to run (default: the experiment's).
    #[arg(long)]
    steps: Option<u32>,
    /// Real time (one sensor frame per period) instead of lockstep.
    #[arg(long)]
    realtime: bool,
    /// Samples of sensor delay: each sensor frame carries the state of this many periods
    /// before (default: the experiment's).
    #[arg(long)]
    delay: Option<u8>,
    /// With --dir or --config: run this plant parameter file (a rig the design never saw,
    /// e.g. `tests/rigs/qube-heavy.toml`) instead of the folder's or config's plant, with
    /// the same integrator and experiment; its input must be the same (torque or voltage).
    #[arg(long, value_name = "RIG.toml")]
    params: Option<PathBuf>,
    /// With --dir or --config: the initial pendulum angle (deg) instead of `[control]
    /// start_deg`.
    #[arg(long)]
    start_deg: Option<f64>,
}

/// The plant of `rig` (a parameter file) in place of `plant`, whose controllers were
/// designed for `plant`'s input (`what` names where they come from).
fn rig_pendulum(rig: &Path, plant: &FurutaPendulum, what: &Path) -> Result<FurutaPendulum> {
    let (pendulum, description) = crate::plant::furuta(None, Some(rig))?;
    if pendulum.actuation() != plant.actuation() {
        bail!(
            "{}: the rig takes a {} input but the controllers of {} command a {}",
            rig.display(),
            pendulum.actuation().unit(),
            what.display(),
            plant.actuation().unit()
        );
    }
    println!("RIG {description}");
    Ok(pendulum)
}

/// `--start-deg`: the initial pendulum angle of an experiment.
fn set_start_deg(settings: &mut ExperimentSettings, start: f64) -> Result<()> {
    if !(start.is_finite() && start > 0.0 && start < 80.0) {
        bail!("--start-deg {start} must be above 0 and below 80");
    }
    settings.start_deg = start;
    Ok(())
}

/// The identification excitation's settings (see `neurocan_shared::excitation`).
#[derive(Debug, Args, Clone, Default)]
pub struct ExciteArgs {
    /// Bound on every sample, in the plant input's unit (N·m, or V for a voltage drive);
    /// sent in steps of 0.0005.
    #[arg(long)]
    amplitude: Option<f32>,
    /// PRBS: samples each level is held (`3`); APRBS: the hold range (`2-10`); multisine:
    /// the harmonics of 1/(1024 periods) (`1-50`, at most 16 sines, every s-th of a wider
    /// band). Default: 1, 1-10, 1-50.
    #[arg(long)]
    band: Option<String>,
    /// Seed (0..=4095); a multisine with seed 0 has Schroeder phases.
    #[arg(long, default_value_t = 1)]
    seed: u16,
    /// Samples to add (control periods); 0 until stopped.
    #[arg(long, default_value_t = 0)]
    periods: u16,
}

pub(crate) const EXCITATION_KINDS: [&str; 3] = ["prbs", "aprbs", "multisine"];

/// `LOW` or `LOW-HIGH`, each 1..=255.
fn parse_band(text: &str) -> Result<(u8, u8)> {
    let value = |part: &str| {
        part.trim()
            .parse::<u8>()
            .with_context(|| format!("--band {text}: {part:?} is not a whole number from 0 to 255"))
    };
    match text.split_once('-') {
        None => {
            let v = value(text)?;
            Ok((v, v))
        }
        Some((low, high)) => Ok((value(low)?, value(high)?)),
    }
}

/// The spec of `kind` with `args`; every error names the option that is wrong.
pub(crate) fn excitation_spec(kind: &str, args: &ExciteArgs) -> Result<ExcitationSpec> {
    let kind = ExcitationKind::from_name(kind).with_context(|| {
        format!(
            "excitation {kind:?}: expected one of {}",
            EXCITATION_KINDS.join(", ")
        )
    })?;
    let amplitude = args.amplitude.context(
        "--amplitude is needed: the bound on every sample, in the plant input's unit (N·m or V)",
    )?;
    let (low, high) = match (&args.band, kind) {
        (Some(text), _) => parse_band(text)?,
        (None, ExcitationKind::Prbs) => (1, 1),
        (None, ExcitationKind::Aprbs) => (1, 10),
        (None, ExcitationKind::Multisine) => (1, 50),
    };
    if kind == ExcitationKind::Prbs && low != high {
        bail!("--band {low}-{high}: a PRBS has one hold (e.g. --band 3)");
    }
    let spec = ExcitationSpec {
        signal: ExcitationSignal::from_band(kind, low, high),
        amplitude,
        seed: args.seed,
        periods: args.periods,
    };
    spec.validate().map_err(|e| {
        let option = match e {
            ExcitationError::Amplitude => format!("--amplitude {amplitude}"),
            ExcitationError::Seed => format!("--seed {}", args.seed),
            _ => format!("--band {low}-{high}"),
        };
        anyhow::anyhow!("{option}: {e}")
    })?;
    Ok(spec)
}

fn describe_spec(spec: &ExcitationSpec) -> String {
    let (low, high) = spec.signal.band();
    format!(
        "kind={} amplitude={} band={low}-{high} seed={} periods={}",
        spec.signal.kind().name(),
        spec.amplitude,
        spec.seed,
        spec.periods
    )
}

/// A plant, its integrator and the run options.
struct PlantSetup {
    plant: Plant,
    options: PlantOptions,
    scenario: Option<twin::Scenario>,
}

impl PlantArgs {
    fn setup(&self) -> Result<PlantSetup> {
        let (plant, scenario) = match (&self.dir, &self.config) {
            (Some(dir), _) => {
                let mut d = Deployment::load(dir)?;
                let experiment = self.experiment.context("--dir needs --experiment")?;
                if let Some(start) = self.start_deg {
                    set_start_deg(&mut d.settings, start)?;
                }
                let mut plant = d.plant().map_err(anyhow::Error::msg)?;
                if let Some(rig) = &self.params {
                    plant.pendulum = rig_pendulum(rig, &plant.pendulum, dir)?;
                }
                (plant, Some(d.scenario(experiment)))
            }
            (None, Some(path)) => {
                let config = crate::pipeline::ExperimentConfig::from_file(path)?;
                let params = config
                    .plant
                    .params
                    .as_ref()
                    .map(|p| config.base_dir.join(p));
                let (pendulum, _) =
                    crate::plant::furuta(Some(&config.plant.name), params.as_deref())?;
                let pendulum = FurutaPendulum::new(*pendulum.params())
                    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                let mut settings =
                    crate::control::pipeline_stage::experiment_settings(&config, &pendulum)?;
                if let Some(start) = self.start_deg {
                    set_start_deg(&mut settings, start)?;
                }
                let experiment = self.experiment.context("--config needs --experiment")?;
                let case = crate::control::experiment::Case::nominal();
                let mut plant = Plant::new(
                    *pendulum.params(),
                    settings.period,
                    settings.substeps,
                    "nominal",
                )?;
                if let Some(rig) = &self.params {
                    plant.pendulum = rig_pendulum(rig, &plant.pendulum, path)?;
                }
                (plant, Some(experiment.scenario(&settings, &case)))
            }
            (None, None) => {
                if self.params.is_some() || self.start_deg.is_some() {
                    bail!("--params and --start-deg need --dir or --config");
                }
                let params = furuta_set(&self.plant)
                    .with_context(|| {
                        format!("--plant {}: not a built-in parameter set", self.plant)
                    })?
                    .params;
                (Plant::new(params, 0.01, 10, "nominal")?, None)
            }
        };
        let mut options = match &scenario {
            Some(s) => PlantOptions::for_scenario(s),
            None => PlantOptions::default(),
        };
        if let Some(steps) = self.steps {
            options.steps = steps;
        }
        if let Some(delay) = self.delay {
            if usize::from(delay) > twin::MAX_DELAY {
                bail!("--delay {delay}: at most {} samples", twin::MAX_DELAY);
            }
            options.delay = delay;
        }
        options.lockstep = !self.realtime;
        Ok(PlantSetup {
            plant,
            options,
            scenario,
        })
    }
}

/// The CAN subcommands.
#[derive(Debug, Subcommand)]
pub enum CanCommand {
    /// Upload a model or controller file into the node's inactive slot of its role.
    ///
    /// The role follows from the file: a controller file is the controller; a net named
    /// n_u or n_cr (as `neurocan train` writes them) is that net. --role must agree.
    Upload {
        #[command(flatten)]
        target: Target,
        /// The role (default: from the file).
        #[arg(long, value_parser = role_parser())]
        role: Option<ModelRole>,
        /// The model or controller file.
        file: PathBuf,
        /// Flip the bits of this byte before sending (fault test: the node must refuse).
        #[arg(long)]
        corrupt_byte: Option<usize>,
        /// Send only the begin command, and write the ISO-TP payload that must follow (the
        /// file's bytes) to this file as hex for another ISO-TP sender, e.g. the kernel's:
        /// `isotpsend -s B1 -d C1 -p CC -b vcan0 < PAYLOAD` for node 1 (ids
        /// 0x0B0 + node and 0x0C0 + node). `neurocan status` then shows the file staged.
        #[arg(long, value_name = "PAYLOAD")]
        payload_hex: Option<PathBuf>,
    },
    /// Make every staged file active (refused if the set would be inconsistent).
    Commit {
        #[command(flatten)]
        target: Target,
    },
    /// Drop the transfer in progress and every staged file.
    Abort {
        #[command(flatten)]
        target: Target,
    },
    /// Upload a deployed controller's nets and controller file and commit them.
    Deploy {
        #[command(flatten)]
        target: Target,
        /// A folder written by `neurocan train`.
        #[arg(long)]
        dir: PathBuf,
        /// The law.
        #[arg(long, value_parser = law_parser())]
        law: ControllerId,
    },
    /// Send a mode command: idle, arm, stop, or run-LAW.
    ///
    /// Example: `neurocan mode arm && neurocan mode run-nctc-arm`.
    Mode {
        #[command(flatten)]
        target: Target,
        /// The command.
        #[arg(value_parser = mode_parser())]
        command: ModeCommand,
    },
    /// Start or stop the identification excitation on a running node: it adds the signal
    /// to its controller's output while it balances, and every actuator frame carries the
    /// input applied (flag Excited). It stops by itself after --periods samples, when the
    /// pendulum leaves 0.35 rad, on a fault or fallback, and on any mode command.
    ///
    /// Example: `neurocan mode run-lqr && neurocan excite prbs --amplitude 0.5 --band 3
    /// --seed 7 --periods 3000`, then `neurocan excite stop`.
    Excite {
        #[command(flatten)]
        target: Target,
        /// prbs, aprbs, multisine, or stop.
        #[arg(value_parser = PossibleValuesParser::new(["prbs", "aprbs", "multisine", "stop"]))]
        kind: String,
        #[command(flatten)]
        spec: ExciteArgs,
    },
    /// Show the node's status, counters, files and heartbeat.
    Status {
        #[command(flatten)]
        target: Target,
        /// How long to listen (s).
        #[arg(long, default_value_t = 1.5, value_parser = seconds_parser)]
        timeout: f64,
    },
    /// Print every frame on the bus, decoded.
    Monitor {
        #[command(flatten)]
        target: Target,
        /// Stop after this many seconds (default: until interrupted).
        #[arg(long, alias = "seconds", value_parser = seconds_parser)]
        duration: Option<f64>,
    },
    /// Write every frame on the bus in candump -L format, line by line.
    ///
    /// Example: `neurocan record -o run.log` (Ctrl-C ends it; every line written so far is
    /// in the file), then `neurocan check-log run.log`.
    Record {
        #[command(flatten)]
        target: Target,
        /// Output file.
        #[arg(long, short)]
        out: PathBuf,
        /// Stop after this many seconds (default: until interrupted).
        #[arg(long, alias = "seconds", value_parser = seconds_parser)]
        duration: Option<f64>,
    },
    /// Run the plant model as a bus node: publish the sensor state, apply the torque.
    Plant {
        #[command(flatten)]
        target: Target,
        #[command(flatten)]
        plant: PlantArgs,
        /// Write the torques the plant applied (one f32 bit pattern per line).
        #[arg(long)]
        torques: Option<PathBuf>,
    },
    /// Write NCTC nets built from a plant's linearisation (n_u.ncan, n_cr.ncan).
    Nets {
        /// Output directory.
        #[arg(long, short)]
        out: PathBuf,
        /// A built-in Furuta parameter set.
        #[arg(long, default_value = twin::PLANT_NAME)]
        plant: String,
    },
    /// Check a candump -L log against the DBC and the decoder.
    CheckLog {
        /// The log.
        log: PathBuf,
        /// The DBC file (default: the one built into `neurocan`, see `neurocan dbc`).
        #[arg(long)]
        dbc: Option<PathBuf>,
    },
    /// Deploy a controller of a `neurocan train` folder on the firmware node over the
    /// in-process bus and run one experiment in lockstep against the report's plant.
    Scenario {
        /// A folder written by `neurocan train`.
        #[arg(long, default_value = "out")]
        dir: PathBuf,
        /// The law.
        #[arg(long, value_parser = law_parser())]
        law: ControllerId,
        /// The experiment.
        #[arg(long, value_parser = experiment_parser(), default_value = "setpoint")]
        experiment: Experiment,
        /// Fail unless the metrics equal the report's row for this controller.
        #[arg(long, conflicts_with = "delay")]
        check_report: bool,
        /// Samples of sensor delay in the loop (default: the delay the folder's controllers
        /// were designed for, `[control] delay`; its predictor, if any, stays as designed).
        #[arg(long, value_parser = clap::value_parser!(u8).range(0..=twin::MAX_DELAY as i64))]
        delay: Option<u8>,
        /// Write the torques (one f32 bit pattern per line).
        #[arg(long)]
        torques: Option<PathBuf>,
        /// Run against this plant parameter file (a rig the design never saw, e.g.
        /// `tests/rigs/qube-heavy.toml`) instead of the folder's plant; its input must be the
        /// folder's (torque or voltage).
        #[arg(long, conflicts_with = "check_report")]
        rig: Option<PathBuf>,
        /// Initial pendulum angle (deg) instead of the folder's `[control] start_deg`.
        #[arg(long, conflicts_with = "check_report")]
        start_deg: Option<f64>,
        /// Instead of one run: the largest recoverable angle, the largest initial pendulum
        /// angle the law catches the pendulum from and then holds it with the arm still
        /// (setpoint runs over the bus, on --rig if given; the report's definition and scan:
        /// 5° steps, then bisection to 0.5°). Prints `RECOVERABLE law=… deg=…` (`none` if
        /// not even 5°).
        #[arg(long, conflicts_with_all = ["check_report", "start_deg", "excite", "log", "torques"])]
        recoverable: bool,
        /// Add this identification excitation (prbs, aprbs, multisine; see `neurocan
        /// excite` for --amplitude, --band, --seed, --periods) from the first step, and
        /// check every input the node applied against the host's regeneration, bit for bit.
        #[arg(long, conflicts_with = "check_report", value_parser = PossibleValuesParser::new(EXCITATION_KINDS))]
        excite: Option<String>,
        #[command(flatten)]
        excitation: ExciteArgs,
        /// Write the run as a rig log (CSV: time, the input the node applied, α, β; angles
        /// only, as an encoder gives them), for `[data.recorded]` (`files`, `upright`, `test`).
        #[arg(long)]
        log: Option<PathBuf>,
        /// With --log: round the logged angles to an encoder of this many counts per
        /// revolution.
        #[arg(long, requires = "log")]
        encoder_counts: Option<u32>,
        /// With --log: Gaussian noise on the logged angles after quantisation (rad).
        #[arg(long, requires = "log", default_value_t = 0.0)]
        angle_noise: f64,
        /// With --log: seed of the angle noise.
        #[arg(long, requires = "log", default_value_t = 0)]
        noise_seed: u64,
    },
    /// What the bus alone costs a lockstep step: round trips of one frame each way with
    /// nothing computed, between two processes (as the plant and `fw-sim`), two threads or
    /// one thread. Prints `ROUNDTRIP layout=… round_trips=… seconds=… per_s=… us_each=…`.
    ///
    /// Run it with no node on the bus (a node wakes for every frame, though it ignores
    /// them); ids 0x7F0 and 0x7F1.
    RoundTrip {
        /// SocketCAN interface.
        #[arg(long, short, default_value = "vcan0")]
        interface: String,
        /// Where the two sockets live.
        #[arg(long, value_parser = layout_parser(), default_value = "two-processes")]
        layout: Layout,
        /// Round trips to time.
        #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u32).range(1..))]
        count: u32,
        /// Be the echo side of a two-process run (started by the run itself).
        #[arg(long, hide = true)]
        echo: bool,
    },
    /// The closed loop of every controller of a `neurocan train` folder on the host twin
    /// (the firmware's loop), printed as the Cortex-M4 image prints it.
    Twin {
        /// A folder written by `neurocan train`.
        #[arg(long, default_value = "out")]
        dir: PathBuf,
        /// Also write the Rust module the QEMU image embeds (plant, scenarios, files).
        #[arg(long)]
        emit_rust: Option<PathBuf>,
    },
}

/// Every mode command's name: idle, arm, stop, run-LAW for each law.
const MODE_NAMES: [&str; 8] = [
    "idle",
    "arm",
    "stop",
    "run-pd",
    "run-nctc",
    "run-lqr",
    "run-nctc-i",
    "run-nctc-arm",
];

fn mode_parser() -> impl TypedValueParser<Value = ModeCommand> {
    PossibleValuesParser::new(MODE_NAMES).try_map(|name| mode_command(&name))
}

/// A duration in seconds: positive and finite.
pub(crate) fn seconds_parser(text: &str) -> std::result::Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 => Ok(s),
        Ok(s) => Err(format!("{s}: a duration must be positive and finite (s)")),
        Err(e) => Err(format!("{text:?}: {e}")),
    }
}

fn mode_command(name: &str) -> Result<ModeCommand> {
    Ok(match name {
        "idle" => ModeCommand::Idle,
        "arm" => ModeCommand::Arm,
        "stop" => ModeCommand::Stop,
        other => {
            let controller = other
                .strip_prefix("run-")
                .and_then(ControllerId::from_name)
                .with_context(|| {
                    format!(
                        "mode {other}: expected idle, arm, stop or run-LAW with LAW one of {}",
                        ControllerId::ALL.map(ControllerId::name).join(", ")
                    )
                })?;
            ModeCommand::Run(controller)
        }
    })
}

/// The role of `file`'s contents: the controller, or the net its name says.
fn role_of(path: &Path, file: &[u8], asked: Option<ModelRole>) -> Result<ModelRole> {
    let found = match model::file_kind(file) {
        Ok(NetworkKind::Controller) => Some(ModelRole::Controller),
        Ok(_) => model::decode(file)
            .ok()
            .and_then(|view| match view.header.name {
                // The identified model a predictor runs, as `neurocan train` names it.
                "identifier_upright" | "identifier" => Some(ModelRole::PlantModel),
                // `n_u`, `n_cr` as `neurocan train` names them, `n_u-linear`, `n_cr-linear`
                // as `neurocan nets` does.
                name => ModelRole::NETS.into_iter().find(|r| {
                    name == r.name()
                        || name
                            .strip_prefix(r.name())
                            .is_some_and(|rest| rest.starts_with('-'))
                }),
            }),
        // A damaged file: the node says why; the role must be given.
        Err(_) => None,
    };
    match (found, asked) {
        (Some(f), Some(a)) if f != a => bail!(
            "{}: the file is {}, not {} (--role)",
            path.display(),
            f.name(),
            a.name()
        ),
        (Some(f), _) => Ok(f),
        (None, Some(a)) => Ok(a),
        (None, None) => bail!(
            "{}: cannot tell the role from the file; give --role {}",
            path.display(),
            ModelRole::ALL.map(ModelRole::name).join("|")
        ),
    }
}

/// CRC-32 of the torques' bit patterns, in order: equal CRCs, equal torques.
fn torques_crc(torques: &[f32]) -> u32 {
    let bytes: Vec<u8> = torques
        .iter()
        .flat_map(|t| t.to_bits().to_le_bytes())
        .collect();
    model::FILE_CRC.checksum(&bytes)
}

fn write_torques(path: &Path, torques: &[f32]) -> Result<()> {
    let text: String = torques
        .iter()
        .map(|t| format!("{:08x}\n", t.to_bits()))
        .collect();
    crate::fs::write_atomic(path, text.as_bytes())
        .with_context(|| format!("{}: cannot write", path.display()))
}

fn read(path: &PathBuf) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))
}

fn print_metrics(run: &PlantRun, metrics: Option<&Metrics>) {
    let m = run.metrics();
    print!(
        "METRICS steps={} max_abs_beta={:?} final_abs_beta={:?} rms_beta={:?} rms_torque={:?} \
         torques_crc={:#010x} lost={} stale={} steps_per_s={:.1}",
        m.steps,
        m.max_abs_beta,
        m.final_abs_beta,
        m.rms_beta,
        m.rms_torque,
        torques_crc(&run.torques),
        run.lost,
        run.stale,
        run.steps_per_second()
    );
    if let Some(m) = metrics {
        print!(
            " stayed_up={} settling_s={} rms_error_deg={:?} arm_drift={:?} peak_torque={:?}",
            m.stayed_up,
            m.settling_time
                .map_or("never".to_owned(), |t| format!("{t:?}")),
            m.rms_error_deg,
            m.arm_drift,
            m.peak_torque
        );
    }
    println!();
}

/// `LATENCY` line of a real-time run: sensor frame to actuator frame, and the periods
/// without a fresh answer (deadline misses).
fn print_latency(run: &PlantRun) {
    let mut us: Vec<u128> = run.latencies.iter().map(Duration::as_micros).collect();
    us.sort_unstable();
    let at = |q: f64| {
        us.get(((us.len() as f64 - 1.0) * q).round().max(0.0) as usize)
            .copied()
            .unwrap_or(0)
    };
    // Periods whose torque came from a watchdog frame: the node missed sensor frames for
    // its whole bound.
    let watchdog = run.commands.iter().filter(|c| c.flags.watchdog).count();
    println!(
        "LATENCY answered={} p50_us={} p99_us={} max_us={} deadline_misses={} watchdog_periods={watchdog}",
        us.len(),
        at(0.5),
        at(0.99),
        us.last().copied().unwrap_or(0),
        run.lost
    );
}

fn listen(
    link: &mut impl CanLink,
    duration: Option<f64>,
    mut each: impl FnMut(Duration, &neurocan_shared::can::RawFrame) -> Result<()>,
) -> Result<()> {
    let start = Instant::now();
    loop {
        if duration.is_some_and(|s| start.elapsed().as_secs_f64() >= s) {
            return Ok(());
        }
        if let Some(frame) = link.recv(Duration::from_millis(100))? {
            each(start.elapsed(), &frame)?;
        }
    }
}

/// Run one CAN subcommand.
pub fn run(command: CanCommand) -> Result<()> {
    match command {
        CanCommand::Upload {
            target,
            role,
            file,
            corrupt_byte,
            payload_hex,
        } => {
            let mut bytes = read(&file)?;
            let role = role_of(&file, &bytes, role)?;
            if let Some(at) = corrupt_byte {
                let len = bytes.len();
                let byte = bytes
                    .get_mut(at)
                    .with_context(|| format!("--corrupt-byte {at}: the file has {len} bytes"))?;
                *byte ^= 0xFF;
            }
            let (mut link, node) = target.open()?;
            if let Some(out) = payload_hex {
                let crc = tools::begin(&mut link, node, role, &bytes)
                    .with_context(|| format!("begin of {} on {node}", file.display()))?;
                crate::fs::write_atomic(&out, tools::payload_hex(&bytes).as_bytes())
                    .with_context(|| format!("{}: cannot write", out.display()))?;
                println!(
                    "BEGIN file={} role={} bytes={} crc={crc:#010x} payload={}",
                    file.display(),
                    role.name(),
                    bytes.len(),
                    out.display()
                );
                return Ok(());
            }
            let bar = indicatif::ProgressBar::new(bytes.len() as u64);
            let report = tools::upload(&mut link, node, role, &bytes, |sent, _| {
                bar.set_position(sent as u64)
            });
            bar.finish_and_clear();
            let report =
                report.with_context(|| format!("upload of {} to {node}", file.display()))?;
            print_upload(&file.display().to_string(), role, &report);
        }
        CanCommand::Commit { target } => {
            let (mut link, node) = target.open()?;
            let status = tools::commit(&mut link, node)?;
            println!("COMMIT active_roles={:#04x}", status.active_roles);
        }
        CanCommand::Abort { target } => {
            let (mut link, node) = target.open()?;
            tools::abort(&mut link, node)?;
            println!("ABORT ok");
        }
        CanCommand::Deploy { target, dir, law } => {
            let deployment = Deployment::load(&dir)?;
            let controller = deployment.controller(&dir, law)?;
            let (mut link, node) = target.open()?;
            let uploads = deploy(&mut link, node, &controller)
                .with_context(|| format!("deploy {} to {node}", law.name()))?;
            for (u, role) in uploads.iter().zip(deployed_roles(&controller)) {
                print_upload(&dir.display().to_string(), role, u);
            }
            println!(
                "DEPLOY law={} crc={}",
                law.name(),
                controller.entry.file.crc
            );
        }
        CanCommand::Mode { target, command } => {
            let (mut link, node) = target.open()?;
            let status = tools::mode(&mut link, node, command)?;
            println!(
                "MODE {} controller={} faults={:#04x}",
                status.mode.name(),
                status.controller.name(),
                status.faults.0
            );
        }
        CanCommand::Excite { target, kind, spec } => {
            let command = if kind == "stop" {
                ExcitationCommand::Stop
            } else {
                ExcitationCommand::Start(excitation_spec(&kind, &spec)?.as_sent()?)
            };
            let (mut link, node) = target.open()?;
            let status = tools::excite(&mut link, node, command)?;
            if let ExcitationCommand::Start(spec) = command {
                println!("EXCITE-SENT {}", describe_spec(&spec));
            }
            println!(
                "EXCITE state={} kind={} seed={} samples={}",
                status.state.name(),
                status.kind.map_or("none", ExcitationKind::name),
                status.seed,
                status.samples
            );
        }
        CanCommand::Status { target, timeout } => {
            if !(timeout.is_finite() && timeout > 0.0 && timeout <= 3600.0) {
                bail!("--timeout {timeout}: expected seconds in (0, 3600]");
            }
            let (mut link, node) = target.open()?;
            let report = tools::status(&mut link, node, Duration::from_secs_f64(timeout))?;
            if let Some(s) = report.status {
                println!(
                    "STATUS mode={} controller={} faults=[{}] overruns={} envelope_violations={} watchdog_trips={}",
                    s.mode.name(), s.controller.name(), report.fault_names().join(","), s.overruns, s.envelope_violations, s.watchdog_trips
                );
            }
            if let Some(c) = report.counters {
                println!(
                    "COUNTERS unknown_ids={} bad_frames={} non_finite_inputs={} bus_errors={}",
                    c.unknown_ids, c.bad_frames, c.non_finite_inputs, c.bus_errors
                );
            }
            for info in report.models.iter().flatten() {
                let law = match (info.role, info.law) {
                    (ModelRole::Controller, Some(law)) => format!(" law={}", law.name()),
                    (ModelRole::Controller, None) => " law=factory".to_owned(),
                    _ => String::new(),
                };
                match info.active_crc {
                    Some(crc) => println!(
                        "MODEL role={} active_crc={crc:#010x} slot={} staged={}{law}",
                        info.role.name(),
                        info.active_slot,
                        info.staged
                    ),
                    None => println!(
                        "MODEL role={} active=none staged={}{law}",
                        info.role.name(),
                        info.staged
                    ),
                }
            }
        }
        CanCommand::Monitor { target, duration } => {
            let mut link = SocketLink::open_capture(&target.interface)?;
            listen(&mut link, duration, |t, frame| {
                println!("{:10.6} {}", t.as_secs_f64(), tools::describe(frame));
                Ok(())
            })?;
        }
        CanCommand::Record {
            target,
            out,
            duration,
        } => {
            let mut link = SocketLink::open_capture(&target.interface)?;
            // Written as it arrives, not through temp-file-and-rename: a recording runs until
            // it is interrupted, and an interrupted capture must keep what it caught.
            let mut file = crate::fs::create_streamed(&out)
                .with_context(|| format!("{}: cannot create", out.display()))?;
            let epoch = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap_or_default();
            listen(&mut link, duration, |t, frame| {
                writeln!(
                    file,
                    "{}",
                    log::format_line(epoch + t, &target.interface, frame)
                )
                .with_context(|| format!("{}: write failed", out.display()))
            })?;
        }
        CanCommand::Plant {
            target,
            plant,
            torques,
        } => {
            let setup = plant.setup()?;
            let (mut link, node) = target.open()?;
            link.accept_only(&[MessageKind::ActuatorCommand.id(node)])?;
            let run = tools::run_plant(
                &mut link,
                node,
                &setup.plant.pendulum,
                &setup.plant.integrator,
                &setup.options,
                |_, _, _| {},
            )?;
            let m = setup
                .scenario
                .as_ref()
                .map(|s| metrics(&trace_of(&run, s, setup.plant.integrator.sample_period())));
            print_metrics(&run, m.as_ref());
            if !setup.options.lockstep {
                print_latency(&run);
            }
            if let Some(path) = torques {
                write_torques(&path, &run.torques)?;
            }
        }
        CanCommand::Nets { out, plant } => {
            let params = furuta_set(&plant)
                .with_context(|| format!("--plant {plant}: not a built-in parameter set"))?
                .params;
            let pendulum = FurutaPendulum::new(params).map_err(|e| anyhow::anyhow!("{e}"))?;
            let (n_u, n_cr) = nets::linear_inverse_nets(&pendulum, &plant);
            let staging = crate::output::Staging::new(&out)?;
            for (name, file) in [("n_u.ncan", n_u), ("n_cr.ncan", n_cr)] {
                let path = staging.path().join(name);
                crate::fs::write_atomic(&path, &file.to_bytes()?)
                    .with_context(|| format!("{}: cannot write", out.join(name).display()))?;
            }
            staging.write_manifest()?;
            let out = staging.publish()?;
            for name in ["n_u.ncan", "n_cr.ncan"] {
                println!("{}", out.join(name).display());
            }
        }
        CanCommand::CheckLog { log: path, dbc } => {
            let db = match dbc.as_deref() {
                Some(path) => Database::load(path)?,
                None => crate::can::dbc::embedded()?,
            };
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            let lines = log::parse(&text).with_context(|| path.display().to_string())?;
            let problems = db.check_log(&lines);
            for p in problems.iter().take(20) {
                eprintln!("{}: {p}", path.display());
            }
            if !problems.is_empty() {
                bail!(
                    "{}: {} of {} frames disagree with the DBC",
                    path.display(),
                    problems.len(),
                    lines.len()
                );
            }
            println!("CHECKLOG frames={} ok", lines.len());
        }
        CanCommand::Scenario {
            dir,
            law,
            experiment,
            check_report,
            delay,
            torques,
            rig,
            start_deg,
            recoverable,
            excite,
            excitation,
            log,
            encoder_counts,
            angle_noise,
            noise_seed,
        } => scenario(
            &dir,
            law,
            experiment,
            check_report,
            &LoopOverrides {
                delay,
                rig,
                start_deg,
                recoverable,
                excitation: match excite {
                    Some(kind) => Some(excitation_spec(&kind, &excitation)?),
                    None if excitation.amplitude.is_some() || excitation.band.is_some() => {
                        bail!("--amplitude and --band need --excite KIND")
                    }
                    None => None,
                },
                log: log.map(|path| RigLog {
                    path,
                    measurement: crate::data::Measurement {
                        encoder_counts_per_rev: encoder_counts,
                        angle_noise,
                        seed: noise_seed,
                        ..crate::data::Measurement::default()
                    },
                }),
            },
            torques.as_deref(),
        )?,
        CanCommand::RoundTrip {
            interface,
            layout,
            count,
            echo,
        } => round_trip(&interface, layout, count, echo)?,
        CanCommand::Twin { dir, emit_rust } => twin_traces(&dir, emit_rust.as_deref())?,
    }
    Ok(())
}

fn deployed_roles(controller: &DeployedController) -> Vec<ModelRole> {
    let mut roles = Vec::new();
    if controller.model.is_some() {
        roles.push(ModelRole::PlantModel);
    }
    if controller.nets.is_some() {
        roles.extend(ModelRole::NETS);
    }
    roles.push(ModelRole::Controller);
    roles
}

fn print_upload(file: &str, role: ModelRole, u: &tools::UploadReport) {
    println!(
        "UPLOAD file={file} role={} bytes={} data_frames={} flow_frames={} crc={:#010x} seconds={:.4}",
        role.name(),
        u.bytes,
        u.data_frames,
        u.flow_frames,
        u.file_crc,
        u.elapsed.as_secs_f64()
    );
}

/// Where and how `neurocan scenario --log` writes the run.
struct RigLog {
    /// The CSV.
    path: PathBuf,
    /// The encoder and noise of the logged angles.
    measurement: crate::data::Measurement,
}

/// Write `trace` (the input the plant got, its true angles) as an angles-only rig CSV with
/// `log`'s measurement imperfections.
fn write_rig_log(
    log: &RigLog,
    trace: &crate::control::sim::Trace,
    unit: crate::data::InputUnit,
) -> Result<()> {
    log.measurement
        .validate()
        .map_err(|e| anyhow::anyhow!("--encoder-counts/--angle-noise: {e}"))?;
    let column = |i: usize| trace.state.iter().map(|x| x[i]).collect::<Vec<f64>>();
    let (alpha, beta, alpha_rate, beta_rate) = (column(0), column(1), column(2), column(3));
    let zeros = vec![0.0; trace.time.len()];
    let clean = crate::data::Trajectory::from_channels(
        trace.time.clone(),
        trace.torque.clone(),
        unit,
        [&alpha, &beta],
        [&alpha_rate, &beta_rate],
        [&zeros, &zeros],
        false,
    );
    let mut out = Vec::new();
    crate::data::csv_file::write_csv_columns(&log.measurement.apply(&clean), &mut out, true)
        .with_context(|| format!("{}: cannot write", log.path.display()))?;
    crate::fs::write_atomic(&log.path, &out)
        .with_context(|| format!("{}: cannot write", log.path.display()))?;
    println!("LOG {} samples={}", log.path.display(), trace.time.len());
    Ok(())
}

/// What `neurocan scenario` changes of the folder's loop.
struct LoopOverrides {
    /// Samples of sensor delay.
    delay: Option<u8>,
    /// A plant parameter file to run against instead of the folder's plant.
    rig: Option<PathBuf>,
    /// Initial pendulum angle (deg).
    start_deg: Option<f64>,
    /// Scan for the largest recoverable angle instead of one run.
    recoverable: bool,
    /// An identification excitation to add.
    excitation: Option<ExcitationSpec>,
    /// Write the run as a rig log.
    log: Option<RigLog>,
}

/// `neurocan scenario --recoverable`: the largest angle from which the deployed `law`
/// catches and holds the pendulum on `plant`, over the in-process bus
/// ([`recoverable_angle`]).
fn recoverable(
    deployment: &Deployment,
    controller: &DeployedController,
    law: ControllerId,
    plant: &Plant,
    delay: Option<u8>,
) -> Result<()> {
    let node = NodeId::new(1).context("node 1")?;
    let bus = Bus::new(0);
    let thread =
        spawn_node(bus.endpoint(), NodeConfig::new(node)).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut link = bus.endpoint();
    let result = deploy(&mut link, node, controller).and_then(|_| {
        recoverable_angle(
            &mut link,
            node,
            law,
            &plant.pendulum,
            &plant.integrator,
            &deployment.settings,
            delay,
            Duration::from_millis(100),
        )
    });
    thread.stop();
    let angle = result?;
    println!(
        "RECOVERABLE law={} deg={}",
        law.name(),
        angle.map_or_else(|| "none".to_owned(), |a| a.to_string())
    );
    Ok(())
}

/// `neurocan scenario`: the deployed controller on the in-process bus.
fn scenario(
    dir: &Path,
    law: ControllerId,
    experiment: Experiment,
    check_report: bool,
    overrides: &LoopOverrides,
    torques: Option<&Path>,
) -> Result<()> {
    let mut deployment = Deployment::load(dir)?;
    let controller = deployment.controller(dir, law)?;
    let mut plant = deployment.plant().map_err(anyhow::Error::msg)?;
    if let Some(rig) = &overrides.rig {
        plant.pendulum = rig_pendulum(rig, &plant.pendulum, dir)?;
    }
    if let Some(start) = overrides.start_deg {
        set_start_deg(&mut deployment.settings, start)?;
    }
    if overrides.recoverable {
        if experiment != Experiment::Setpoint {
            bail!(
                "--recoverable scans setpoint runs: it takes no --experiment {}",
                experiment.name()
            );
        }
        return recoverable(&deployment, &controller, law, &plant, overrides.delay);
    }
    let mut scenario = deployment.scenario(experiment);
    if let Some(delay) = overrides.delay {
        scenario.delay = delay;
    }
    let node = NodeId::new(1).context("node 1")?;
    let bus = Bus::new(0);
    let thread =
        spawn_node(bus.endpoint(), NodeConfig::new(node)).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut link = bus.endpoint();
    // Generous: a late answer is resent (and answered without a second step).
    let reply_timeout = Duration::from_millis(100);
    let result = deploy(&mut link, node, &controller).and_then(|uploads| {
        run_scenario(
            &mut link,
            node,
            law,
            &plant.pendulum,
            &plant.integrator,
            &scenario,
            overrides.excitation.as_ref(),
            reply_timeout,
        )
        .map(|(run, status)| (uploads, run, status))
    });
    thread.stop();
    let (uploads, run, excitation) = result?;
    for (u, role) in uploads.iter().zip(deployed_roles(&controller)) {
        print_upload(&dir.display().to_string(), role, u);
    }
    let trace = trace_of(&run, &scenario, plant.integrator.sample_period());
    let m = metrics(&trace);
    print_metrics(&run, Some(&m));
    if let Some(log) = &overrides.log {
        write_rig_log(log, &trace, plant.pendulum.actuation().into())?;
    }
    if let (Some(spec), Some(status)) = (&overrides.excitation, excitation) {
        let limit = decode_controller(&controller.controller)?
            .header
            .law
            .torque_limit();
        let regen = regenerate_applied(
            &run,
            &scenario,
            plant.integrator.sample_period(),
            build_controller(&controller)?,
            limit,
            spec,
        )
        .map_err(anyhow::Error::msg)?;
        println!(
            "EXCITATION {} state={} samples={} excited_steps={} contiguous={} regenerated={}",
            describe_spec(&spec.as_sent()?),
            status.state.name(),
            status.samples,
            regen.excited,
            regen.contiguous,
            if regen.mismatches.is_empty() {
                "equal"
            } else {
                "differs"
            }
        );
        if let Some((k, node_input, host_input)) = regen.mismatches.first() {
            bail!(
                "step {k}: the node applied {node_input:e} ({:#010x}), the host regenerates {host_input:e} ({:#010x}); {} of {} steps differ",
                node_input.to_bits(),
                host_input.to_bits(),
                regen.mismatches.len(),
                regen.applied.len()
            );
        }
        if u32::try_from(regen.excited).ok() != Some(status.samples) {
            bail!(
                "{} steps carry the Excited flag but the node reports {} samples added",
                regen.excited,
                status.samples
            );
        }
    }
    if let Some(path) = torques {
        write_torques(path, &run.torques)?;
    }
    if check_report {
        let row = controller
            .entry
            .nominal
            .iter()
            .find(|r| r.experiment == experiment)
            .with_context(|| {
                format!(
                    "{}: no {} row for {}",
                    dir.display(),
                    experiment.name(),
                    law.name()
                )
            })?;
        if row.metrics != m {
            bail!(
                "{} {}: the in-process run differs from the report's row\n  report:     {:?}\n  in-process: {m:?}",
                law.name(),
                experiment.name(),
                row.metrics
            );
        }
        println!(
            "REPORT-ROW law={} experiment={} equal",
            law.name(),
            experiment.name()
        );
    }
    Ok(())
}

/// The section name of a trained controller's trace (`trained-LAW-EXPERIMENT`).
fn trained_section(law: ControllerId, experiment: Experiment) -> String {
    format!("trained-{}-{}", law.name(), experiment.name())
}

/// `neurocan round-trip`: time the round trips, or be the echo of a two-process run.
fn round_trip(interface: &str, layout: Layout, count: u32, echo: bool) -> Result<()> {
    if echo {
        return Ok(round_trip::echo(interface, count, || {
            println!("{}", round_trip::ECHO_READY);
            let _ = std::io::stdout().flush();
        })?);
    }
    let run = round_trip::measure(interface, layout, count, || {
        let program = std::env::current_exe().unwrap_or_else(|_| "neurocan".into());
        let mut command = std::process::Command::new(program);
        command.args(["round-trip", "--echo", "--interface", interface]);
        command.args(["--count", &count.to_string()]);
        command
    })?;
    println!(
        "ROUNDTRIP layout={} round_trips={} seconds={:.6} per_s={:.1} us_each={:.1}",
        layout.name(),
        run.count,
        run.elapsed.as_secs_f64(),
        run.per_second(),
        run.micros_each()
    );
    Ok(())
}

/// `neurocan twin`: every deployed controller through the firmware loop on the host.
fn twin_traces(dir: &Path, emit_rust: Option<&Path>) -> Result<()> {
    let deployment = Deployment::load(dir)?;
    let plant = deployment.plant().map_err(anyhow::Error::msg)?;
    for entry in &deployment.controllers {
        let deployed = deployment.controller(dir, entry.law)?;
        let mut controller = build_controller(&deployed)?;
        for experiment in Experiment::ALL {
            let scenario = deployment.scenario(experiment);
            println!("## compare {}", trained_section(entry.law, experiment));
            println!("{}", Header(&scenario));
            twin::run(
                &plant.pendulum,
                &plant.integrator,
                &mut controller,
                &scenario,
                |row| {
                    println!("{row}");
                },
            )?;
        }
    }
    if let Some(path) = emit_rust {
        let text = rust_module(dir, &deployment, &plant)?;
        crate::fs::write_atomic(path, text.as_bytes())
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    Ok(())
}

/// The controller of a deployed entry, as the node builds it.
fn build_controller(deployed: &DeployedController) -> Result<AnyController> {
    let view = decode_controller(&deployed.controller)?;
    let nets = match &deployed.nets {
        Some((n_u, n_cr)) => Some(neurocan_firmware::control::NctcNets {
            n_cr: twin::inverse_net(n_cr)?,
            n_u: twin::inverse_net(n_u)?,
        }),
        None => None,
    };
    let model = match &deployed.model {
        Some(bytes) => Some(neurocan_firmware::control::ModelNet::from_model(
            &model::decode(bytes)?,
        )?),
        None => None,
    };
    Ok(AnyController::from_file(&view, nets, model)?)
}

/// The Rust module the QEMU image includes: the deployment's plant, integrator and
/// scenarios as constants (printed with `Debug`, which writes every `f64` so that it reads
/// back to the same bits), and its files by absolute path.
fn rust_module(dir: &Path, deployment: &Deployment, plant: &Plant) -> Result<String> {
    use std::fmt::Write as _;
    let dir = dir
        .canonicalize()
        .with_context(|| format!("{}: cannot resolve", dir.display()))?;
    let file = |name: &str| format!("include_bytes!({:?})", dir.join(name).display().to_string());
    let mut out = String::new();
    let _ = writeln!(
        out,
        "// Written by `neurocan twin --emit-rust` from {}; do not edit.",
        dir.display()
    );
    let _ = writeln!(
        out,
        "pub const PLANT: FurutaParams = {:?};",
        plant.pendulum.params()
    );
    let _ = writeln!(
        out,
        "pub const ACTUATION: Actuation = Actuation::{:?};",
        plant.pendulum.actuation()
    );
    let _ = writeln!(
        out,
        "pub const SAMPLE_PERIOD: f64 = {:?};\npub const SUBSTEPS: u32 = {};",
        plant.integrator.sample_period(),
        plant.integrator.substeps()
    );
    let _ = writeln!(
        out,
        "pub const SCENARIOS: [Scenario; {}] = [",
        Experiment::ALL.len()
    );
    for experiment in Experiment::ALL {
        let _ = writeln!(out, "    {:?},", deployment.scenario(experiment));
    }
    let _ = writeln!(out, "];");
    let _ = writeln!(
        out,
        "pub static N_U: &[u8] = {};",
        file(&deployment.n_u.file)
    );
    let _ = writeln!(
        out,
        "pub static N_CR: &[u8] = {};",
        file(&deployment.n_cr.file)
    );
    let model = deployment
        .model
        .as_ref()
        .map_or("&[]".to_owned(), |m| file(&m.file));
    let _ = writeln!(out, "pub static MODEL: &[u8] = {model};");
    let _ = writeln!(
        out,
        "pub static CONTROLLERS: [(&str, &[u8]); {}] = [",
        deployment.controllers.len()
    );
    for c in &deployment.controllers {
        let _ = writeln!(out, "    ({:?}, {}),", c.law.name(), file(&c.file.file));
    }
    let _ = writeln!(out, "];");
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use neurocan_shared::plant::furuta::THESIS_LAB;
    use neurocan_shared::plant::FurutaPendulum;

    #[test]
    fn excitation_options_build_the_spec_and_errors_name_the_option() {
        let args = |amplitude: Option<f32>, band: Option<&str>, seed: u16| ExciteArgs {
            amplitude,
            band: band.map(str::to_owned),
            seed,
            periods: 3000,
        };
        let spec = excitation_spec("aprbs", &args(Some(0.5), Some("2-10"), 7)).unwrap();
        assert_eq!(
            spec.signal,
            ExcitationSignal::Aprbs {
                hold_min: 2,
                hold_max: 10
            }
        );
        assert_eq!((spec.amplitude, spec.seed, spec.periods), (0.5, 7, 3000));
        let prbs = excitation_spec("prbs", &args(Some(0.5), None, 1)).unwrap();
        assert_eq!(prbs.signal, ExcitationSignal::Prbs { hold: 1 });
        let error = |kind: &str, a: ExciteArgs| excitation_spec(kind, &a).unwrap_err().to_string();
        assert!(error("prbs", args(None, None, 1)).contains("--amplitude is needed"));
        assert!(error("prbs", args(Some(-1.0), None, 1)).starts_with("--amplitude -1"));
        assert!(error("prbs", args(Some(40.0), None, 1)).starts_with("--amplitude 40"));
        assert!(error("prbs", args(Some(0.5), None, 5000)).starts_with("--seed 5000"));
        assert!(error("prbs", args(Some(0.5), Some("2-3"), 1)).contains("one hold"));
        assert!(error("multisine", args(Some(0.5), Some("0-9"), 1)).starts_with("--band 0-9"));
        assert!(error("aprbs", args(Some(0.5), Some("9-2"), 1)).starts_with("--band 9-2"));
        assert!(error("aprbs", args(Some(0.5), Some("2-x"), 1)).contains("\"x\""));
        assert!(error("aprbs", args(Some(0.5), Some("300"), 1)).contains("300"));
        assert!(error("sine", args(Some(0.5), None, 1)).contains("expected one of"));
    }

    #[test]
    fn an_uploaded_net_must_be_the_role_it_is_sent_as() {
        let plant = FurutaPendulum::new(THESIS_LAB).unwrap();
        let (n_u, n_cr) = crate::can::nets::linear_inverse_nets(&plant, "thesis-lab");
        let (n_u, n_cr) = (n_u.to_bytes().unwrap(), n_cr.to_bytes().unwrap());
        let path = Path::new("n_u.ncan");
        // The role follows from the file.
        assert_eq!(
            role_of(path, &n_u, None).unwrap(),
            ModelRole::InverseDynamics
        );
        assert_eq!(
            role_of(Path::new("n_cr.ncan"), &n_cr, None).unwrap(),
            ModelRole::ComputedReference
        );
        // The two nets swapped: refused, naming what the file is.
        let err = role_of(path, &n_u, Some(ModelRole::ComputedReference))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("n_u.ncan") && err.contains(ModelRole::InverseDynamics.name()),
            "{err}"
        );
        // A damaged file: the role must be given.
        let mut bad = n_u.clone();
        bad[0] ^= 0xff;
        assert!(role_of(path, &bad, None).is_err());
        assert_eq!(
            role_of(path, &bad, Some(ModelRole::InverseDynamics)).unwrap(),
            ModelRole::InverseDynamics
        );
    }
}
