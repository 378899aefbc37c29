//! A `candump -L` log of the CAN loop (what `neurocan record` and `candump -L` write) as a
//! pendulum trajectory, decoded through the DBC (`shared/neurocan.dbc`), not the firmware's
//! codecs, so a log from any tool that follows the DBC reads the same.
//!
//! Each sensor frame of `node` (`SensorState`: α, β wrapped to (−π, π]) with the actuator
//! frame that answers it (`ActuatorCommand` with the same `Seq`: the input applied over the
//! following period) is one sample. A resent sensor frame (the same `Seq` again) and stale
//! answers are skipped; a sensor frame without an answer ends the record. Both angles are
//! unwrapped (a jump of more than π between samples is a crossing of ±π), and the rates and
//! accelerations are derived from the angles by the given [`DerivativeFilter`]: the rates
//! the frame carries are a rig's own estimate, and a rig measures angles only.
//!
//! Sample times are the log's time stamps, or `k · period` when a period is given: a
//! lockstep run (`neurocan plant` without `--realtime`) advances the plant one period per
//! answer, whatever the wall clock says.

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{DerivativeFilter, InputUnit, Trajectory};
use crate::can::dbc::{Database, DbcMessage};
use crate::can::log;

/// Why a log cannot be read as a trajectory.
#[derive(Debug, Error)]
pub enum CandumpError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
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
        source: log::LogError,
    },
    /// The DBC lacks a message or signal the reader needs.
    #[error("DBC: no {what}")]
    Dbc {
        /// What is missing.
        what: &'static str,
    },
    /// A sensor value is "not available".
    #[error("{path} line {line}: {signal} is not available (the sensor reported no value)")]
    NotAvailable {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The signal.
        signal: &'static str,
    },
    /// Too few samples.
    #[error("{path}: {found} sensor frames with an answer for node {node}; at least 3 are needed")]
    TooShort {
        /// The file.
        path: PathBuf,
        /// Samples found.
        found: usize,
        /// The node.
        node: u8,
    },
}

/// The DBC's message with `name`.
fn message<'a>(db: &'a Database, name: &'static str) -> Result<&'a DbcMessage, CandumpError> {
    db.messages
        .iter()
        .find(|m| m.name == name)
        .ok_or(CandumpError::Dbc { what: name })
}

/// Angles unwrapped across ±π.
fn unwrap(angles: &mut [f64]) {
    let tau = std::f64::consts::TAU;
    let mut offset = 0.0;
    let mut last: Option<f64> = None;
    for a in angles.iter_mut() {
        let raw = *a;
        if let Some(prev) = last {
            let jump = raw - prev;
            if jump > std::f64::consts::PI {
                offset -= tau;
            } else if jump < -std::f64::consts::PI {
                offset += tau;
            }
        }
        last = Some(raw);
        *a = raw + offset;
    }
}

/// Read the log at `path` as node `node`'s trajectory (see the module doc). `unit` is what
/// the actuator frame's command means for the plant (torque, or voltage for a
/// voltage-driven plant).
pub fn read_log(
    path: &Path,
    db: &Database,
    node: u8,
    unit: InputUnit,
    filter: DerivativeFilter,
    period: Option<f64>,
) -> Result<Trajectory, CandumpError> {
    let text = std::fs::read_to_string(path).map_err(|source| CandumpError::Io {
        path: path.to_owned(),
        source,
    })?;
    let lines = log::parse(&text).map_err(|source| CandumpError::Format {
        path: path.to_owned(),
        source,
    })?;
    let sensor = message(db, "SensorState")?;
    let actuator = message(db, "ActuatorCommand")?;
    let get = |m: &DbcMessage, name: &'static str| {
        m.signal(name)
            .cloned()
            .ok_or(CandumpError::Dbc { what: name })
    };
    let (alpha_s, beta_s, sensor_seq) = (
        get(sensor, "Alpha")?,
        get(sensor, "Beta")?,
        get(sensor, "Seq")?,
    );
    let (torque_s, actuator_seq) = (get(actuator, "Torque")?, get(actuator, "Seq")?);
    let node = node & 0x0F;
    let sensor_id = (sensor.id & !0x0F) | u16::from(node);
    let actuator_id = (actuator.id & !0x0F) | u16::from(node);
    let not_available = |s: &crate::can::dbc::DbcSignal, data: &[u8]| {
        s.signed && s.raw(data) == -(1i64 << (s.size - 1))
    };
    let mut time = Vec::new();
    let mut input = Vec::new();
    let mut alpha = Vec::new();
    let mut beta = Vec::new();
    // The sensor frame waiting for its answer: (seq, time, α, β).
    let mut pending: Option<(i64, f64, f64, f64)> = None;
    let mut last_seq: Option<i64> = None;
    for (index, line) in lines.iter().enumerate() {
        if line.id == sensor_id && line.data.len() as u64 == sensor.dlc {
            let seq = sensor_seq.raw(&line.data);
            if last_seq == Some(seq) {
                continue;
            }
            for (s, name) in [(&alpha_s, "Alpha"), (&beta_s, "Beta")] {
                if not_available(s, &line.data) {
                    return Err(CandumpError::NotAvailable {
                        path: path.to_owned(),
                        line: index + 1,
                        signal: name,
                    });
                }
            }
            if pending.is_some() {
                // The previous sensor frame got no answer: the record ends there.
                break;
            }
            pending = Some((
                seq,
                line.time,
                alpha_s.physical(&line.data),
                beta_s.physical(&line.data),
            ));
            last_seq = Some(seq);
        } else if line.id == actuator_id && line.data.len() as u64 == actuator.dlc {
            let Some((seq, t, a, b)) = pending else {
                continue;
            };
            if actuator_seq.raw(&line.data) != seq {
                continue;
            }
            pending = None;
            time.push(t);
            alpha.push(a);
            beta.push(b);
            input.push(torque_s.physical(&line.data));
        }
    }
    if time.len() < 3 {
        return Err(CandumpError::TooShort {
            path: path.to_owned(),
            found: time.len(),
            node,
        });
    }
    if let Some(period) = period {
        for (k, t) in time.iter_mut().enumerate() {
            *t = k as f64 * period;
        }
    }
    unwrap(&mut alpha);
    unwrap(&mut beta);
    let (alpha_rate, alpha_accel) = filter.apply(&time, &alpha).unwrap_or_default();
    let (beta_rate, beta_accel) = filter.apply(&time, &beta).unwrap_or_default();
    Ok(Trajectory::from_channels(
        time,
        input,
        unit,
        [&alpha, &beta],
        [&alpha_rate, &beta_rate],
        [&alpha_accel, &beta_accel],
        true,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrapping_follows_the_angle_across_pi() {
        let mut a = vec![3.0, 3.1, -3.1, -3.0, 3.1];
        unwrap(&mut a);
        let tau = std::f64::consts::TAU;
        assert_eq!(a[..2], [3.0, 3.1]);
        assert!((a[2] - (-3.1 + tau)).abs() < 1e-12);
        assert!((a[4] - 3.1).abs() < 1e-12, "{a:?}");
    }
}
