//! The documented CSV format of a pendulum trajectory, both ways.
//!
//! Lines starting with `#` are comments. The first other line is the header; each header
//! cell is `name[unit]`, in any order, and columns with other names are ignored:
//!
//! ```text
//! time[s],u[N*m],alpha[rad],beta[rad],alpha_rate[rad/s],beta_rate[rad/s],alpha_accel[rad/s^2],beta_accel[rad/s^2]
//! ```
//!
//! `time`, `u`, `alpha` and `beta` are required; `u` is `[N*m]` (torque) or `[V]` (motor
//! voltage). Angles are radians with `beta = 0` upright (see `neurocan_shared::plant::furuta`).
//! Rates and accelerations may be missing: then [`read_csv`] derives them from the angles
//! with the default [`DerivativeFilter`] (and [`read_csv_with`] with the one given, which
//! can also replace logged rates). Time must be strictly increasing.
//!
//! Reading is the `csv` crate's: quoted fields, CRLF line ends and a UTF-8 byte-order mark
//! are accepted. Every error names the line (1-based, counting comments) and the column
//! (1-based, with its header name).

use std::fmt::Write as _;
use std::io::{BufRead, Write};

use thiserror::Error;

use super::derivative::{central_difference, DerivativeFilter};
use super::{InputUnit, Trajectory};

/// Why a CSV cannot be read. Line and column numbers are 1-based.
#[derive(Debug, Error, PartialEq)]
pub enum CsvError {
    /// No header line.
    #[error("no header line (expected {})", HEADER)]
    NoHeader,
    /// A required column is absent.
    #[error("line {line}: header has no `{name}` column (expected {})", HEADER)]
    MissingColumn {
        /// The header's line.
        line: usize,
        /// The missing column.
        name: &'static str,
    },
    /// A header cell is not `name[unit]`, or has the wrong unit.
    #[error("line {line} column {column}: `{cell}` has unit [{found}], expected [{expected}]")]
    WrongUnit {
        /// The header's line.
        line: usize,
        /// Column number.
        column: usize,
        /// The cell.
        cell: String,
        /// Unit found.
        found: String,
        /// Unit(s) accepted.
        expected: &'static str,
    },
    /// A column appears twice.
    #[error("line {line} column {column}: `{name}` appears twice")]
    DuplicateColumn {
        /// The header's line.
        line: usize,
        /// Column number of the second one.
        column: usize,
        /// Its name.
        name: String,
    },
    /// A data row has the wrong number of cells.
    #[error("line {line}: {found} cells, the header has {expected}")]
    RowLength {
        /// Line number.
        line: usize,
        /// Header cells.
        expected: usize,
        /// Cells found.
        found: usize,
    },
    /// A cell is not a number.
    #[error("line {line} column {column} ({name}): `{text}` is not a number")]
    BadNumber {
        /// Line number.
        line: usize,
        /// Column number.
        column: usize,
        /// Column name.
        name: String,
        /// The cell.
        text: String,
    },
    /// A cell is NaN or infinite.
    #[error("line {line} column {column} ({name}): value is not finite")]
    NonFinite {
        /// Line number.
        line: usize,
        /// Column number.
        column: usize,
        /// Column name.
        name: String,
    },
    /// Time does not increase.
    #[error("line {line} column {column} (time): {found} s does not follow {previous} s (time must increase)")]
    NonMonotonicTime {
        /// Line number.
        line: usize,
        /// Column number of `time`.
        column: usize,
        /// Previous time.
        previous: f64,
        /// This time.
        found: f64,
    },
    /// Too few rows to differentiate.
    #[error("{found} data rows; at least 3 are needed")]
    TooShort {
        /// Rows found.
        found: usize,
    },
    /// More rows than [`MAX_ROWS`].
    #[error("line {line}: more than {limit} data rows")]
    TooLong {
        /// Line number.
        line: usize,
        /// The limit.
        limit: usize,
    },
    /// Reading failed.
    #[error("line {line}: {message}")]
    Io {
        /// Line number.
        line: usize,
        /// The I/O error.
        message: String,
    },
}

/// The documented header, as written by [`write_csv`] for a torque input.
pub const HEADER: &str = "time[s],u[N*m],alpha[rad],beta[rad],alpha_rate[rad/s],beta_rate[rad/s],alpha_accel[rad/s^2],beta_accel[rad/s^2]";

const COLUMNS: [(&str, &str); 8] = [
    ("time", "s"),
    ("u", "N*m or V"),
    ("alpha", "rad"),
    ("beta", "rad"),
    ("alpha_rate", "rad/s"),
    ("beta_rate", "rad/s"),
    ("alpha_accel", "rad/s^2"),
    ("beta_accel", "rad/s^2"),
];

/// Write a trajectory in the documented format.
pub fn write_csv(t: &Trajectory, out: impl Write) -> std::io::Result<()> {
    write_csv_columns(t, out, false)
}

