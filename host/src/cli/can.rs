//! `neurocan upload|commit|abort|mode|status|monitor|record|plant|nets|check-log|scenario`:
//! the CAN tools on a SocketCAN interface (and the setpoint scenario in-process).
//!
//! Closed-loop runs print one `METRICS key=value …` line, which `cargo xtask hil` compares
//! between the vcan guest and the in-process run.
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use neurocan_firmware::node::NodeConfig;
use neurocan_firmware::twin;
use neurocan_shared::can::{ModeCommand, ModelRole, NodeId, ReferenceSetpoint};
use neurocan_shared::plant::{furuta_set, FurutaPendulum, Integrator};

use crate::can::bus::Bus;
use crate::can::dbc::{default_path, Database};
use crate::can::sim::{setpoint_scenario, spawn_node, NetFiles};
use crate::can::tools::{self, controller_by_name, PlantOptions, PlantRun};
use crate::can::{log, nets, CanLink, SocketLink};

/// Interface and node, common to every CAN tool.
#[derive(Debug, Args, Clone)]
pub struct Target {
    /// SocketCAN interface.
    #[arg(long, short, default_value = "vcan0")]
    interface: String,
    /// Node id of the board (0..=15).
    #[arg(long, short, default_value_t = 1)]
    node: u8,
}

impl Target {
    fn node(&self) -> Result<NodeId> {
        NodeId::new(self.node).with_context(|| format!("--node {}: node ids are 0..=15", self.node))
    }

    fn open(&self) -> Result<(SocketLink, NodeId)> {
        Ok((SocketLink::open(&self.interface)?, self.node()?))
    }
}

/// How the plant runs.
#[derive(Debug, Args, Clone)]
pub struct PlantArgs {
    /// Control periods to run.
    #[arg(long, default_value_t = 300)]
    steps: u32,
    /// Real time (one sensor frame per 10 ms) instead of lockstep.
    #[arg(long)]
    realtime: bool,
    /// Initial pendulum angle β (rad).
    #[arg(long, default_value_t = 0.1)]
    initial_beta: f64,
    /// Reference angle β_d (rad) sent before the run.
    #[arg(long)]
    reference: Option<f32>,
    /// Plant: `twin` (the plant the node's built-in gains are designed for) or a built-in
    /// Furuta parameter set.
    #[arg(long, default_value = TWIN_PLANT)]
    plant: String,
}

impl PlantArgs {
    fn plant(&self) -> Result<FurutaPendulum> {
        plant_model(&self.plant)
    }

    fn options(&self) -> PlantOptions {
        PlantOptions {
            steps: self.steps,
            lockstep: !self.realtime,
            initial: [0.0, self.initial_beta, 0.0, 0.0],
            reference: self.reference.map(|beta| ReferenceSetpoint {
                beta,
                ..Default::default()
            }),
            ..PlantOptions::default()
        }
    }
}

