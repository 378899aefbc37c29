//! Metrics of a closed-loop run, as the experiments table reports them.
//!
//! With `e = β_d − β`: settling time is the first time after which `|e|` stays below 1°
//! to the end of the run; overshoot is the largest error of the sign opposite to the
//! initial error (degrees); RMS error over the whole run (degrees); peak `|u|`; arm drift is
//! `|mean α̇|` over the second half of the run (the mean arm speed: a steady
//! drift counts, a swing about rest does not); "inside envelope" is whether no step
//! raised `envelope_violation`; "up for" is the time until `|β|` first reached 90°.

use serde::{Deserialize, Serialize};

use super::sim::Trace;

/// Settling band (rad): 1°.
pub const SETTLING_BAND: f64 = std::f64::consts::PI / 180.0;

/// The metrics of one run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Metrics {
    /// Settling time to `|e| < 1°` (s), `None` if the error never stays inside.
    pub settling_time: Option<f64>,
    /// Overshoot (deg).
    pub overshoot_deg: f64,
    /// RMS of `e` (deg).
    pub rms_error_deg: f64,
    /// RMS of `e` over the second half of the run (deg): the tracking error once the
    /// initial transient is over.
    pub rms_late_deg: f64,
    /// Peak `|u|` (N·m).
    pub peak_torque: f64,
    /// `|mean α̇|` over the second half (rad/s).
    pub arm_drift: f64,
    /// Final `|α|` (rad).
    pub final_arm_angle: f64,
    /// No envelope violation in the run.
    pub inside_envelope: bool,
    /// Fraction of steps on the fallback law.
    pub fallback_fraction: f64,
    /// The pendulum stayed up (`|β| < 90°`) and the run stayed finite.
    pub stayed_up: bool,
    /// Time until the pendulum first fell past 90° (s); the run length if it never did.
    pub time_up: f64,
}

/// Compute the metrics of `trace`.
pub fn metrics(trace: &Trace) -> Metrics {
    let n = trace.time.len();
    let errors: Vec<f64> = trace
        .state
        .iter()
        .zip(&trace.reference)
        .map(|(x, r)| r.beta - x[1])
        .collect();
    let stayed_up = trace.finite
        && n > 0
        && trace
            .state
            .iter()
            .all(|x| x[1].abs() < std::f64::consts::FRAC_PI_2);
    let settling_time = if stayed_up {
        match errors.iter().rposition(|e| e.abs() >= SETTLING_BAND) {
            None => Some(0.0),
            Some(last) if last + 1 < n => Some(trace.time[last + 1]),
            Some(_) => None,
        }
    } else {
        None
    };
    let time_up = trace
        .state
        .iter()
        .zip(&trace.time)
        .find(|(x, _)| x[1].is_nan() || x[1].abs() >= std::f64::consts::FRAC_PI_2)
        .map_or_else(
            || trace.time.last().map_or(0.0, |t| t + trace.period()),
            |(_, t)| *t,
        );
    let initial_sign = errors.first().map_or(0.0, |e| e.signum());
    let overshoot = errors
        .iter()
        .map(|e| -initial_sign * e)
        .fold(0.0, f64::max)
        .to_degrees();
    let rms = if n > 0 {
        (errors.iter().map(|e| e * e).sum::<f64>() / n as f64)
            .sqrt()
            .to_degrees()
    } else {
        f64::NAN
    };
    let late = &errors[n / 2..];
    let rms_late = if late.is_empty() {
        f64::NAN
    } else {
        (late.iter().map(|e| e * e).sum::<f64>() / late.len() as f64)
            .sqrt()
            .to_degrees()
    };
    let second_half = &trace.state[n / 2..];
    let arm_drift = if second_half.is_empty() {
        f64::NAN
    } else {
        (second_half.iter().map(|x| x[2]).sum::<f64>() / second_half.len() as f64).abs()
    };
    let fallbacks = trace.flags.iter().filter(|f| f.fallback).count();
    Metrics {
        settling_time,
        overshoot_deg: overshoot,
        rms_error_deg: rms,
        rms_late_deg: rms_late,
        peak_torque: trace.torque.iter().map(|u| u.abs()).fold(0.0, f64::max),
        arm_drift,
        final_arm_angle: trace.state.last().map_or(f64::NAN, |x| x[0].abs()),
        inside_envelope: !trace.flags.iter().any(|f| f.envelope_violation),
        fallback_fraction: if n > 0 {
            fallbacks as f64 / n as f64
        } else {
            0.0
        },
        stayed_up,
        time_up,
    }
}

#[cfg(test)]
mod tests {
    use neurocan_firmware::control::StepFlags;

    use super::super::sim::ReferencePoint;
    use super::*;

    #[test]
    fn metrics_of_a_hand_made_trace() {
        let betas = [0.5, 0.2, -0.1, -0.01, 0.001, 0.0];
        let trace = Trace {
            time: (0..6).map(|k| k as f64 * 0.1).collect(),
            state: betas.iter().map(|&b| [0.0, b, 1.0, 0.0]).collect(),
            reference: vec![ReferencePoint::default(); 6],
            torque: vec![0.1, -0.3, 0.2, 0.0, 0.0, 0.0],
            flags: vec![StepFlags::default(); 6],
            finite: true,
        };
        let m = metrics(&trace);
        // |e| ≥ 1° (0.01745 rad) last at index 2 (0.1 rad); settled from t = 0.3.
        assert!((m.settling_time.unwrap() - 0.3).abs() < 1e-12);
        assert!((m.overshoot_deg - 0.1f64.to_degrees()).abs() < 1e-9);
        assert_eq!(m.peak_torque, 0.3);
        assert_eq!(m.arm_drift, 1.0);
        assert!(m.inside_envelope && m.stayed_up);
        assert!((m.time_up - 0.6).abs() < 1e-12);
    }
}
