//! The identified linearisation checked against the true plant's, as a control engineer
//! checks a model before trusting a design made from it: the A and B entries and poles side
//! by side ([`linearisation_table`]), the frequency response of both, gain and phase
//! ([`bode_plot`]), and the step response of the LQR loop designed on the identified model,
//! closed around each ([`step_plot`]).
//!
//! Both linearisations are by central differences at upright (x = 0, u = 0); `ẋ = A·x + B·u`
//! on `[α, β, α̇, β̇]`, one input (torque or voltage).

use std::path::Path;

use nalgebra::{Complex, SMatrix, SVector};

use super::lqr::{LinearModel, LqrError};
use crate::report::num;
use crate::report::plot::{draw, Panel, PlotError, Series};

/// The identified linearisation about upright beside the true plant's (both by central
/// differences at x = 0, u = 0), with the continuous-time poles of each: what a control
/// engineer checks before trusting a design made from the identified model.
pub fn linearisation_table(
    identified: &LinearModel<4>,
    truth: &impl super::design::AccelerationModel,
    unit: &str,
) -> String {
    let (true_linear, _) = super::design::linearise(truth, 1e-5);
    let row = |name: &str, m: &LinearModel<4>| {
        let mut poles: Vec<_> = m.a.complex_eigenvalues().iter().copied().collect();
        poles.sort_by(|p, q| p.re.total_cmp(&q.re).then(p.im.total_cmp(&q.im)));
        let poles = poles
            .iter()
            .map(|p| {
                if p.im.abs() < 1e-9 {
                    num(p.re)
                } else {
                    format!(
                        "{} {} {}i",
                        num(p.re),
                        if p.im < 0.0 { "−" } else { "+" },
                        num(p.im.abs())
                    )
                }
            })
            .collect::<Vec<_>>()
            .join(", ");
        let mut cells = vec![name.to_owned()];
        for r in [2, 3] {
            cells.extend((1..4).map(|c| num(m.a[(r, c)])));
            cells.push(num(m.b[r]));
        }
        cells.push(poles);
        cells
    };
    let u = format!("∂/∂u (per {unit})");
    let header = [
        "model",
        "α̈: ∂/∂β",
        "α̈: ∂/∂α̇",
        "α̈: ∂/∂β̇",
        &format!("α̈: {u}"),
        "β̈: ∂/∂β",
        "β̈: ∂/∂α̇",
        "β̈: ∂/∂β̇",
        &format!("β̈: {u}"),
        "poles (1/s)",
    ];
    let mut s = crate::report::Section::new("");
    s.paragraph(
        "Linearisation about upright, identified against true (the true plant's by the same \
         central differences; α̈ and β̈ do not depend on α). A design made from the identified \
         model is as good as this agreement, and the unstable pole sets how fast the loop must be:",
    );
    s.table(
        &header,
        &[
            row("identified (`identifier_upright.ncan`)", identified),
            row("true plant", &true_linear),
        ],
    );
    s.body
}

/// `G(jω)` from the input to state `output` of `ẋ = A·x + B·u`, at each `ω`; NaN where
/// `jω·I − A` is singular (a pole on the imaginary axis).
pub fn frequency_response(m: &LinearModel<4>, output: usize, omegas: &[f64]) -> Vec<Complex<f64>> {
    let a = m.a.map(|v| Complex::new(v, 0.0));
    let b = m.b.map(|v| Complex::new(v, 0.0));
    omegas
        .iter()
        .map(|&w| {
            let jw = SMatrix::<Complex<f64>, 4, 4>::identity() * Complex::new(0.0, w);
            match (jw - a).try_inverse() {
                Some(inv) => (inv * b)[output],
                None => Complex::new(f64::NAN, f64::NAN),
            }
        })
        .collect()
}

/// `|G(jω)|` in dB from the input to state `output` (see [`frequency_response`]).
pub fn gain_db(m: &LinearModel<4>, output: usize, omegas: &[f64]) -> Vec<f64> {
    frequency_response(m, output, omegas)
        .iter()
        .map(|g| 20.0 * g.norm().log10())
        .collect()
}