/// The CAN subcommands.
#[derive(Debug, Subcommand)]
pub enum CanCommand {
    /// Upload a model file into the node's inactive slot for a role (n_u or n_cr).
    Upload {
        #[command(flatten)]
        target: Target,
        /// Which net: n_u (inverse dynamics) or n_cr (computed reference).
        #[arg(long)]
        role: String,
        /// The model file.
        file: PathBuf,
        /// Flip the bits of this byte before sending (fault test: the node must refuse).
        #[arg(long)]
        corrupt_byte: Option<usize>,
    },
    /// Make every staged net active.
    Commit {
        #[command(flatten)]
        target: Target,
    },
    /// Drop the transfer in progress and every staged net.
    Abort {
        #[command(flatten)]
        target: Target,
    },
    /// Send a mode command: idle, arm, run-pd, run-nctc, run-lqr, stop.
    Mode {
        #[command(flatten)]
        target: Target,
        /// The command.
        command: String,
    },
    /// Show the node's status, counters, models and heartbeat.
    Status {
        #[command(flatten)]
        target: Target,
        /// How long to listen (s).
        #[arg(long, default_value_t = 1.5)]
        timeout: f64,
    },
    /// Print every frame on the bus, decoded.
    Monitor {
        #[command(flatten)]
        target: Target,
        /// Stop after this many seconds.
        #[arg(long)]
        seconds: Option<f64>,
    },
    /// Write every frame on the bus in candump -L format.
    Record {
        #[command(flatten)]
        target: Target,
        /// Output file.
        #[arg(long, short)]
        out: PathBuf,
        /// Stop after this many seconds.
        #[arg(long)]
        seconds: f64,
    },
    /// Run the plant model as a bus node: publish the sensor state, apply the torque.
    Plant {
        #[command(flatten)]
        target: Target,
        #[command(flatten)]
        plant: PlantArgs,
    },
    /// Write NCTC nets built from the plant's linearisation (n_u.ncan, n_cr.ncan).
    Nets {
        /// Output directory.
        #[arg(long, short)]
        out: PathBuf,
        /// Plant: `twin` or a built-in Furuta parameter set.
        #[arg(long, default_value = TWIN_PLANT)]
        plant: String,
    },
    /// Check a candump -L log against the DBC and the decoder.
    CheckLog {
        /// The log.
        log: PathBuf,
        /// The DBC file (default: the repository's).
        #[arg(long)]
        dbc: Option<PathBuf>,
    },
    /// The setpoint scenario (upload, commit, arm, run, plant, stop) on the in-process bus.
    Scenario {
        /// Controller: pd, nctc or lqr.
        #[arg(long, default_value = "pd")]
        controller: String,
        /// Upload these two nets (n_u, n_cr) first.
        #[arg(long, num_args = 2)]
        nets: Vec<PathBuf>,
        #[command(flatten)]
        plant: PlantArgs,
    },
}

/// The name of the twin's plant, the one the node's built-in gains are designed for.
const TWIN_PLANT: &str = "twin";

/// The plant called `name`: `twin` or a built-in Furuta set.
fn plant_model(name: &str) -> Result<FurutaPendulum> {
    let params = if name == TWIN_PLANT {
        twin::PLANT
    } else {
        furuta_set(name)
            .with_context(|| format!("--plant {name}: expected {TWIN_PLANT} or a built-in set"))?
            .params
    };
    FurutaPendulum::new(params).map_err(|e| anyhow::anyhow!("plant {name}: {e:?}"))
}

fn role(name: &str) -> Result<ModelRole> {
    ModelRole::ALL
        .into_iter()
        .find(|r| r.name() == name)
        .with_context(|| format!("--role {name}: expected n_u or n_cr"))
}

fn mode_command(name: &str) -> Result<ModeCommand> {
    Ok(match name {
        "idle" => ModeCommand::Idle,
        "arm" => ModeCommand::Arm,
        "stop" => ModeCommand::Stop,
        other => {
            let controller = other
                .strip_prefix("run-")
                .and_then(controller_by_name)
                .with_context(|| {
                    format!("mode {other}: expected idle, arm, run-pd, run-nctc, run-lqr or stop")
                })?;
            ModeCommand::Run(controller)
        }
    })
}

fn read(path: &PathBuf) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))
}

fn print_metrics(run: &PlantRun) {
    let m = run.metrics();
    println!(
        "METRICS steps={} max_abs_beta={:.6} final_abs_beta={:.6} rms_beta={:.6} rms_torque={:.6} lost={} stale={} steps_per_s={:.1}",
        m.steps, m.max_abs_beta, m.final_abs_beta, m.rms_beta, m.rms_torque, run.lost, run.stale, run.steps_per_second()
    );
}

