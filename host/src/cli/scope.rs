//! `neurocan plot` and `neurocan scope`: a node's loop drawn from a `candump -L` log, or
//! watched live on a SocketCAN interface (or a log replayed) in a terminal view.
//!
//! Both print one `SCOPE key=value …` line of the figures at the end (samples, answers,
//! latency, deadline misses, frames skipped or dropped), so a script can compare a replay
//! with the live run it recorded.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use neurocan_shared::can::NodeId;
use neurocan_shared::model::controller::decode_controller;

use crate::scope::{figures, replay, Scope, ScopeConfig};

/// The node, the deadline and the input limit: what both commands need to read a loop.
#[derive(Debug, Args, Clone)]
pub struct LoopArgs {
    /// Node id of the board (0..=15).
    #[arg(long, short, default_value_t = 1, value_parser = clap::value_parser!(u8).range(0..=15))]
    node: u8,
    /// An answer later than this after its sensor frame is a deadline miss (ms).
    #[arg(long, default_value_t = 10.0, value_parser = positive_ms)]
    deadline_ms: f64,
    /// The input limit to draw (|u| ≤ LIMIT, in the input's unit): it is in the controller
    /// file, not on the bus.
    #[arg(long, conflicts_with = "controller", value_parser = positive)]
    limit: Option<f64>,
    /// Take the input limit from this controller file (`.ncan`).
    #[arg(long)]
    controller: Option<PathBuf>,
}

fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("{s:?}: not a positive number")),
    }
}

fn positive_ms(s: &str) -> Result<f64, String> {
    positive(s).and_then(|x| {
        if x <= 60_000.0 {
            Ok(x)
        } else {
            Err(format!("{s}: more than a minute"))
        }
    })
}

impl LoopArgs {
    /// The scope configuration with a window of `window_us`.
    pub fn config(&self, window_us: Option<u64>) -> Result<ScopeConfig> {
        let node = NodeId::new(self.node)
            .with_context(|| format!("--node {}: node ids are 0..=15", self.node))?;
        let limit = match (&self.controller, self.limit) {
            (Some(path), _) => Some(controller_limit(path)?),
            (None, limit) => limit,
        };
        Ok(ScopeConfig {
            deadline_us: (self.deadline_ms * 1e3).round() as u64,
            limit,
            ..ScopeConfig::new(node, window_us)
        })
    }
}

/// The torque limit of the controller file at `path`.
fn controller_limit(path: &Path) -> Result<f64> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let view = decode_controller(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not a controller file: {e}", path.display()))?;
    Ok(f64::from(view.header.law.torque_limit()))
}

/// `neurocan plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// A `candump -L` log (`neurocan record`, `candump -L`).
    log: PathBuf,
    /// The figure (PNG; SVG for a `.svg` name).
    #[arg(long, short)]
    out: PathBuf,
    #[command(flatten)]
    loop_args: LoopArgs,
}

/// The `SCOPE …` line of a scope's figures.
pub fn scope_line(scope: &Scope) -> String {
    let s = scope.summary();
    let t = scope.tally();
    let latency = s.latency.map_or_else(
        || "latency_us=none".to_owned(),
        |l| {
            format!(
                "latency_us_min={} latency_us_median={} latency_us_p99={} latency_us_max={}",
                l.min, l.median, l.p99, l.max
            )
        },
    );
    format!(
        "SCOPE node={} frames={} samples={} answered={} late={} unanswered={} deadline_misses={} \
         {latency} rate_hz={:.3} span_s={:.6} max_abs_beta={} max_abs_input={} resent={} \
         seq_skipped={} stale_answers={} undecodable={} dropped={}",
        scope.config().node.get(),
        t.frames,
        s.samples,
        s.answered,
        s.late,
        s.unanswered,
        s.deadline_misses(),
        s.rate_hz,
        s.span_s,
        s.max_abs_beta,
        s.max_abs_input,
        t.resent,
        t.seq_skipped,
        t.stale_answers,
        t.undecodable,
        t.dropped,
    )
}

/// Refuse a figure name the plotting cannot write: the bitmap backend picks the image format
/// by the name's extension (and fails late on any other), so only `.png` and `.svg` go.
fn figure_name(out: &Path) -> Result<()> {
    match out.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("png") || e.eq_ignore_ascii_case("svg") => Ok(()),
        _ => anyhow::bail!("{}: a figure's name ends in .png or .svg", out.display()),
    }
}

