//! The scope's keys and what they do, without a terminal: pause, zoom the time base, switch
//! node, snapshot, quit.
//!
//! [`App`] owns the [`Scope`] every frame goes to. Pausing freezes a copy for the view (and
//! the snapshot) while the scope underneath goes on counting, so the counters and the frames
//! the source could not keep up with stay right across a pause; a replay's clock stops
//! instead ([`App::paused`] tells the replay loop not to advance). Zoom steps through
//! [`SPANS_S`] up to the window the scope keeps. Switching node re-reads the window's frames
//! for the new node ([`Scope::switch_node`]). A snapshot writes what is on screen (the frozen
//! copy when paused) through [`figures::snapshot`].

use std::path::PathBuf;

use neurocan_shared::can::{NodeId, RawFrame};

use super::figures;
use super::model::Scope;

/// The time bases the zoom steps through (s).
pub const SPANS_S: [u64; 8] = [1, 2, 5, 10, 20, 30, 60, 120];

/// What a key asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Key {
    /// Pause or resume.
    Pause,
    /// A shorter time base.
    ZoomIn,
    /// A longer time base.
    ZoomOut,
    /// The next node id (wrapping 15 → 0).
    NextNode,
    /// The previous node id.
    PrevNode,
    /// Save a snapshot.
    Snapshot,
    /// Leave.
    Quit,
}

impl Key {
    /// The key for a typed character, if any: `p` or space pause, `+`/`-` zoom, `n`/`N`
    /// node, `s` snapshot, `q` quit.
    pub fn of_char(c: char) -> Option<Self> {
        Some(match c {
            'p' | ' ' => Self::Pause,
            '+' | '=' | 'i' => Self::ZoomIn,
            '-' | 'o' => Self::ZoomOut,
            'n' | ']' => Self::NextNode,
            'N' | '[' => Self::PrevNode,
            's' => Self::Snapshot,
            'q' => Self::Quit,
            _ => return None,
        })
    }

    /// The help line of the view.
    pub const HELP: &'static str =
        "p pause · +/- time base · n/N node · s snapshot (PNG + candump log) · q quit";
}

/// Where the frames come from, for the title and the snapshot's log.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// A SocketCAN interface.
    Live {
        /// Its name.
        interface: String,
    },
    /// A log replayed.
    Replay {
        /// The file, as given.
        path: String,
        /// The interface its lines name.
        interface: String,
        /// The speed, as given.
        speed: String,
    },
}

impl Source {
    /// The interface the frames were on.
    pub fn interface(&self) -> &str {
        match self {
            Self::Live { interface } | Self::Replay { interface, .. } => interface,
        }
    }
}

/// The scope and the view's settings.
#[derive(Clone, Debug)]
pub struct App {
    scope: Scope,
    frozen: Option<Scope>,
    span_index: usize,
    /// Where snapshots go.
    pub snapshot_dir: PathBuf,
    /// The source.
    pub source: Source,
    /// The last thing a key did, for the status line.
    pub message: String,
    /// Whether a key asked to leave.
    pub quit: bool,
    /// Whether the source has no more frames (a replay at its end).
    pub ended: bool,
}

impl App {
    /// An app around `scope`, showing `span_s` seconds (rounded to the nearest of
    /// [`SPANS_S`]).
    pub fn new(scope: Scope, source: Source, span_s: u64, snapshot_dir: PathBuf) -> Self {
        let span_index = SPANS_S
            .iter()
            .enumerate()
            .min_by_key(|(_, s)| s.abs_diff(span_s))
            .map_or(0, |(k, _)| k);
        Self {
            scope,
            frozen: None,
            span_index,
            snapshot_dir,
            source,
            message: String::new(),
            quit: false,
            ended: false,
        }
    }

    /// Feed one frame to the scope (also while paused).
    pub fn feed(&mut self, time_us: u64, frame: &RawFrame) {
        self.scope.feed(time_us, frame);
    }

    /// The source could not keep up with `count` frames.
    pub fn note_dropped(&mut self, count: u64) {
        self.scope.note_dropped(count);
    }

    /// Whether the view is frozen.
    pub fn paused(&self) -> bool {
        self.frozen.is_some()
    }

    /// The scope the view shows: the frozen copy when paused.
    pub fn shown(&self) -> &Scope {
        self.frozen.as_ref().unwrap_or(&self.scope)
    }

    /// The scope that is fed.
    pub fn live(&self) -> &Scope {
        &self.scope
    }

    /// The time base shown (µs).
    pub fn span_us(&self) -> u64 {
        SPANS_S.get(self.span_index).copied().unwrap_or(10) * 1_000_000
    }