fn listen(
    link: &mut impl CanLink,
    seconds: Option<f64>,
    mut each: impl FnMut(Duration, &neurocan_shared::can::RawFrame) -> Result<()>,
) -> Result<()> {
    let start = Instant::now();
    loop {
        if seconds.is_some_and(|s| start.elapsed().as_secs_f64() >= s) {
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
            role: name,
            file,
            corrupt_byte,
        } => {
            let (mut link, node) = target.open()?;
            let mut bytes = read(&file)?;
            if let Some(at) = corrupt_byte {
                let len = bytes.len();
                let byte = bytes
                    .get_mut(at)
                    .with_context(|| format!("--corrupt-byte {at}: the file has {len} bytes"))?;
                *byte ^= 0xFF;
            }
            let bar = indicatif::ProgressBar::new(bytes.len() as u64);
            let report = tools::upload(&mut link, node, role(&name)?, &bytes, |sent, _| {
                bar.set_position(sent as u64)
            });
            bar.finish_and_clear();
            let report =
                report.with_context(|| format!("upload of {} to {node}", file.display()))?;
            println!(
                "UPLOAD file={} bytes={} data_frames={} flow_frames={} crc={:#010x} seconds={:.4}",
                file.display(),
                report.bytes,
                report.data_frames,
                report.flow_frames,
                report.file_crc,
                report.elapsed.as_secs_f64()
            );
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
        CanCommand::Mode { target, command } => {
            let (mut link, node) = target.open()?;
            let status = tools::mode(&mut link, node, mode_command(&command)?)?;
            println!(
                "MODE {} controller={} faults={:#04x}",
                status.mode.name(),
                status.controller.name(),
                status.faults.0
            );
        }
        CanCommand::Status { target, timeout } => {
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
                match info.active_crc {
                    Some(crc) => println!(
                        "MODEL role={} active_crc={crc:#010x} slot={} staged={}",
                        info.role.name(),
                        info.active_slot,
                        info.staged
                    ),
                    None => println!(
                        "MODEL role={} active=none staged={}",
                        info.role.name(),
                        info.staged
                    ),
                }
            }
        }
        CanCommand::Monitor { target, seconds } => {
            let mut link = SocketLink::open(&target.interface)?;
            listen(&mut link, seconds, |t, frame| {
                println!("{:10.6} {}", t.as_secs_f64(), tools::describe(frame));
                Ok(())
            })?;
        }
        CanCommand::Record {
            target,
            out,
            seconds,
        } => {
            let mut link = SocketLink::open(&target.interface)?;
            let mut file = std::fs::File::create(&out)
                .with_context(|| format!("{}: cannot create", out.display()))?;
            let epoch = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap_or_default();
            listen(&mut link, Some(seconds), |t, frame| {
                writeln!(
                    file,
                    "{}",
                    log::format_line(epoch + t, &target.interface, frame)
                )
                .with_context(|| format!("{}: write failed", out.display()))
            })?;
        }
        CanCommand::Plant { target, plant } => {
            let (mut link, node) = target.open()?;
            let run = tools::run_plant(
                &mut link,
                node,
                &plant.plant()?,
                &Integrator::DEFAULT,
                &plant.options(),
                |_, _, _| {},
            )?;
            print_metrics(&run);
        }
        CanCommand::Nets { out, plant } => {
            let (n_u, n_cr) = nets::linear_inverse_nets(&plant_model(&plant)?, &plant);
            std::fs::create_dir_all(&out)
                .with_context(|| format!("{}: cannot create", out.display()))?;
            for (name, file) in [("n_u.ncan", n_u), ("n_cr.ncan", n_cr)] {
                let path = out.join(name);
                std::fs::write(&path, file.to_bytes()?)
                    .with_context(|| format!("{}: cannot write", path.display()))?;
                println!("{}", path.display());
            }
        }
        CanCommand::CheckLog { log: path, dbc } => {
            let db = Database::load(dbc.as_deref().unwrap_or(default_path()))?;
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
            controller,
            nets,
            plant,
        } => {
            let controller = controller_by_name(&controller)
                .with_context(|| format!("--controller {controller}: expected pd, nctc or lqr"))?;
            let files = match nets.as_slice() {
                [n_u, n_cr] => Some(NetFiles {
                    n_u: read(n_u)?,
                    n_cr: read(n_cr)?,
                }),
                _ => None,
            };
            let node = NodeId::new(1).context("node 1")?;
            let bus = Bus::new(0);
            let thread = spawn_node(bus.endpoint(), NodeConfig::new(node))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let mut link = bus.endpoint();
            let result = setpoint_scenario(
                &mut link,
                node,
                &plant.plant()?,
                controller,
                files.as_ref(),
                &plant.options(),
            );
            thread.stop();
            let result = result?;
            for u in &result.uploads {
                println!(
                    "UPLOAD bytes={} data_frames={} flow_frames={} crc={:#010x} seconds={:.4}",
                    u.bytes,
                    u.data_frames,
                    u.flow_frames,
                    u.file_crc,
                    u.elapsed.as_secs_f64()
                );
            }
            print_metrics(&result.run);
        }
    }
    Ok(())
}