/// Run `neurocan plot`.
pub fn plot(args: PlotArgs) -> Result<()> {
    figure_name(&args.out)?;
    let config = args.loop_args.config(None)?;
    let scope = figures::plot_log(&args.log, &args.out, &config)?;
    println!("{}", scope_line(&scope));
    println!("{}", args.out.display());
    Ok(())
}

/// Read a log for the replay.
pub fn load(path: &Path) -> Result<replay::Recording> {
    Ok(replay::load(path)?)
}

/// `neurocan scope`.
#[derive(Debug, Args)]
pub struct ScopeArgs {
    /// SocketCAN interface to watch (read only).
    #[arg(long, short, required_unless_present = "log", conflicts_with = "log")]
    interface: Option<String>,
    /// Replay this `candump -L` log instead.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Replay speed: log seconds per wall second, or `max` [default: 1].
    #[arg(long, requires = "log", conflicts_with = "interface")]
    speed: Option<replay::Speed>,
    /// The time base shown at the start (s; the keys step through 1 … 120).
    #[arg(long, default_value_t = 10)]
    span: u64,
    /// How much time the scope keeps (s): the longest time base and the snapshot's frames.
    #[arg(long, default_value_t = 60.0, value_parser = positive)]
    window: f64,
    /// Where the snapshot key writes its PNG and candump log.
    #[arg(long, default_value = ".")]
    snapshot_dir: PathBuf,
    /// No terminal view: read (live: for --duration seconds; a log: to its end, at --speed),
    /// then print the SCOPE line.
    #[arg(long)]
    headless: bool,
    /// Live: stop after this many seconds (default: until q or Ctrl-C).
    #[arg(long, value_parser = positive)]
    duration: Option<f64>,
    #[command(flatten)]
    loop_args: LoopArgs,
}

/// Where the app's frames come from while it runs.
enum Feed {
    Live(crate::scope::live::Reader),
    Replay(replay::Player),
}

impl Feed {
    /// Hand the app what arrived in `wall` time. A replay does not advance while paused.
    fn pump(&mut self, app: &mut crate::scope::App, wall: std::time::Duration) -> Result<()> {
        match self {
            Self::Live(reader) => {
                for (t, frame) in reader.drain(usize::MAX) {
                    app.feed(t, &frame);
                }
                app.note_dropped(reader.take_dropped());
                if let Some(e) = reader.failure() {
                    return Err(e.into());
                }
            }
            Self::Replay(player) => {
                if !app.paused() {
                    for (t, frame) in player.advance(wall) {
                        app.feed(*t, frame);
                    }
                }
                app.ended = player.finished();
            }
        }
        Ok(())
    }
}

