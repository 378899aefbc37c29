//! A scope's samples as the report's figures, and the snapshot files.
//!
//! [`Traces::of`] takes the traces out of a [`Scope`] (time in seconds from the scope's
//! first frame; β with the reference, α, α̇, the input `u` with the limit), exactly the
//! values the samples hold: nothing is filtered or resampled, so a figure of a recorded run
//! shows the frames' own values. [`draw`] draws them with [`crate::report::plot::draw`] (PNG,
//! or SVG for a `.svg` name), one panel per trace. [`write_log`] writes frames as a
//! `candump -L` log ([`crate::can::log::format_line`]), which [`super::replay::load`] reads
//! back to the same frames and times. Both write through a temporary file and a rename.

use std::path::{Path, PathBuf};
use std::time::Duration;

use neurocan_shared::can::RawFrame;

use super::model::Scope;
use crate::report::plot::{self, Panel, PlotError, Series};

/// The traces of a scope, one value per sample (NaN where a value is not available, or the
/// input of a sensor frame nobody answered).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Traces {
    /// Sample time (s) from the scope's first frame.
    pub time: Vec<f64>,
    /// β (rad, zero upright), unwrapped.
    pub beta: Vec<f64>,
    /// The reference β (rad).
    pub reference: Vec<f64>,
    /// α (rad), unwrapped.
    pub alpha: Vec<f64>,
    /// α̇ (rad/s).
    pub alpha_rate: Vec<f64>,
    /// The input applied after the sample (the answer's torque).
    pub input: Vec<f64>,
    /// The input limit, if known.
    pub limit: Option<f64>,
}

impl Traces {
    /// The traces of `scope`'s samples from `span_us` before its newest frame on (`None`:
    /// all it holds).
    pub fn of(scope: &Scope, span_us: Option<u64>) -> Self {
        let zero = scope.first_us().unwrap_or(0);
        let from = span_us.map_or(0, |span| scope.newest_us().saturating_sub(span));
        let mut t = Self {
            limit: scope.config().limit,
            ..Self::default()
        };
        for s in scope.samples().iter().filter(|s| s.time_us >= from) {
            t.time.push(s.time_us.saturating_sub(zero) as f64 * 1e-6);
            t.beta.push(s.beta);
            t.reference.push(s.reference);
            t.alpha.push(s.alpha);
            t.alpha_rate.push(s.alpha_rate);
            t.input.push(s.input());
        }
        t
    }

    /// Whether any reference was seen.
    pub fn has_reference(&self) -> bool {
        self.reference.iter().any(|r| r.is_finite())
    }
}

/// Image width and the height of each panel (pixels).
pub const WIDTH: u32 = 1000;
/// See [`WIDTH`].
pub const PANEL_HEIGHT: u32 = 260;

/// Draw `traces` to `path` (PNG, or SVG by the name), four panels: β and the reference, α,
/// α̇, u and ±limit. `title` heads the first panel.
pub fn draw(path: &Path, traces: &Traces, title: &str) -> Result<(), PlotError> {
    let t = &traces.time;
    let ends = match (t.first(), t.last()) {
        (Some(a), Some(b)) => vec![*a, *b],
        _ => Vec::new(),
    };
    let limit = traces
        .limit
        .map(|l| (vec![l; ends.len()], vec![-l; ends.len()]));
    let mut beta = vec![Series::solid("β", t, &traces.beta)];
    if traces.has_reference() {
        beta.push(Series::dashed("reference", t, &traces.reference));
    }
    let mut input = vec![Series::solid("u", t, &traces.input)];
    if let Some((up, down)) = &limit {
        input.push(Series::dashed("+limit", &ends, up));
        input.push(Series::dashed("−limit", &ends, down));
    }
    let panel = |title: String, y: &str, series| Panel {
        title,
        x_label: "t (s)".into(),
        y_label: y.into(),
        log_y: false,
        series,
    };
    let panels = [
        panel(format!("{title}: pendulum β"), "rad", beta),
        panel(
            "arm α".into(),
            "rad",
            vec![Series::solid("α", t, &traces.alpha)],
        ),
        panel(
            "arm rate dα/dt".into(),
            "rad/s",
            vec![Series::solid("dα/dt", t, &traces.alpha_rate)],
        ),
        panel("input u".into(), "u", input),
    ];
    plot::draw(path, &panels, WIDTH, PANEL_HEIGHT)
}

