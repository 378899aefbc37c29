//! `neurocan cycle`: a rig's identification and design, closed on the rig itself over CAN.
//!
//! A rig with no controller yet starts from its open-loop logs and near-upright drop records
//! (the bootstrap config's `[data.recorded]`); then each cycle
//!
//! 1. deploys the previous design's balancing law on the node,
//! 2. balances the rig while the node adds a known excitation to the law's output (`neurocan
//!    excite`), and records each run from the bus (candump -L, as `neurocan record`),
//! 3. identifies the near-upright model from those closed-loop logs only, designs every law
//!    again from it (`neurocan train` on the derived config, see [`config`]), and prints the
//!    new files' CRCs.
//!
//! The last design is left deployed. Nothing here reads a rig's parameters: the plant is
//! whatever answers on the bus (the real rig, or `neurocan plant --params RIG.toml` in a
//! simulation), and each record run waits for its sensor frames.
//!
//! # The rule a caller relies on
//!
//! `--out` is a NeuroCAN output folder ([`crate::output`]): refused unless new, empty or an
//! earlier cycle's, and published whether the cycle succeeds or not, so a run's recorded
//! logs are never lost to a later step's error (the error is returned after publishing).
//! It holds `design-0` (unless `--from` names one), and per cycle `cycle-K/run-R.log`,
//! `cycle-K/config.toml` and `design-K`.
pub mod config;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use neurocan_shared::can::{
    ControllerId, ExcitationCommand, ExcitationSpec, ExcitationState, Message, ModeCommand, NodeId,
};

use crate::can::sim::deploy;
use crate::can::{log, tools, CanLink, SocketLink};
use crate::control::deploy::Deployment;
use crate::output::Staging;
use crate::pipeline::{self, ExperimentConfig};
pub use config::LogTime;

/// What a cycle does.
#[derive(Clone, Debug)]
pub struct CycleOptions {
    /// The rig's bootstrap config (its `[data.recorded]` names the open-loop logs).
    pub config: PathBuf,
    /// A folder of `neurocan train` to start from instead of training the bootstrap config.
    pub from: Option<PathBuf>,
    /// The output folder.
    pub out: PathBuf,
    /// The SocketCAN interface.
    pub interface: String,
    /// The node.
    pub node: NodeId,
    /// The law that balances the rig during the record runs.
    pub law: ControllerId,
    /// Cycles to run.
    pub cycles: usize,
    /// Record runs per cycle.
    pub runs: usize,
    /// The excitation of run 1; run R uses seed + R − 1.
    pub excitation: ExcitationSpec,
    /// How long a run waits for the rig's first sensor frame.
    pub wait: Duration,
    /// The longest a run records.
    pub max_record: Duration,
    /// How the logs are timed when they are read back.
    pub time: LogTime,
    /// Progress bars while training.
    pub progress: bool,
}

/// How a cycle reaches the bus: a command link per deploy and per record run, and a
/// capture link per record run.
pub trait Bus {
    /// The link type.
    type Link: CanLink;
    /// A link the commands and uploads go through, opened right before they are sent.
    fn command(&self) -> Result<Self::Link>;
    /// A link that hears every frame on the bus, opened before each record run.
    fn capture(&self) -> Result<Self::Link>;
}

/// A SocketCAN interface.
pub struct Socket<'a>(pub &'a str);

impl Bus for Socket<'_> {
    type Link = SocketLink;
    fn command(&self) -> Result<SocketLink> {
        Ok(SocketLink::open(self.0)?)
    }
    fn capture(&self) -> Result<SocketLink> {
        Ok(SocketLink::open_capture(self.0)?)
    }
}

/// Run the cycle on `options.interface`; see the module doc.
pub fn run(options: &CycleOptions) -> Result<()> {
    run_on(options, &Socket(&options.interface))
}