    /// Act on a key.
    pub fn key(&mut self, key: Key) {
        match key {
            Key::Pause => {
                if self.frozen.take().is_some() {
                    self.message = "resumed".into();
                } else {
                    self.frozen = Some(self.scope.clone());
                    self.message = "paused".into();
                }
            }
            Key::ZoomIn => {
                self.span_index = self.span_index.saturating_sub(1);
                self.message = format!("time base {} s", self.span_us() / 1_000_000);
            }
            Key::ZoomOut => {
                let window = self.scope.config().window_us.unwrap_or(u64::MAX);
                let next = (self.span_index + 1).min(SPANS_S.len() - 1);
                if SPANS_S[next] * 1_000_000 <= window {
                    self.span_index = next;
                }
                self.message = format!("time base {} s", self.span_us() / 1_000_000);
            }
            Key::NextNode | Key::PrevNode => {
                let now = self.scope.config().node.get();
                let step = if key == Key::NextNode { 1 } else { NodeId::MAX };
                let next = NodeId::new((now + step) % (NodeId::MAX + 1))
                    .unwrap_or(self.scope.config().node);
                self.scope = self.scope.switch_node(next);
                if let Some(frozen) = &mut self.frozen {
                    *frozen = frozen.switch_node(next);
                }
                self.message = format!("watching {next}");
            }
            Key::Snapshot => {
                let shown = self.shown();
                self.message = match figures::snapshot(
                    shown,
                    Some(self.span_us()),
                    &self.snapshot_dir,
                    self.source.interface(),
                ) {
                    Ok((png, log)) => format!("saved {} and {}", png.display(), log.display()),
                    Err(e) => format!("snapshot failed: {e}"),
                };
            }
            Key::Quit => self.quit = true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scope::ScopeConfig;
    use neurocan_shared::can::{Message, SensorState};

    fn sensor(node: u8, seq: u8) -> RawFrame {
        Message::Sensor(SensorState {
            beta: 0.1,
            seq,
            ..SensorState::default()
        })
        .encode(NodeId::new(node).unwrap())
        .unwrap()
    }

    fn app(dir: PathBuf) -> App {
        let config = ScopeConfig::new(NodeId::new(1).unwrap(), Some(30_000_000));
        App::new(
            Scope::new(config),
            Source::Live {
                interface: "vcan0".into(),
            },
            10,
            dir,
        )
    }

    #[test]
    fn pause_freezes_the_view_but_not_the_counting() {
        let mut a = app(std::env::temp_dir());
        a.feed(0, &sensor(1, 0));
        a.key(Key::Pause);
        assert!(a.paused());
        a.feed(10_000, &sensor(1, 1));
        a.note_dropped(2);
        assert_eq!(a.shown().samples().len(), 1);
        assert_eq!(a.live().samples().len(), 2);
        assert_eq!(a.live().tally().dropped, 2);
        a.key(Key::Pause);
        assert!(!a.paused());
        assert_eq!(a.shown().samples().len(), 2);
    }

    #[test]
    fn zoom_steps_through_the_spans_within_the_window() {
        let mut a = app(std::env::temp_dir());
        assert_eq!(a.span_us(), 10_000_000);
        for _ in 0..10 {
            a.key(Key::ZoomOut);
        }
        // The window is 30 s: no longer time base.
        assert_eq!(a.span_us(), 30_000_000);
        for _ in 0..10 {
            a.key(Key::ZoomIn);
        }
        assert_eq!(a.span_us(), 1_000_000);
    }

    #[test]
    fn switching_node_wraps_and_rereads_the_window() {
        let mut a = app(std::env::temp_dir());
        a.feed(0, &sensor(0, 0));
        a.feed(1, &sensor(1, 0));
        a.feed(2, &sensor(0, 1));
        a.key(Key::PrevNode);
        assert_eq!(a.shown().config().node.get(), 0);
        assert_eq!(a.shown().samples().len(), 2);
        a.key(Key::PrevNode);
        assert_eq!(a.shown().config().node.get(), 15);
        assert!(a.shown().samples().is_empty());
        a.key(Key::NextNode);
        a.key(Key::NextNode);
        assert_eq!(a.shown().config().node.get(), 1);
        assert_eq!(a.shown().samples().len(), 1);
    }

    #[test]
    fn a_snapshot_writes_the_shown_window_as_png_and_log() {
        let dir = std::env::temp_dir().join(format!("neurocan-snap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut a = app(dir.clone());
        for k in 0..50u8 {
            a.feed(1_000_000 + u64::from(k) * 10_000, &sensor(1, k));
        }
        a.key(Key::Pause);
        a.feed(2_000_000, &sensor(1, 50));
        a.key(Key::Snapshot);
        assert!(a.message.starts_with("saved"), "{}", a.message);
        let png = dir.join("scope-node1-1.490000.png");
        let log = dir.join("scope-node1-1.490000.log");
        let image = image::open(&png).unwrap();
        assert!(image.width() > 0);
        // The frozen window's 50 frames, not the one fed after the pause.
        let back = crate::scope::replay::load(&log).unwrap();
        assert_eq!(back.frames.len(), 50);
        assert_eq!(
            back.frames,
            a.shown().frames().iter().copied().collect::<Vec<_>>()
        );
        // A folder that does not exist: the error is shown, nothing panics.
        a.snapshot_dir = dir.join("missing");
        a.key(Key::Snapshot);
        assert!(a.message.starts_with("snapshot failed"), "{}", a.message);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn keys_map_from_characters() {
        assert_eq!(Key::of_char('p'), Some(Key::Pause));
        assert_eq!(Key::of_char('s'), Some(Key::Snapshot));
        assert_eq!(Key::of_char('x'), None);
    }
}