/// Write `frames` (receive time µs, frame) as a `candump -L` log on `interface`.
pub fn write_log<'a>(
    path: &Path,
    frames: impl IntoIterator<Item = &'a (u64, RawFrame)>,
    interface: &str,
) -> std::io::Result<()> {
    let mut text = String::new();
    for (t, frame) in frames {
        text.push_str(&crate::can::log::format_line(
            Duration::from_micros(*t),
            interface,
            frame,
        ));
        text.push('\n');
    }
    crate::fs::write_atomic(path, text.as_bytes())
}

/// Why a snapshot could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// The figure.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The log.
    #[error("{path}: cannot write: {source}")]
    Log {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Save what the scope shows: the traces of the last `span_us` as `DIR/STEM.png` and the
/// frames of the window as `DIR/STEM.log`, where STEM names the node and the newest frame's
/// time (`scope-node1-1700000123.456789`). Returns the two paths.
pub fn snapshot(
    scope: &Scope,
    span_us: Option<u64>,
    dir: &Path,
    interface: &str,
) -> Result<(PathBuf, PathBuf), SnapshotError> {
    let newest = scope.newest_us();
    let stem = format!(
        "scope-node{}-{}.{:06}",
        scope.config().node.get(),
        newest / 1_000_000,
        newest % 1_000_000
    );
    let png = dir.join(format!("{stem}.png"));
    let log = dir.join(format!("{stem}.log"));
    let traces = Traces::of(scope, span_us);
    draw(&png, &traces, &format!("{}", scope.config().node))?;
    let from = span_us.map_or(0, |span| newest.saturating_sub(span));
    write_log(
        &log,
        scope.frames().iter().filter(|(t, _)| *t >= from),
        interface,
    )
    .map_err(|source| SnapshotError::Log {
        path: log.clone(),
        source,
    })?;
    Ok((png, log))
}

/// Why `neurocan plot` could not draw a log.
#[derive(Debug, thiserror::Error)]
pub enum PlotLogError {
    /// The log.
    #[error(transparent)]
    Replay(#[from] super::replay::ReplayError),
    /// The figure.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// Nothing of the node in the log.
    #[error("{path}: no sensor frame of {node} in {frames} frames (nodes with frames: {seen})")]
    NoSamples {
        /// The log.
        path: PathBuf,
        /// The node asked for.
        node: neurocan_shared::can::NodeId,
        /// Frames in the log.
        frames: usize,
        /// The nodes the log has frames of.
        seen: String,
    },
}

/// `neurocan plot`: the whole run of `config.node` in the log at `log` (the window of
/// `config` is ignored: everything is kept), drawn to `out`. Returns the scope that drew
/// it, for its figures.
pub fn plot_log(
    log: &Path,
    out: &Path,
    config: &super::ScopeConfig,
) -> Result<Scope, PlotLogError> {
    let recording = super::replay::load(log)?;
    let mut scope = Scope::new(super::ScopeConfig {
        window_us: None,
        ..config.clone()
    });
    for (t, frame) in &recording.frames {
        scope.feed(*t, frame);
    }
    if scope.samples().is_empty() {
        let seen: Vec<String> = scope
            .nodes_seen()
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(k, _)| k.to_string())
            .collect();
        return Err(PlotLogError::NoSamples {
            path: log.to_owned(),
            node: config.node,
            frames: recording.frames.len(),
            seen: if seen.is_empty() {
                "none".into()
            } else {
                seen.join(", ")
            },
        });
    }
    let name = log
        .file_name()
        .map_or_else(|| "log".into(), |n| n.to_string_lossy().into_owned());
    draw(
        out,
        &Traces::of(&scope, None),
        &format!("{name}, {}", config.node),
    )?;
    Ok(scope)
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use neurocan_firmware::node::NodeConfig;
    use neurocan_firmware::twin;
    use neurocan_shared::can::{ControllerId, ModeCommand, NodeId};
    use neurocan_shared::plant::{FurutaPendulum, Integrator};

    use super::*;
    use crate::can::bus::Bus;
    use crate::can::sim::spawn_node;
    use crate::can::tools::{self, PlantOptions};
    use crate::scope::ScopeConfig;

    /// The signals' resolutions (rad, rad/s), from the DBC, and f32 rounding of the values.
    const ANGLE_QUANTUM: f64 = 0.0005;
    const RATE_QUANTUM: f64 = 0.01;

    #[test]
    fn a_bus_run_plotted_from_its_log_shows_the_runs_own_traces() {
        let bus = Bus::new(7);
        let node = NodeId::new(1).unwrap();
        let thread = spawn_node(bus.endpoint(), NodeConfig::new(node)).unwrap();
        let mut host = bus.endpoint();
        let steps = 200;
        let run = (|| {
            tools::mode(&mut host, node, ModeCommand::Arm)?;
            tools::mode(&mut host, node, ModeCommand::Run(ControllerId::Pd))?;
            let options = PlantOptions {
                steps,
                reply_timeout: Duration::from_millis(100),
                ..PlantOptions::default()
            };
            let plant = FurutaPendulum::new(twin::PLANT).unwrap();
            let run = tools::run_plant(
                &mut host,
                node,
                &plant,
                &Integrator::DEFAULT,
                &options,
                |_, _, _| {},
            )?;
            tools::mode(&mut host, node, ModeCommand::Stop)?;
            Ok::<_, tools::ToolError>(run)
        })();
        thread.stop();
        let run = run.unwrap();
        // The log as `neurocan record` writes it: wall-clock stamps.
        let dir = std::env::temp_dir().join(format!("neurocan-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("run.log");
        let epoch = 1_700_000_000_000_000u64;
        let frames: Vec<(u64, RawFrame)> = bus
            .log()
            .iter()
            .map(|(t, f)| (epoch + t.as_micros() as u64, *f))
            .collect();
        write_log(&log, &frames, "vcan0").unwrap();
        let png = dir.join("run.png");
        let limit = f64::from(twin::PD.torque_limit);
        let config = ScopeConfig {
            limit: Some(limit),
            ..ScopeConfig::new(node, Some(1))
        };
        let scope = plot_log(&log, &png, &config).unwrap();
        let traces = Traces::of(&scope, None);
        // One sample per period of the run, and the run's own torques, bit for bit (the
        // torque travels as an f32).
        assert_eq!(traces.time.len(), steps as usize);
        let torques: Vec<f64> = run.torques.iter().map(|t| f64::from(*t)).collect();
        assert_eq!(traces.input, torques);
        assert!(traces.input.iter().all(|u| u.abs() <= limit));
        // The plant's state, to the frame's resolution.
        for (k, state) in run.states.iter().enumerate() {
            let (a, b, r) = (traces.alpha[k], traces.beta[k], traces.alpha_rate[k]);
            assert!(
                (a - state[0]).abs() <= ANGLE_QUANTUM / 2.0 + 1e-6,
                "α[{k}] {a} vs {}",
                state[0]
            );
            assert!(
                (b - state[1]).abs() <= ANGLE_QUANTUM / 2.0 + 1e-6,
                "β[{k}] {b} vs {}",
                state[1]
            );
            assert!(
                (r - state[2]).abs() <= RATE_QUANTUM / 2.0 + 1e-5,
                "α̇[{k}] {r} vs {}",
                state[2]
            );
        }
        // Every sensor frame answered once, nothing skipped.
        let sum = scope.summary();
        assert_eq!((sum.samples, sum.answered, sum.unanswered), (200, 200, 0));
        assert_eq!(scope.tally().seq_skipped, 0);
        assert_eq!(scope.tally().resent, u64::from(run.lost));
        // The figure decodes, at the size four panels make, and each panel has ink.
        let image = image::open(&png).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), (WIDTH, 4 * PANEL_HEIGHT));
        for panel in 0..4 {
            let ink = (panel * PANEL_HEIGHT..(panel + 1) * PANEL_HEIGHT)
                .flat_map(|y| (0..WIDTH).map(move |x| (x, y)))
                .filter(|&(x, y)| image.get_pixel(x, y).0 != [255, 255, 255])
                .count();
            assert!(ink > 2_000, "panel {panel}: {ink} pixels drawn");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