/// Run the cycle on `bus` (`options.interface` only names it in the logs).
pub fn run_on(options: &CycleOptions, bus: &impl Bus) -> Result<()> {
    if options.cycles == 0 || options.runs == 0 {
        bail!("--cycles and --runs must be at least 1");
    }
    let bootstrap_text = std::fs::read_to_string(&options.config)
        .with_context(|| format!("{}: cannot read", options.config.display()))?;
    // Checked in full before anything is sent or written.
    ExperimentConfig::from_file(&options.config)?;
    let bootstrap: toml::Table =
        toml::from_str(&bootstrap_text).with_context(|| format!("{}", options.config.display()))?;
    let bootstrap_dir = std::fs::canonicalize(
        options
            .config
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new(".")),
    )?;
    if let Some(from) = &options.from {
        Deployment::load(from)?;
    }
    let staging = Staging::new(&options.out)?;
    let result = cycles(options, bus, &bootstrap, &bootstrap_dir, staging.path());
    staging.write_manifest()?;
    let staged = staging.path().display().to_string();
    let out = staging.publish()?;
    result.map_err(|e| {
        anyhow::anyhow!(
            "{}",
            format!("{e:#}").replace(&staged, &out.display().to_string())
        )
    })?;
    println!("CYCLE-DONE out={}", out.display());
    Ok(())
}

fn cycles(
    options: &CycleOptions,
    bus: &impl Bus,
    bootstrap: &toml::Table,
    bootstrap_dir: &Path,
    root: &Path,
) -> Result<()> {
    // Each deploy and record run opens its own command link: a link left open through a
    // training hears every frame on the bus meanwhile, and once its receive queue is full the
    // kernel drops what comes next, the node's answer included (measured in the rig guest:
    // after a 626 s training, "no answer to transfer begin within 1s").
    let mut design = match &options.from {
        Some(from) => from.clone(),
        None => {
            let dir = root.join("design-0");
            let config = ExperimentConfig::from_file(&options.config)?;
            train(config, &dir, options.progress)?;
            dir
        }
    };
    print_design(0, &design)?;
    for cycle in 1..=options.cycles {
        deploy_law(&mut bus.command()?, options, &design)?;
        let dir = root.join(format!("cycle-{cycle}"));
        std::fs::create_dir_all(&dir).with_context(|| format!("{}", dir.display()))?;
        let mut logs = Vec::with_capacity(options.runs);
        for run in 1..=options.runs {
            let name = PathBuf::from(format!("run-{run}.log"));
            let seed = options.excitation.seed.saturating_add(run as u16 - 1);
            let spec = ExcitationSpec {
                seed,
                ..options.excitation
            };
            let mut capture = bus.capture()?;
            let summary = record_run(
                &mut bus.command()?,
                &mut capture,
                options,
                spec,
                &dir.join(&name),
                (cycle, run),
            )?;
            println!(
                "CYCLE-RUN cycle={cycle} run={run} seed={seed} frames={} sensor_frames={} excited={} ended={}",
                summary.frames,
                summary.sensor_frames,
                summary.excited,
                summary.ended.map_or("no", ExcitationState::name)
            );
            logs.push(name);
        }
        let derived = config::derive(
            bootstrap,
            bootstrap_dir,
            &dir,
            &logs,
            options.node.get(),
            options.time,
        )?;
        let text = toml::to_string(&derived).context("the derived config")?;
        let path = dir.join("config.toml");
        crate::fs::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("{}: cannot write", path.display()))?;
        let config = ExperimentConfig::parse(
            &text,
            &format!("cycle-{cycle}/config.toml"),
            &std::fs::canonicalize(&dir)?,
        )?;
        let next = root.join(format!("design-{cycle}"));
        train(config, &next, options.progress)?;
        print_design(cycle, &next)?;
        design = next;
    }
    deploy_law(&mut bus.command()?, options, &design)
}

