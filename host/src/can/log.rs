//! The `candump -L` log format: `(seconds.micros) interface ID#DATA`, one frame per line,
//! the format `canplayer` and `cantools` read. Parsing names the line it refuses.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use embedded_can::{Frame, Id};
use neurocan_shared::can::RawFrame;

/// One logged frame (standard ids only: NeuroCAN sends no other).
#[derive(Clone, Debug, PartialEq)]
pub struct LogLine {
    /// Time stamp (s).
    pub time: f64,
    /// Interface name.
    pub interface: String,
    /// 11-bit identifier.
    pub id: u16,
    /// Data bytes.
    pub data: Vec<u8>,
}

/// Why a log line cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("log line {line}: {reason}: {text:?}")]
pub struct LogError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub reason: &'static str,
    /// The line.
    pub text: String,
}

/// Why a log file cannot be read: the error every reader of a log file returns first.
#[derive(Debug, thiserror::Error)]
pub enum LogFileError {
    /// The file cannot be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line is not in the `candump -L` format.
    #[error("{path}: {source}")]
    Format {
        /// The file.
        path: PathBuf,
        /// The line and what is wrong.
        source: LogError,
    },
}

/// Read and parse the log file at `path` ([`parse`]).
pub fn read(path: &Path) -> Result<Vec<LogLine>, LogFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| LogFileError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(&text).map_err(|source| LogFileError::Format {
        path: path.to_owned(),
        source,
    })
}

/// Format one frame as a `candump -L` line (no newline).
pub fn format_line(time: Duration, interface: &str, frame: &RawFrame) -> String {
    let id = match frame.id() {
        Id::Standard(id) => format!("{:03X}", id.as_raw()),
        Id::Extended(id) => format!("{:08X}", id.as_raw()),
    };
    let mut data = String::new();
    for b in frame.data() {
        let _ = write!(data, "{b:02X}");
    }
    format!(
        "({}.{:06}) {interface} {id}#{data}",
        time.as_secs(),
        time.subsec_micros()
    )
}

/// Parse a whole log. Blank lines are skipped.
pub fn parse(text: &str) -> Result<Vec<LogLine>, LogError> {
    let mut out = Vec::new();
    for (index, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        let err = |reason| LogError {
            line: index + 1,
            reason,
            text: raw.to_owned(),
        };
        let mut parts = line.split_whitespace();
        let stamp = parts.next().ok_or_else(|| err("missing time stamp"))?;
        let time = stamp
            .strip_prefix('(')
            .and_then(|s| s.strip_suffix(')'))
            .and_then(|s| s.parse::<f64>().ok())
            .filter(|t| t.is_finite() && *t >= 0.0)
            .ok_or_else(|| err("bad time stamp"))?;
        let interface = parts.next().ok_or_else(|| err("missing interface"))?;
        let frame = parts.next().ok_or_else(|| err("missing frame"))?;
        let (id, data) = frame
            .split_once('#')
            .ok_or_else(|| err("frame without '#'"))?;
        if id.len() != 3 || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(err("not an 11-bit identifier"));
        }
        let id = u16::from_str_radix(id, 16).map_err(|_| err("bad identifier"))?;
        if id > 0x7FF {
            return Err(err("identifier above 0x7FF"));
        }
        // Bytes, not characters: a non-ASCII character is a bad data byte, never a slice
        // through the middle of a character.
        if !data.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(err("bad data byte"));
        }
        if data.len() % 2 != 0 || data.len() > 16 {
            return Err(err("bad data length"));
        }
        let data = data
            .as_bytes()
            .chunks_exact(2)
            .map(|pair| (hex_digit(pair[0]) << 4) | hex_digit(pair[1]))
            .collect::<Vec<u8>>();
        out.push(LogLine {
            time,
            interface: interface.to_owned(),
            id,
            data,
        });
    }
    Ok(out)
}

/// The value of an ASCII hex digit (the caller checked it is one).
fn hex_digit(b: u8) -> u8 {
    match b {
        b'0'..=b'9' => b - b'0',
        b'a'..=b'f' => b - b'a' + 10,
        b'A'..=b'F' => b - b'A' + 10,
        _ => 0,
    }
}

impl LogLine {
    /// The frame this line logs.
    pub fn frame(&self) -> Option<RawFrame> {
        RawFrame::new(embedded_can::StandardId::new(self.id)?, &self.data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_round_trip_and_errors_name_the_line() {
        let frame = RawFrame::new(
            embedded_can::StandardId::new(0x021).unwrap(),
            &[0xFA, 0, 0x0C],
        )
        .unwrap();
        let line = format_line(Duration::from_micros(1_700_000_123_456), "vcan0", &frame);
        assert_eq!(line, "(1700000.123456) vcan0 021#FA000C");
        let parsed = parse(&format!("{line}\n\n(1.000001) vcan0 7FF#\n")).unwrap();
        assert_eq!(parsed.len(), 2);
        assert_eq!(parsed[0].frame(), Some(frame));
        assert_eq!(parsed[1].data, Vec::<u8>::new());
        let err = parse("(1.0) vcan0 021#FA\n(2.0) vcan0 021#F").unwrap_err();
        assert_eq!((err.line, err.reason), (2, "bad data length"));
        assert_eq!(
            parse("(x) vcan0 021#").unwrap_err().reason,
            "bad time stamp"
        );
        assert_eq!(
            parse("(1.0) vcan0 12345678#00").unwrap_err().reason,
            "not an 11-bit identifier"
        );
    }

    #[test]
    fn non_ascii_data_and_odd_values_are_errors_not_panics() {
        for (line, reason) in [
            ("(1.0) vcan0 021#a\u{e9}b", "bad data byte"),
            ("(1.0) vcan0 021#\u{e9}", "bad data byte"),
            ("(1.0) vcan0 0\u{e9}#00", "not an 11-bit identifier"),
            ("(1.0) vcan0 +21#00", "not an 11-bit identifier"),
            ("(1.0) vcan0 FFF#00", "identifier above 0x7FF"),
            ("(inf) vcan0 021#00", "bad time stamp"),
            ("(NaN) vcan0 021#00", "bad time stamp"),
        ] {
            assert_eq!(parse(line).unwrap_err().reason, reason, "{line}");
        }
        assert_eq!(parse("(0.5) vcan0 7fF#aB").unwrap()[0].data, [0xAB]);
    }
}