/// The phase of `G(jω)` in degrees, unwrapped along `ω` (no 360° jumps between points).
pub fn phase_deg(m: &LinearModel<4>, output: usize, omegas: &[f64]) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(omegas.len());
    for g in frequency_response(m, output, omegas) {
        let mut p = g.arg().to_degrees();
        if let Some(&last) = out.last().filter(|l| l.is_finite()) {
            p += 360.0 * ((last - p) / 360.0).round();
        }
        out.push(p);
    }
    out
}

/// Gain and phase of both linearisations, input to β and to α, 0.1 to 1000 rad/s.
pub fn bode_plot(
    path: &Path,
    identified: &LinearModel<4>,
    truth: &LinearModel<4>,
    unit: &str,
) -> Result<(), PlotError> {
    // 0.1 to 1000 rad/s, 40 points a decade, on a log10 axis.
    let log_w: Vec<f64> = (0..=160).map(|k| -1.0 + k as f64 / 40.0).collect();
    let omegas: Vec<f64> = log_w.iter().map(|l| 10f64.powf(*l)).collect();
    let curves = |f: fn(&LinearModel<4>, usize, &[f64]) -> Vec<f64>, c: usize| {
        [f(identified, c, &omegas), f(truth, c, &omegas)]
    };
    let (gain_beta, phase_beta) = (curves(gain_db, 1), curves(phase_deg, 1));
    let (gain_alpha, phase_alpha) = (curves(gain_db, 0), curves(phase_deg, 0));
    let w = "log10 ω (ω in rad/s)";
    let gain = || format!("gain (dB re 1 rad per {unit})");
    draw(
        path,
        &[
            pair("u → β (pendulum): gain", (w, gain()), &log_w, &gain_beta),
            pair(
                "u → β: phase",
                (w, "phase (deg)".into()),
                &log_w,
                &phase_beta,
            ),
            pair("u → α (arm): gain", (w, gain()), &log_w, &gain_alpha),
            pair(
                "u → α: phase",
                (w, "phase (deg)".into()),
                &log_w,
                &phase_alpha,
            ),
        ],
        900,
        300,
    )
}

/// A chart of the identified model's curve (solid) against the true plant's (dashed).
fn pair<'a>(
    title: &str,
    (x_label, y_label): (&str, String),
    x: &'a [f64],
    [identified, truth]: &'a [Vec<f64>; 2],
) -> Panel<'a> {
    Panel {
        title: title.into(),
        x_label: x_label.into(),
        y_label,
        log_y: false,
        series: vec![
            Series::solid("identified", x, identified),
            Series::dashed("true plant", x, truth),
        ],
    }
}

/// The arm-angle step the closed-loop step response commands (rad).
pub const STEP_ARM_RAD: f64 = 0.1;

/// The step response of `x[k+1] = Φ·x[k] + Γ·u[k]` (the zero-order-hold discretisation of
/// `m` at `period`) under `u = −K·(x − r)`, `r = [STEP_ARM_RAD, 0, 0, 0]`, from rest, for
/// `steps` samples: the states and inputs per sample.
pub fn closed_loop_step(
    m: &LinearModel<4>,
    gains: &SVector<f64, 4>,
    period: f64,
    steps: usize,
) -> Result<(Vec<SVector<f64, 4>>, Vec<f64>), LqrError> {
    let d = m.discretise(period)?;
    let r = SVector::<f64, 4>::new(STEP_ARM_RAD, 0.0, 0.0, 0.0);
    let mut x = SVector::<f64, 4>::zeros();
    let (mut states, mut inputs) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    for _ in 0..steps {
        let u = -gains.dot(&(x - r));
        states.push(x);
        inputs.push(u);
        x = d.phi * x + d.gamma * u;
    }
    Ok((states, inputs))
}