fn train(config: ExperimentConfig, dir: &Path, progress: bool) -> Result<()> {
    let started = Instant::now();
    pipeline::run(config, dir, progress)?;
    println!(
        "CYCLE-TRAINED {} seconds={:.1}",
        dir.file_name().unwrap_or_default().to_string_lossy(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// One line with the CRC of every file a design deploys.
fn print_design(k: usize, dir: &Path) -> Result<()> {
    let d = Deployment::load(dir)?;
    let mut line = format!("DESIGN {k} n_u={} n_cr={}", d.n_u.crc, d.n_cr.crc);
    if let Some(model) = &d.model {
        line.push_str(&format!(" model={}", model.crc));
    }
    for c in &d.controllers {
        line.push_str(&format!(" {}={}", c.law.name(), c.file.crc));
    }
    println!("{line}");
    Ok(())
}

fn deploy_law(link: &mut impl CanLink, options: &CycleOptions, dir: &Path) -> Result<()> {
    let deployment = Deployment::load(dir)?;
    let controller = deployment.controller(dir, options.law)?;
    deploy(link, options.node, &controller)
        .with_context(|| format!("deploy {} to {}", options.law.name(), options.node))?;
    println!(
        "CYCLE-DEPLOY law={} crc={}",
        options.law.name(),
        controller.entry.file.crc
    );
    Ok(())
}

/// What one record run caught.
struct RunSummary {
    frames: usize,
    sensor_frames: usize,
    excited: usize,
    ended: Option<ExcitationState>,
}

/// After the excitation ends, the log goes on this long (the loop's response to its last
/// samples); a lockstep loop that goes quiet this long has ended.
const TAIL: Duration = Duration::from_millis(1000);

/// Arm, run the law, start the excitation, then record from the rig's first sensor frame
/// until the excitation has ended and [`TAIL`] has passed, the loop has been quiet for
/// [`TAIL`], or `max_record`; then stop the node.
fn record_run(
    command: &mut impl CanLink,
    capture: &mut impl CanLink,
    options: &CycleOptions,
    spec: ExcitationSpec,
    path: &Path,
    (cycle, run): (usize, usize),
) -> Result<RunSummary> {
    let node = options.node;
    let mut file = std::io::BufWriter::new(
        crate::fs::create_streamed(path)
            .with_context(|| format!("{}: cannot create", path.display()))?,
    );
    tools::mode(command, node, ModeCommand::Arm)?;
    tools::mode(command, node, ModeCommand::Run(options.law))?;
    tools::excite(command, node, ExcitationCommand::Start(spec.as_sent()?))?;
    println!(
        "CYCLE-WAIT cycle={cycle} run={run}: waiting for the rig's loop (release the pendulum near upright)"
    );
    std::io::stdout().flush()?;
    let epoch = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let start = Instant::now();
    let mut summary = RunSummary {
        frames: 0,
        sensor_frames: 0,
        excited: 0,
        ended: None,
    };
    let (mut first_sensor, mut last_loop, mut ended_at) = (None, start, None::<Instant>);
    loop {
        let now = Instant::now();
        match first_sensor {
            None if now - start > options.wait => bail!(
                "cycle {cycle} run {run}: no sensor frame of node {node} on {} within {:.0} s",
                options.interface,
                options.wait.as_secs_f64()
            ),
            Some(first) if now - first > options.max_record => break,
            Some(_) if now - last_loop > TAIL => break,
            _ => {}
        }
        if ended_at.is_some_and(|t| now - t > TAIL) {
            break;
        }
        let Some(frame) = capture.recv(Duration::from_millis(50))? else {
            continue;
        };
        let at = epoch + (Instant::now() - start);
        writeln!(file, "{}", log::format_line(at, &options.interface, &frame))
            .with_context(|| format!("{}: write failed", path.display()))?;
        summary.frames += 1;
        let Ok((from, message)) = Message::decode_frame(&frame) else {
            continue;
        };
        if from != node {
            continue;
        }
        match message {
            Message::Sensor(_) => {
                summary.sensor_frames += 1;
                first_sensor.get_or_insert_with(Instant::now);
                last_loop = Instant::now();
            }
            Message::Actuator(a) => {
                last_loop = Instant::now();
                if a.flags.excited {
                    summary.excited += 1;
                }
            }
            Message::ExcitationStatus(s)
                if s.state != ExcitationState::Running && summary.excited > 0 =>
            {
                summary.ended = Some(s.state);
                ended_at.get_or_insert_with(Instant::now);
            }
            _ => {}
        }
    }
    file.flush()
        .with_context(|| format!("{}: write failed", path.display()))?;
    // The command socket heard the whole run; what it buffered is not the stop's answer.
    while command.recv(Duration::from_millis(1))?.is_some() {}
    tools::mode(command, node, ModeCommand::Stop)?;
    if summary.excited == 0 {
        bail!(
            "cycle {cycle} run {run}: the node added no excitation sample ({} sensor frames logged in {})",
            summary.sensor_frames,
            path.display()
        );
    }
    Ok(summary)
}