/// Write a trajectory in the documented format; with `angles_only`, only time, input and
/// the angles (what a rig's encoder log holds; a reader derives the rates).
pub fn write_csv_columns(
    t: &Trajectory,
    mut out: impl Write,
    angles_only: bool,
) -> std::io::Result<()> {
    writeln!(
        out,
        "# NeuroCAN pendulum trajectory: angles in rad with beta = 0 upright, input held from each sample to the next"
    )?;
    let header = HEADER.replace("N*m", t.input_unit.header_unit());
    let columns = if angles_only { 4 } else { 8 };
    let header: Vec<&str> = header.split(',').take(columns).collect();
    writeln!(out, "{}", header.join(","))?;
    let mut line = String::new();
    for k in 0..t.len() {
        line.clear();
        let cells = [
            t.time[k],
            t.input[k],
            t.q[k][0],
            t.q[k][1],
            t.qd[k][0],
            t.qd[k][1],
            t.qdd[k][0],
            t.qdd[k][1],
        ];
        for (i, v) in cells.iter().take(columns).enumerate() {
            if i > 0 {
                line.push(',');
            }
            // `{}` prints the shortest text that reads back to the same f64.
            let _ = write!(line, "{v}");
        }
        writeln!(out, "{line}")?;
    }
    Ok(())
}

/// The parsed numeric columns of a CSV in the documented format.
struct Table {
    index: [Option<usize>; 8],
    unit: InputUnit,
    rows: Vec<[Option<f64>; 8]>,
}

/// Whether to derive rates and accelerations when reading.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Derive {
    /// Only where the file has no such column.
    Missing,
    /// Always, from the angles, ignoring logged rates and accelerations (a rig that logs
    /// rates from its own differentiator).
    Always,
}

/// A parsed header: the column names, the column of each known quantity, the input's unit.
type Header = (Vec<String>, [Option<usize>; 8], InputUnit);

fn parse_header(
    cells: &csv::StringRecord,
    line_no: usize,
    required: usize,
) -> Result<Header, CsvError> {
    let mut index = [None::<usize>; 8];
    let mut unit = InputUnit::Torque;
    let mut names = Vec::with_capacity(cells.len());
    for (c, cell) in cells.iter().enumerate() {
        let cell = cell.trim_start_matches('\u{feff}').trim();
        let (name, cell_unit) = match cell.split_once('[') {
            Some((n, rest)) => (n.trim(), rest.trim_end_matches(']').trim()),
            None => (cell, ""),
        };
        if let Some(slot) = COLUMNS.iter().position(|(n, _)| *n == name) {
            let expected = COLUMNS[slot].1;
            let ok = if slot == 1 {
                match cell_unit {
                    "N*m" | "N.m" => {
                        unit = InputUnit::Torque;
                        true
                    }
                    "V" => {
                        unit = InputUnit::Voltage;
                        true
                    }
                    _ => false,
                }
            } else {
                cell_unit == expected
            };
            if !ok {
                return Err(CsvError::WrongUnit {
                    line: line_no,
                    column: c + 1,
                    cell: cell.to_owned(),
                    found: cell_unit.to_owned(),
                    expected,
                });
            }
            if index[slot].is_some() {
                return Err(CsvError::DuplicateColumn {
                    line: line_no,
                    column: c + 1,
                    name: name.to_owned(),
                });
            }
            index[slot] = Some(c);
        }
        names.push(name.to_owned());
    }
    for slot in 0..required {
        if index[slot].is_none() {
            return Err(CsvError::MissingColumn {
                line: line_no,
                name: COLUMNS[slot].0,
            });
        }
    }
    Ok((names, index, unit))
}

/// A reader that passes lines through, except that a blank line, or one whose first
/// non-blank character is `#`, becomes `""` (one empty cell: a record the csv crate counts).
struct CommentsBlanked<R> {
    inner: R,
    line: Vec<u8>,
    at: usize,
}

impl<R: BufRead> CommentsBlanked<R> {
    fn new(inner: R) -> Self {
        Self {
            inner,
            line: Vec::new(),
            at: 0,
        }
    }
}