/// The LQR loop designed on the identified model, closed around the identified and the true
/// linearisation: a [`STEP_ARM_RAD`] step of the arm angle over `seconds`.
pub fn step_plot(
    path: &Path,
    identified: &LinearModel<4>,
    truth: &LinearModel<4>,
    (gains, period): (&SVector<f64, 4>, f64),
    seconds: f64,
    unit: &str,
) -> Result<(), String> {
    let steps = (seconds / period).ceil().clamp(1.0, 1e5) as usize;
    let run = |m| closed_loop_step(m, gains, period, steps).map_err(|e| e.to_string());
    let (id_x, id_u) = run(identified)?;
    let (true_x, true_u) = run(truth)?;
    let t: Vec<f64> = (0..steps).map(|k| k as f64 * period).collect();
    let coord = |x: &[SVector<f64, 4>], i: usize| -> Vec<f64> {
        x.iter().map(|s| s[i].to_degrees()).collect()
    };
    let alpha = [coord(&id_x, 0), coord(&true_x, 0)];
    let beta = [coord(&id_x, 1), coord(&true_x, 1)];
    let input = [id_u, true_u];
    let time = "t (s)";
    let reference = vec![STEP_ARM_RAD.to_degrees(); steps];
    let mut arm = pair("arm angle α", (time, "α (deg)".into()), &t, &alpha);
    arm.series
        .push(Series::solid("step", &t, &reference).stroke(crate::report::plot::Stroke::Dotted));
    draw(
        Path::new(path),
        &[
            arm,
            pair("pendulum angle β", (time, "β (deg)".into()), &t, &beta),
            pair("input", (time, format!("u ({unit})")), &t, &input),
        ],
        900,
        300,
    )
    .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{SMatrix, SVector};

    #[test]
    fn a_double_integrator_falls_40_db_a_decade() {
        // α̈ = β̈ = u: G(jω) = 1/(jω)², so |G| = 1/ω², −40 dB per decade through 0 dB at 1 rad/s.
        let mut a = SMatrix::<f64, 4, 4>::zeros();
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        let m = LinearModel {
            a,
            b: SVector::<f64, 4>::new(0.0, 0.0, 1.0, 1.0),
        };
        let g = gain_db(&m, 1, &[1.0, 10.0, 100.0]);
        for (got, want) in g.iter().zip([0.0, -40.0, -80.0]) {
            assert!((got - want).abs() < 1e-9, "{g:?}");
        }
        // −1/ω²: a phase of ±180° at every frequency, unwrapped to one value.
        let p = phase_deg(&m, 1, &[0.1, 1.0, 10.0, 100.0]);
        assert!((p[0].abs() - 180.0).abs() < 1e-9, "{p:?}");
        assert!(p.iter().all(|v| (v - p[0]).abs() < 1e-9), "{p:?}");
    }

    #[test]
    fn a_first_order_lag_is_minus_45_degrees_at_its_corner() {
        // α̇ = −α + u (α̈ irrelevant: A's first row): G = 1/(jω + 1), −45° and −3 dB at ω = 1.
        let mut a = SMatrix::<f64, 4, 4>::zeros();
        a[(0, 0)] = -1.0;
        let m = LinearModel {
            a,
            b: SVector::<f64, 4>::new(1.0, 0.0, 0.0, 0.0),
        };
        let p = phase_deg(&m, 0, &[1.0]);
        let g = gain_db(&m, 0, &[1.0]);
        assert!((p[0] + 45.0).abs() < 1e-9, "{p:?}");
        assert!((g[0] + 10.0 * 2f64.log10()).abs() < 1e-9, "{g:?}");
    }

    #[test]
    fn the_lqr_step_settles_on_the_commanded_arm_angle() {
        // α̈ = u, and β a stable oscillator the input does not reach.
        let mut a = SMatrix::<f64, 4, 4>::zeros();
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        a[(3, 1)] = -1.0;
        a[(3, 3)] = -1.0;
        let m = LinearModel {
            a,
            b: SVector::<f64, 4>::new(0.0, 0.0, 1.0, 0.0),
        };
        let design = m
            .discretise(0.01)
            .unwrap()
            .lqr(&SMatrix::<f64, 4, 4>::identity(), 1.0)
            .unwrap();
        let (x, u) = closed_loop_step(&m, &design.gains, 0.01, 2000).unwrap();
        let last = x.last().unwrap();
        assert!((last[0] - STEP_ARM_RAD).abs() < 1e-4, "{last:?}");
        assert!(u.last().unwrap().abs() < 1e-4);
        // It starts from rest with the full step error.
        assert_eq!(x[0], SVector::<f64, 4>::zeros());
    }
}