/// Run `neurocan scope`.
pub fn scope(args: ScopeArgs) -> Result<()> {
    use crate::scope::app::{App, Source};
    use std::time::{Duration, Instant};
    let window_us = (args.window * 1e6).round() as u64;
    let config = args.loop_args.config(Some(window_us))?;
    let speed = args.speed.unwrap_or(replay::Speed::Times(1.0));
    let (source, mut feed) = match (&args.interface, &args.log) {
        (_, Some(path)) => {
            let recording = load(path)?;
            (
                Source::Replay {
                    path: path.display().to_string(),
                    interface: recording.interface.clone(),
                    speed: match speed {
                        replay::Speed::Max => "max".into(),
                        replay::Speed::Times(x) => x.to_string(),
                    },
                },
                Feed::Replay(replay::Player::new(recording.frames, speed)),
            )
        }
        (Some(interface), None) => (
            Source::Live {
                interface: interface.clone(),
            },
            Feed::Live(crate::scope::live::Reader::open(interface)?),
        ),
        (None, None) => anyhow::bail!("give --interface or --log"),
    };
    let mut app = App::new(
        Scope::new(config),
        source,
        args.span,
        args.snapshot_dir.clone(),
    );
    let start = Instant::now();
    let out_of_time = |start: Instant| {
        args.duration
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
    };
    let mut last = Instant::now();
    if args.headless {
        loop {
            let now = Instant::now();
            feed.pump(&mut app, now - last)?;
            last = now;
            if app.ended || out_of_time(start) {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    } else {
        use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
        let mut terminal = ratatui::try_init().context("cannot start the terminal view")?;
        let result = (|| -> Result<()> {
            loop {
                let now = Instant::now();
                feed.pump(&mut app, now - last)?;
                last = now;
                terminal.draw(|f| crate::scope::view::render(f, &app))?;
                if event::poll(Duration::from_millis(50))? {
                    if let Event::Key(k) = event::read()? {
                        if k.kind == KeyEventKind::Press {
                            match k.code {
                                KeyCode::Char('c')
                                    if k.modifiers.contains(KeyModifiers::CONTROL) =>
                                {
                                    app.quit = true
                                }
                                KeyCode::Char(c) => {
                                    if let Some(key) = crate::scope::app::Key::of_char(c) {
                                        app.key(key);
                                    }
                                }
                                KeyCode::Esc => app.quit = true,
                                _ => {}
                            }
                        }
                    }
                }
                if app.quit || out_of_time(start) {
                    return Ok(());
                }
            }
        })();
        ratatui::restore();
        result?;
    }
    println!("{}", scope_line(app.live()));
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use crate::cli::Cli;
    use neurocan_shared::control::LawConfig;
    use neurocan_shared::model::controller::{encode_controller, ControllerHeader, NetCrcs};
    use neurocan_shared::model::NetworkKind;

    #[test]
    fn the_limit_comes_from_the_controller_file_or_the_error_names_it() {
        let pd = neurocan_firmware::twin::PD;
        let header = ControllerHeader {
            kind: NetworkKind::Controller,
            name: "pd",
            provenance: "test",
            law: LawConfig::Pd(pd),
            nets: NetCrcs::default(),
            predictor: None,
        };
        let mut bytes = vec![0u8; neurocan_shared::model::MAX_FILE_LEN];
        let len = encode_controller(&header, &mut bytes).unwrap();
        let dir = std::env::temp_dir().join(format!("neurocan-limit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("pd.ncan");
        std::fs::write(&path, &bytes[..len]).unwrap();
        assert_eq!(
            super::controller_limit(&path).unwrap(),
            f64::from(pd.torque_limit)
        );
        std::fs::write(&path, b"not a model file").unwrap();
        let e = super::controller_limit(&path).unwrap_err().to_string();
        assert!(
            e.contains("pd.ncan") && e.contains("not a controller file"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn parses(args: &[&str]) -> Result<(), String> {
        Cli::try_parse_from(args)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_figure_name_must_end_in_png_or_svg() {
        for ok in ["run.png", "a/b.SVG", "x.Png"] {
            super::figure_name(std::path::Path::new(ok)).unwrap();
        }
        for bad in ["run", "run.ncan", "run.png.txt"] {
            let e = super::figure_name(std::path::Path::new(bad))
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(bad) && e.contains(".png or .svg"), "{e}");
        }
    }

    #[test]
    fn the_commands_parse_and_refuse_what_they_should() {
        parses(&[
            "neurocan", "plot", "run.log", "-o", "run.png", "--node", "3",
        ])
        .unwrap();
        parses(&["neurocan", "scope", "-i", "vcan0", "--node", "1"]).unwrap();
        parses(&["neurocan", "scope", "--log", "run.log", "--speed", "max"]).unwrap();
        for (args, says) in [
            (&["neurocan", "scope"][..], "--interface"),
            (
                &["neurocan", "scope", "-i", "vcan0", "--log", "a.log"],
                "cannot be used",
            ),
            (
                &["neurocan", "scope", "-i", "vcan0", "--speed", "2"],
                "cannot be used",
            ),
            (
                &["neurocan", "scope", "--log", "a", "--speed", "0"],
                "positive",
            ),
            (
                &["neurocan", "plot", "a.log", "-o", "a.png", "--node", "16"],
                "16",
            ),
            (
                &["neurocan", "plot", "a.log", "-o", "a.png", "--limit=-1"],
                "positive",
            ),
            (
                &[
                    "neurocan",
                    "plot",
                    "a",
                    "-o",
                    "b",
                    "--limit",
                    "1",
                    "--controller",
                    "c",
                ],
                "cannot be used",
            ),
        ] {
            let Err(e) = parses(args) else {
                panic!("{args:?} parsed")
            };
            assert!(e.contains(says), "{args:?}: {e}");
        }
    }
}