impl<R: BufRead> std::io::Read for CommentsBlanked<R> {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        if self.at == self.line.len() {
            self.line.clear();
            self.at = 0;
            if self.inner.read_until(b'\n', &mut self.line)? == 0 {
                return Ok(0);
            }
            let text = self
                .line
                .strip_prefix("\u{feff}".as_bytes())
                .unwrap_or(&self.line);
            let text = text.trim_ascii();
            if text.is_empty() || text.starts_with(b"#") {
                self.line.clear();
                self.line.extend_from_slice(b"\"\"\n");
            }
        }
        let n = out.len().min(self.line.len() - self.at);
        out[..n].copy_from_slice(&self.line[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

/// Rows at most in one file (ten hours at 100 Hz): a bound before memory grows.
pub const MAX_ROWS: usize = 3_600_000;

fn read_table(input: impl BufRead, required: usize) -> Result<Table, CsvError> {
    // The csv crate counts a line only when it yields a record, so comment and blank lines
    // would not count in its positions; [`CommentsBlanked`] turns each into one empty
    // quoted cell (a record, skipped below) so every error's line is the line a user sees.
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(CommentsBlanked::new(input));
    let mut header: Option<(Vec<String>, [Option<usize>; 8], InputUnit)> = None;
    let mut rows: Vec<[Option<f64>; 8]> = Vec::new();
    let mut previous_time: Option<f64> = None;
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line() as usize);
                return Err(CsvError::Io {
                    line,
                    message: e.to_string(),
                });
            }
        }
        let line_no = record.position().map_or(0, |p| p.line() as usize);
        if record.iter().all(str::is_empty) {
            continue;
        }
        let Some((names, index, _)) = &header else {
            header = Some(parse_header(&record, line_no, required)?);
            continue;
        };
        if record.len() != names.len() {
            return Err(CsvError::RowLength {
                line: line_no,
                expected: names.len(),
                found: record.len(),
            });
        }
        if rows.len() >= MAX_ROWS {
            return Err(CsvError::TooLong {
                line: line_no,
                limit: MAX_ROWS,
            });
        }
        let mut row = [None; 8];
        for (slot, col) in index.iter().enumerate() {
            let Some(c) = *col else { continue };
            let text = record.get(c).unwrap_or_default();
            let value: f64 = text.parse().map_err(|_| CsvError::BadNumber {
                line: line_no,
                column: c + 1,
                name: names[c].clone(),
                text: text.to_owned(),
            })?;
            if !value.is_finite() {
                return Err(CsvError::NonFinite {
                    line: line_no,
                    column: c + 1,
                    name: names[c].clone(),
                });
            }
            row[slot] = Some(value);
        }
        let time = row[0].unwrap_or_default();
        if let Some(prev) = previous_time {
            if time <= prev {
                return Err(CsvError::NonMonotonicTime {
                    line: line_no,
                    column: index[0].map_or(1, |c| c + 1),
                    previous: prev,
                    found: time,
                });
            }
        }
        previous_time = Some(time);
        rows.push(row);
    }
    let Some((_, index, unit)) = header else {
        return Err(CsvError::NoHeader);
    };
    if rows.len() < 3 {
        return Err(CsvError::TooShort { found: rows.len() });
    }
    Ok(Table { index, unit, rows })
}

/// Read a trajectory in the documented format (see the module doc), deriving missing rates
/// and accelerations with the default filter.
pub fn read_csv(input: impl BufRead) -> Result<Trajectory, CsvError> {
    read_csv_with(input, DerivativeFilter::default(), Derive::Missing)
}

/// Read a trajectory, deriving rates and accelerations with `filter` where `derive` says.
pub fn read_csv_with(
    input: impl BufRead,
    filter: DerivativeFilter,
    derive: Derive,
) -> Result<Trajectory, CsvError> {
    let Table { index, unit, rows } = read_table(input, 4)?;
    let column = |slot: usize| -> Option<Vec<f64>> {
        if derive == Derive::Always && slot >= 4 {
            return None;
        }
        index[slot].map(|_| rows.iter().map(|r| r[slot].unwrap_or_default()).collect())
    };
    let time = column(0).unwrap_or_default();
    let input = column(1).unwrap_or_default();
    let alpha = column(2).unwrap_or_default();
    let beta = column(3).unwrap_or_default();
    let derived = |values: &[f64]| {
        filter
            .apply(&time, values)
            .unwrap_or_else(|| (central_difference(&time, values), vec![0.0; values.len()]))
    };
    let (alpha_d, alpha_dd) = derived(&alpha);
    let (beta_d, beta_dd) = derived(&beta);
    let alpha_rate = column(4).unwrap_or(alpha_d);
    let beta_rate = column(5).unwrap_or(beta_d);
    let derived = column(6).is_none() || column(7).is_none();
    let alpha_accel = column(6).unwrap_or(alpha_dd);
    let beta_accel = column(7).unwrap_or(beta_dd);
    Ok(Trajectory::from_channels(
        time,
        input,
        unit,
        [&alpha, &beta],
        [&alpha_rate, &beta_rate],
        [&alpha_accel, &beta_accel],
        derived,
    ))
}

/// Read an input log: the `time[s]` and `u[N*m]` (or `u[V]`) columns of the documented
/// format, other columns ignored. Returns `(time, u, unit)`.
pub fn read_input_csv(input: impl BufRead) -> Result<(Vec<f64>, Vec<f64>, InputUnit), CsvError> {
    let Table { unit, rows, .. } = read_table(input, 2)?;
    let time = rows.iter().map(|r| r[0].unwrap_or_default()).collect();
    let u = rows.iter().map(|r| r[1].unwrap_or_default()).collect();
    Ok((time, u, unit))
}

/// Sample a logged input at `n` instants `k·dt` with zero-order hold (before the first
/// logged time the first value holds).
pub fn hold_input(time: &[f64], u: &[f64], n: usize, dt: f64) -> Vec<f64> {
    let mut j = 0;
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            while j + 1 < time.len() && time[j + 1] <= t + 1e-12 {
                j += 1;
            }
            u.get(j).copied().unwrap_or_default()
        })
        .collect()
}
