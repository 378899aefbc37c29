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
//!
//! # Closed-loop logs and identifiability
//!
//! In a log of the balancing loop the input is the controller's output, `u_k = −K x_k` (or a
//! nonlinear law of `x_k`): a deterministic function of the state. A regression of the
//! dynamics `x_{k+1} = A x_k + B u_k` on such data cannot tell `A` from `A − B K`: every
//! pair `(A + B K', B)` with `K' u = …` fits equally, the regressor `[x, u]` is rank
//! deficient, and the identifier returns whatever its regularisation picks. An external
//! excitation `e_k` added to the output (`u_k = −K x_k + e_k`, the node's
//! `neurocan excite`) is independent of the state's past, so it gives `u` a component no
//! function of `x` explains: `[x, u]` has full rank and the one-step regression is
//! consistent again (for a persistently exciting `e` with enough power in the band of
//! interest). [`identifiability`] measures exactly that: the share of the input's variance
//! a linear state feedback does not explain, and the condition number of the normalised
//! regressor `[α, β, α̇, β̇, u]`; [`check_identifiable`] refuses a log whose figure says
//! the input is a function of the state.

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{DerivativeFilter, InputUnit, Trajectory};
use crate::can::dbc::{Database, DbcMessage};
use crate::can::log;

/// Why a log cannot be read as a trajectory.
#[derive(Debug, Error)]
pub enum CandumpError {
    /// The file cannot be read, or a line is not in the `candump -L` format.
    #[error(transparent)]
    File(#[from] log::LogFileError),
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
    /// A closed-loop log whose input is a function of the state: no model can be told
    /// from the controller (see the module doc).
    #[error(
        "{path}: not identifiable: a linear state feedback explains all but {:.2e} of the input's variance (at least {MIN_UNEXPLAINED:.0e} must be left; the regressor [alpha, beta, alpha_rate, beta_rate, u] has condition number {condition:.3e}). A closed-loop log needs an external excitation: record while `neurocan excite` runs",
        unexplained
    )]
    NotIdentifiable {
        /// The file.
        path: PathBuf,
        /// The share of the input's variance the state feedback leaves.
        unexplained: f64,
        /// The regressor's condition number.
        condition: f64,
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

/// What [`identifiability`] measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Identifiability {
    /// Share of the input's variance (about its mean) not explained by the best linear
    /// state feedback `u ≈ k·[α, β, α̇, β̇] + c`: `1 − R²`, 0 for a pure state feedback, 1
    /// for an input independent of the state.
    pub unexplained: f64,
    /// Condition number (largest over smallest singular value) of the regressor
    /// `[α, β, α̇, β̇, u]`, each column centred and scaled to unit RMS.
    pub condition: f64,
}

/// The least share of the input's variance a linear state feedback must leave unexplained
/// for [`check_identifiable`] (0.1 %: an excitation 3 % of the input's RMS passes it).
pub const MIN_UNEXPLAINED: f64 = 1e-3;

