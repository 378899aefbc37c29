//! The scope's terminal view: [`render`] draws an [`App`] into a ratatui frame.
//!
//! Left, four charts over the time base: β with the reference, α, α̇, and u with ±limit.
//! Right, the node: mode, the law (the one that ran, the selected one, the controller file's),
//! the active files' CRCs, the status and counters frames, the heartbeat, the loop's rate,
//! latency and deadline misses, and what the scope itself missed. Below, the last key's
//! result and the keys. Drawing only reads the app: the same app drawn twice gives the same
//! screen, so a test can draw into ratatui's `TestBackend` and read the text.

use ratatui::layout::{Constraint, Direction, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph};
use ratatui::Frame;

use neurocan_shared::can::{FaultFlags, ModelRole};

use super::app::{App, Key, Source};
use super::model::{Sample, Scope};

/// One chart's lines: `(name, colour, points)`.
type Lines = Vec<(&'static str, Color, Vec<(f64, f64)>)>;

/// Seconds from the scope's first frame.
fn seconds(scope: &Scope, t_us: u64) -> f64 {
    t_us.saturating_sub(scope.first_us().unwrap_or(0)) as f64 * 1e-6
}

fn points(scope: &Scope, from_us: u64, value: impl Fn(&Sample) -> f64) -> Vec<(f64, f64)> {
    scope
        .samples()
        .iter()
        .filter(|s| s.time_us >= from_us)
        .map(|s| (seconds(scope, s.time_us), value(s)))
        .filter(|(_, y)| y.is_finite())
        .collect()
}

fn number(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

fn chart(frame: &mut Frame<'_>, area: Rect, title: &str, x: [f64; 2], lines: &Lines) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, _, pts) in lines {
        for (_, y) in pts {
            lo = lo.min(*y);
            hi = hi.max(*y);
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (-1.0, 1.0);
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.1 };
    let (lo, hi) = (lo - pad, hi + pad);
    let datasets = lines
        .iter()
        .map(|(name, colour, pts)| {
            Dataset::default()
                .name(*name)
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::default().fg(*colour))
                .data(pts)
        })
        .collect();
    let widget = Chart::new(datasets)
        .block(
            Block::default()
                .borders(Borders::ALL)
                .title(title.to_owned()),
        )
        .x_axis(
            Axis::default()
                .bounds(x)
                .labels([format!("{:.1} s", x[0]), format!("{:.1} s", x[1])]),
        )
        .y_axis(
            Axis::default()
                .bounds([lo, hi])
                .labels([number(lo), number(hi)]),
        );
    frame.render_widget(widget, area);
}

fn fault_names(faults: FaultFlags) -> String {
    let names = [
        (FaultFlags::WATCHDOG, "watchdog"),
        (FaultFlags::BUS_OFF, "bus-off"),
        (FaultFlags::ERROR_PASSIVE, "error-passive"),
        (FaultFlags::NON_FINITE, "non-finite"),
        (FaultFlags::CONTROLLER_UNAVAILABLE, "controller-unavailable"),
        (FaultFlags::OVERRUN, "overrun"),
        (FaultFlags::TX_FAILED, "tx-failed"),
    ];
    let set: Vec<&str> = names
        .iter()
        .filter(|(bit, _)| faults.has(*bit))
        .map(|(_, n)| *n)
        .collect();
    if set.is_empty() {
        "none".into()
    } else {
        set.join(",")
    }
}

/// The right-hand panel's lines.
pub fn info_lines(app: &App) -> Vec<Line<'static>> {
    let scope = app.shown();
    let node = scope.node_state();
    let now = scope.newest_us();
    let age = |t: u64| format!("{:.1} s ago", now.saturating_sub(t) as f64 * 1e-6);
    let mut out = Vec::new();
    let mut row = |label: &str, text: String| {
        out.push(Line::from(vec![
            Span::styled(
                format!("{label:<10}"),
                Style::default().add_modifier(Modifier::BOLD),
            ),
            Span::raw(text),
        ]));
    };
    row(
        "mode",
        node.mode.map_or("not seen".into(), |(t, m)| {
            format!("{} ({})", m.name(), age(t))
        }),
    );
    let law = |l: Option<neurocan_shared::can::ControllerId>| l.map_or("-", |l| l.name());
    row(
        "law",
        format!(
            "ran {} · selected {} · file {}",
            law(scope.running_law()),
            law(node.status.map(|(_, s)| s.controller)),
            node.model(ModelRole::Controller)
                .map_or("not seen", |m| m.law.map_or("factory", |l| l.name()))
        ),
    );
    for role in ModelRole::ALL {
        let text = match node.model(role) {
            None => "not seen".into(),
            Some(m) => {
                let crc = m.active_crc.map_or("none".into(), |c| format!("{c:#010x}"));
                format!(
                    "{crc} slot {}{}",
                    m.active_slot,
                    if m.staged { " +staged" } else { "" }
                )
            }
        };
        row(&format!(" {}", role.name()), text);
    }
    match node.status {
        Some((_, s)) => row(
            "status",
            format!(
                "faults {} · overruns {} · envelope {} · watchdog trips {}",
                fault_names(s.faults),
                s.overruns,
                s.envelope_violations,
                s.watchdog_trips
            ),
        ),
        None => row("status", "not seen".into()),
    }
    match node.counters {
        Some((_, c)) => row(
            "counters",
            format!(
                "bad frames {} · unknown ids {} · non-finite {} · bus errors {}",
                c.bad_frames, c.unknown_ids, c.non_finite_inputs, c.bus_errors
            ),
        ),
        None => row("counters", "not seen".into()),
    }
    row("E2E", "rejects: not in the protocol yet".into());
    match node.heartbeat {
        Some((t, h)) => row(
            "heartbeat",
            format!("#{} · up {} s ({})", h.counter, h.uptime_s, age(t)),
        ),
        None => row("heartbeat", "not seen".into()),
    }
    let t = scope.tally();
    row(
        "answers",
        format!(
            "fallbacks {} · saturated {} · watchdog {}",
            t.fallbacks, t.saturated, t.watchdog_flags
        ),
    );
    let s = scope.summary();
    row(
        "loop",
        format!("{:.1} Hz · {} samples in the window", s.rate_hz, s.samples),
    );
    row(
        "latency",
        s.latency.map_or("no answers".into(), |l| {
            format!(
                "median {} µs · p99 {} µs · max {} µs",
                l.median, l.p99, l.max
            )
        }),
    );
    row(
        "deadline",
        format!(
            "{} ms: window {} late, {} unanswered · total {}",
            scope.config().deadline_us as f64 / 1e3,
            s.late,
            s.unanswered,
            t.deadline_misses()
        ),
    );
    row(
        "missed",
        format!(
            "seq skipped {} · resent {} · stale answers {}",
            t.seq_skipped, t.resent, t.stale_answers
        ),
    );
    let dropped = match &app.source {
        Source::Live { .. } => format!(
            "reader queue {} · kernel: not measured (SO_RXQ_OVFL not exposed)",
            t.dropped
        ),
        Source::Replay { .. } => "none (replay)".into(),
    };
    row("dropped", dropped);
    row(
        "frames",
        format!(
            "{} on the bus · {} of the node · {} refused · {} not NeuroCAN",
            t.frames, t.node_frames, t.undecodable, t.foreign
        ),
    );
    let seen: Vec<String> = scope
        .nodes_seen()
        .iter()
        .enumerate()
        .filter(|(_, n)| **n > 0)
        .map(|(k, _)| k.to_string())
        .collect();
    row(
        "nodes",
        if seen.is_empty() {
            "none seen".into()
        } else {
            seen.join(" ")
        },
    );
    out
}

