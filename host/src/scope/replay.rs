//! A recorded log as a frame source: `neurocan scope --log` and `neurocan plot`.
//!
//! [`load`] reads a `candump -L` log (what `neurocan record` and `candump -L` write) with the
//! project's one parser, [`crate::can::log::parse`], into `(receive time µs, frame)` pairs.
//! [`Player`] hands them out at the log's own pace times a speed: sans-IO, it is told how much
//! wall time has passed and returns the frames that are due, so pausing is not telling it.

use std::path::{Path, PathBuf};
use std::time::Duration;

use neurocan_shared::can::RawFrame;

use crate::can::log;

/// Why a log cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file cannot be read, or a line is not in the `candump -L` format.
    #[error(transparent)]
    File(#[from] log::LogFileError),
    /// The log holds no frame.
    #[error("{path}: the log holds no frame")]
    Empty {
        /// The file.
        path: PathBuf,
    },
}

/// A log's frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// `(receive time µs, frame)`, in the log's order.
    pub frames: Vec<(u64, RawFrame)>,
    /// The interface the first line names (`vcan0`).
    pub interface: String,
}

/// A candump time stamp (s, microsecond digits) in µs.
fn micros(seconds: f64) -> u64 {
    // The parser accepts finite, non-negative stamps only; `as` saturates in any case.
    (seconds * 1e6).round() as u64
}

/// Read the log at `path`.
pub fn load(path: &Path) -> Result<Recording, ReplayError> {
    let lines = log::read(path)?;
    let interface =
        lines
            .first()
            .map(|l| l.interface.clone())
            .ok_or_else(|| ReplayError::Empty {
                path: path.to_owned(),
            })?;
    // The parser admits 11-bit ids and at most 8 bytes: every line is a frame.
    let frames = lines
        .iter()
        .filter_map(|l| Some((micros(l.time), l.frame()?)))
        .collect();
    Ok(Recording { frames, interface })
}

/// How fast a log is replayed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Speed {
    /// This many log seconds per wall second (1 is real time).
    Times(f64),
    /// Everything at once.
    Max,
}

impl std::str::FromStr for Speed {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "max" {
            return Ok(Self::Max);
        }
        match s.parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(Self::Times(x)),
            _ => Err(format!(
                "{s:?}: a speed is a positive number (1 = real time) or \"max\""
            )),
        }
    }
}

/// Hands out a recording's frames at its pace (see the module doc).
#[derive(Clone, Debug)]
pub struct Player {
    frames: Vec<(u64, RawFrame)>,
    next: usize,
    /// Log time played so far, from the first frame (µs).
    played_us: f64,
    speed: Speed,
}

impl Player {
    /// A player at the start of `frames`.
    pub fn new(frames: Vec<(u64, RawFrame)>, speed: Speed) -> Self {
        Self {
            frames,
            next: 0,
            played_us: 0.0,
            speed,
        }
    }

    /// `wall` has passed: the frames now due, in order.
    pub fn advance(&mut self, wall: Duration) -> &[(u64, RawFrame)] {
        let start = self.next;
        let first = self.frames.first().map_or(0, |f| f.0);
        let end = match self.speed {
            Speed::Max => self.frames.len(),
            Speed::Times(x) => {
                self.played_us += wall.as_secs_f64() * 1e6 * x;
                let due = self.played_us;
                start
                    + self
                        .frames
                        .get(start..)
                        .unwrap_or(&[])
                        .iter()
                        .take_while(|(t, _)| t.saturating_sub(first) as f64 <= due)
                        .count()
            }
        };
        self.next = end;
        self.frames.get(start..end).unwrap_or(&[])
    }

    /// Whether every frame has been handed out.
    pub fn finished(&self) -> bool {
        self.next >= self.frames.len()
    }

    /// Frames handed out and in all.
    pub fn progress(&self) -> (usize, usize) {
        (self.next, self.frames.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::{Frame, StandardId};

    fn frame(id: u16) -> RawFrame {
        RawFrame::new(StandardId::new(id).unwrap(), &[id as u8]).unwrap()
    }

    #[test]
    fn a_log_reads_back_to_its_frames_and_times() {
        let dir = std::env::temp_dir().join(format!("neurocan-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.log");
        let frames = vec![
            (1_700_000_000_123_456, frame(0x21)),
            (1_700_000_000_133_457, frame(0x31)),
        ];
        super::super::figures::write_log(&path, &frames, "vcan0").unwrap();
        let r = load(&path).unwrap();
        assert_eq!(r.frames, frames);
        assert_eq!(r.interface, "vcan0");
        std::fs::write(&path, "").unwrap();
        assert!(matches!(load(&path), Err(ReplayError::Empty { .. })));
        std::fs::write(&path, "(1.0) vcan0 021#0\n").unwrap();
        let e = load(&path).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("bad data length"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_player_keeps_the_logs_pace_times_the_speed() {
        // Frames at 0, 10, 20, 30 ms of log time.
        let frames: Vec<_> = (0..4u64)
            .map(|k| (5_000_000 + k * 10_000, frame(0x21)))
            .collect();
        let mut p = Player::new(frames.clone(), Speed::Times(2.0));
        // At twice the speed 5 ms of wall time is 10 ms of log: frames 0 and 10 ms.
        assert_eq!(p.advance(Duration::from_millis(5)).len(), 2);
        assert_eq!(p.advance(Duration::ZERO).len(), 0);
        assert_eq!(p.advance(Duration::from_millis(4)).len(), 0);
        assert_eq!(p.advance(Duration::from_millis(1)).len(), 1);
        assert!(!p.finished());
        assert_eq!(p.advance(Duration::from_secs(1)).len(), 1);
        assert!(p.finished());
        assert_eq!(p.progress(), (4, 4));
        let mut max = Player::new(frames, Speed::Max);
        assert_eq!(max.advance(Duration::ZERO).len(), 4);
        assert_eq!("max".parse::<Speed>(), Ok(Speed::Max));
        assert_eq!("0.5".parse::<Speed>(), Ok(Speed::Times(0.5)));
        for bad in ["0", "-1", "inf", "NaN", "fast"] {
            assert!(bad.parse::<Speed>().is_err(), "{bad}");
        }
    }
}