/// Measure how far `t`'s input is from a linear function of its state (see the module
/// doc); `None` with fewer than 6 samples or a constant input.
pub fn identifiability(t: &Trajectory) -> Option<Identifiability> {
    let n = t.input.len().min(t.q.len()).min(t.qd.len());
    if n < 6 {
        return None;
    }
    let column = |j: usize, k: usize| match j {
        0 => t.q[k][0],
        1 => t.q[k][1],
        2 => t.qd[k][0],
        3 => t.qd[k][1],
        _ => t.input[k],
    };
    // Centre and scale every column; a constant one (a state that never moved) is dropped.
    let mut x = nalgebra::DMatrix::<f64>::zeros(n, 5);
    let mut keep = Vec::new();
    for j in 0..5 {
        let mean = (0..n).map(|k| column(j, k)).sum::<f64>() / n as f64;
        let rms = ((0..n).map(|k| (column(j, k) - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        if !(rms.is_finite() && rms > 0.0) {
            if j == 4 {
                return None;
            }
            continue;
        }
        for k in 0..n {
            x[(k, j)] = (column(j, k) - mean) / rms;
        }
        keep.push(j);
    }
    let x = x.select_columns(&keep);
    let states = x.columns(0, keep.len() - 1).into_owned();
    let u = x.column(keep.len() - 1).into_owned();
    // The least-squares state feedback through the SVD (rank-safe).
    let fit = states.clone().svd(true, true).solve(&u, 1e-12).ok()?;
    let residual = &u - &states * fit;
    let unexplained = residual.norm_squared() / u.norm_squared();
    let singular = x.singular_values();
    let (high, low) = (singular.max(), singular.min());
    let condition = if low > 0.0 { high / low } else { f64::INFINITY };
    Some(Identifiability {
        unexplained,
        condition,
    })
}

/// [`identifiability`] of `t` (read from `path`), refused with
/// [`CandumpError::NotIdentifiable`] when the input is a state feedback to within
/// [`MIN_UNEXPLAINED`].
pub fn check_identifiable(path: &Path, t: &Trajectory) -> Result<Identifiability, CandumpError> {
    let figure = identifiability(t);
    match figure {
        Some(f) if f.unexplained >= MIN_UNEXPLAINED => Ok(f),
        _ => Err(CandumpError::NotIdentifiable {
            path: path.to_owned(),
            unexplained: figure.map_or(0.0, |f| f.unexplained),
            condition: figure.map_or(f64::INFINITY, |f| f.condition),
        }),
    }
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
    let lines = log::read(path)?;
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

    /// A balancing-like trajectory: the state a sum of slow sines, the input `−K x` plus
    /// `excitation` times a ±1 sequence.
    fn closed_loop(excitation: f64, seed: u64) -> Trajectory {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = 2000;
        let time: Vec<f64> = (0..n).map(|k| k as f64 * 0.01).collect();
        let wave = |f: f64, p: f64| -> Vec<f64> {
            time.iter().map(|t| (f * t + p).sin() * 0.05).collect()
        };
        let (a, b, ad, bd) = (
            wave(0.7, 0.0),
            wave(2.3, 1.0),
            wave(1.1, 2.0),
            wave(3.7, 0.5),
        );
        let input: Vec<f64> = (0..n)
            .map(|k| {
                let level = if rng.random::<bool>() { 1.0 } else { -1.0 };
                -(1.0 * a[k] + 30.0 * b[k] + 1.5 * ad[k] + 3.0 * bd[k]) + excitation * level
            })
            .collect();
        let zero = vec![0.0; n];
        Trajectory::from_channels(
            time,
            input,
            InputUnit::Torque,
            [&a, &b],
            [&ad, &bd],
            [&zero, &zero],
            true,
        )
    }

    #[test]
    fn a_state_feedback_without_excitation_is_refused_naming_the_figure() {
        let path = Path::new("loop.log");
        for seed in [1, 2, 3] {
            let t = closed_loop(0.0, seed);
            let f = identifiability(&t).unwrap();
            assert!(f.unexplained < 1e-20, "{f:?}");
            assert!(f.condition > 1e8, "{f:?}");
            let message = check_identifiable(path, &t).unwrap_err().to_string();
            assert!(message.contains("not identifiable"), "{message}");
            assert!(message.contains("of the input's variance"), "{message}");
            assert!(message.contains("condition number"), "{message}");
            assert!(message.contains("loop.log"), "{message}");
        }
    }

    #[test]
    fn an_excitation_makes_it_identifiable() {
        // The feedback's RMS here is about 1.1; an excitation of 0.1 leaves its variance,
        // 0.01 / (1.1² + 0.01) ≈ 0.8 %, unexplained.
        for seed in [1, 2, 3] {
            let t = closed_loop(0.1, seed);
            let f = check_identifiable(Path::new("loop.log"), &t).unwrap();
            assert!((0.004..0.02).contains(&f.unexplained), "{f:?}");
            assert!(f.condition < 1e3, "{f:?}");
        }
        assert_eq!(identifiability(&closed_loop(0.1, 1).slice(0, 5)), None);
    }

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