/// The title line.
pub fn title(app: &App) -> String {
    let scope = app.shown();
    let source = match &app.source {
        Source::Live { interface } => format!("live {interface}"),
        Source::Replay { path, speed, .. } => {
            format!(
                "replay {path} ×{speed}{}",
                if app.ended { " (end)" } else { "" }
            )
        }
    };
    format!(
        "neurocan scope · {source} · {} · time base {} s{}",
        scope.config().node,
        app.span_us() / 1_000_000,
        if app.paused() { " · PAUSED" } else { "" }
    )
}

/// Draw `app`.
pub fn render(frame: &mut Frame<'_>, app: &App) {
    let scope = app.shown();
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints([
            Constraint::Length(1),
            Constraint::Min(8),
            Constraint::Length(2),
        ])
        .split(frame.area());
    frame.render_widget(
        Paragraph::new(title(app)).style(Style::default().add_modifier(Modifier::BOLD)),
        rows[0],
    );
    let columns = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([Constraint::Percentage(55), Constraint::Percentage(45)])
        .split(rows[1]);
    let newest = scope.newest_us();
    let from = newest.saturating_sub(app.span_us());
    let x = [
        seconds(scope, from),
        seconds(scope, newest).max(seconds(scope, from) + 1e-3),
    ];
    let charts = Layout::default()
        .direction(Direction::Vertical)
        .constraints([Constraint::Ratio(1, 4); 4])
        .split(columns[0]);
    let beta: Lines = vec![
        ("β", Color::Cyan, points(scope, from, |s| s.beta)),
        ("ref", Color::Yellow, points(scope, from, |s| s.reference)),
    ];
    chart(frame, charts[0], "β (rad) and reference", x, &beta);
    let alpha: Lines = vec![("α", Color::Green, points(scope, from, |s| s.alpha))];
    chart(frame, charts[1], "α (rad)", x, &alpha);
    let rate: Lines = vec![("α̇", Color::Magenta, points(scope, from, |s| s.alpha_rate))];
    chart(frame, charts[2], "α̇ (rad/s)", x, &rate);
    let mut input: Lines = vec![("u", Color::White, points(scope, from, Sample::input))];
    let title = match scope.config().limit {
        Some(l) => {
            input.push(("+lim", Color::Red, vec![(x[0], l), (x[1], l)]));
            input.push(("-lim", Color::Red, vec![(x[0], -l), (x[1], -l)]));
            format!("u, limit ±{}", number(l))
        }
        None => "u (limit unknown: --limit or --controller)".into(),
    };
    chart(frame, charts[3], &title, x, &input);
    frame.render_widget(
        Paragraph::new(info_lines(app)).block(Block::default().borders(Borders::ALL).title("node")),
        columns[1],
    );
    frame.render_widget(
        Paragraph::new(vec![Line::from(app.message.clone()), Line::from(Key::HELP)]),
        rows[2],
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scope::{Scope, ScopeConfig};
    use neurocan_shared::can::{
        ActuatorCommand, ActuatorFlags, ControllerId, Message, ModelInfo, NodeId, NodeMode,
        RawFrame, SensorState,
    };
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

    fn frame(message: Message) -> RawFrame {
        message.encode(NodeId::new(1).unwrap()).unwrap()
    }

    fn screen(app: &App) -> String {
        let mut terminal = Terminal::new(TestBackend::new(160, 48)).unwrap();
        terminal.draw(|f| render(f, app)).unwrap();
        let buffer = terminal.backend().buffer().clone();
        let mut text = String::new();
        for y in 0..buffer.area.height {
            for x in 0..buffer.area.width {
                text.push_str(buffer[(x, y)].symbol());
            }
            text.push('\n');
        }
        text
    }

    #[test]
    fn the_view_shows_the_law_the_crcs_the_traces_and_the_counts() {
        let config = ScopeConfig {
            limit: Some(2.5),
            ..ScopeConfig::new(NodeId::new(1).unwrap(), Some(30_000_000))
        };
        let mut app = App::new(
            Scope::new(config),
            Source::Live {
                interface: "vcan0".into(),
            },
            5,
            std::env::temp_dir(),
        );
        app.feed(
            0,
            &frame(Message::ModelInfo(ModelInfo {
                role: ModelRole::Controller,
                active_crc: Some(0x1234_ABCD),
                staged: false,
                active_slot: 0,
                law: Some(ControllerId::NctcArm),
            })),
        );
        for k in 0..200u64 {
            let t = 10_000 + k * 10_000;
            let beta = 0.2 * (k as f32 * 0.1).sin();
            app.feed(
                t,
                &frame(Message::Sensor(SensorState {
                    alpha: 0.0,
                    beta,
                    alpha_rate: 0.0,
                    beta_rate: 0.0,
                    seq: k as u8,
                })),
            );
            app.feed(
                t + 400,
                &frame(Message::Actuator(ActuatorCommand {
                    torque: -beta * 5.0,
                    seq: k as u8,
                    flags: ActuatorFlags::default(),
                    controller: ControllerId::NctcArm,
                    mode: NodeMode::Running,
                })),
            );
        }
        let text = screen(&app);
        for want in [
            "live vcan0",
            "node 1",
            "running",
            "ran nctc-arm",
            "file nctc-arm",
            "0x1234abcd",
            "median 400 µs",
            "100.0 Hz",
            "limit ±2.50",
            "kernel: not measured",
        ] {
            assert!(text.contains(want), "{want:?} not on the screen:\n{text}");
        }
        // The β chart has drawn points (braille cells).
        let braille = text
            .chars()
            .filter(|c| ('\u{2801}'..='\u{28FF}').contains(c))
            .count();
        assert!(braille > 100, "{braille} braille cells:\n{text}");
        app.key(Key::Pause);
        assert!(screen(&app).contains("PAUSED"));
    }
}
