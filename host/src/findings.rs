//! The `findings` stage of `neurocan train`: this run's figures set beside the 1995 thesis'
//! own conclusions (its Section V), one row per conclusion, with the criterion that decides
//! whether the run agrees written next to it.
//!
//! The stage only reads what the earlier stages left in the [`Context`]
//! (`ctx.identification`, `ctx.control_rows`); it runs nothing. Conclusions the train run does
//! not measure (initial weights, optimiser, neurons and samples: the thesis' Appendix E) say
//! so and name the command that does (`neurocan study`). The comparison of the laws is the
//! thesis' own: PD, NCTC and NCTC+I only, on the pendulum angle, the arm's drift not counted
//! (the report's summary, which counts it, may name another law).

use crate::control::experiment::{Experiment, ResultRow};
use crate::pipeline::{Context, PipelineError};
use crate::report::{num, Section};
use neurocan_shared::control::ControllerId;

/// The simulation fit (%, both angles, held-out input) at or above which the prediction-trained
/// net counts as usable as a simulation model "with no decrease of performance".
pub const SIMULATION_FIT_AGREES: f64 = 90.0;

/// The laws the thesis compared.
const THESIS_LAWS: [ControllerId; 3] = [
    ControllerId::Pd,
    ControllerId::Nctc,
    ControllerId::NctcIntegral,
];

/// One row of the table.
struct Finding {
    thesis: &'static str,
    criterion: String,
    this_run: String,
    agrees: Option<bool>,
}

fn verdict(agrees: Option<bool>) -> &'static str {
    match agrees {
        Some(true) => "yes",
        Some(false) => "**no**",
        None => "not measured",
    }
}

/// The nominal rows of `experiment` for the thesis' laws.
fn nominal(rows: &[ResultRow], experiment: Experiment) -> Vec<&ResultRow> {
    rows.iter()
        .filter(|r| r.case == "nominal" && r.experiment == experiment)
        .filter(|r| THESIS_LAWS.contains(&r.controller))
        .collect()
}

/// The best of the thesis' laws: of those that stayed up, the lowest `score`.
fn best_by(rows: &[&ResultRow], score: impl Fn(&ResultRow) -> f64) -> Option<(ControllerId, f64)> {
    rows.iter()
        .filter(|r| r.metrics.stayed_up)
        .map(|r| (r.controller, score(r)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

fn law_findings(rows: &[ResultRow]) -> Vec<Finding> {
    let setpoint = nominal(rows, Experiment::Setpoint);
    let servo = nominal(rows, Experiment::Servo);
    // Settling time, and a law that never settles after every law that does.
    let settle = |r: &ResultRow| r.metrics.settling_time.unwrap_or(f64::INFINITY);
    let named = |best: Option<(ControllerId, f64)>, unit: &str| match best {
        Some((id, v)) if v.is_finite() => format!("{} ({v:.2} {unit})", id.label()),
        Some((id, _)) => format!("{} (none settled)", id.label()),
        None => "none of PD, NCTC, NCTC+I stayed up".to_owned(),
    };
    let best_setpoint = best_by(&setpoint, settle);
    let best_servo = best_by(&servo, |r| r.metrics.rms_error_deg);
    let late = |id: ControllerId| {
        setpoint
            .iter()
            .find(|r| r.controller == id)
            .map(|r| (r.metrics.stayed_up, r.metrics.rms_late_deg))
    };
    let (nctc, pd, nctc_i) = (
        late(ControllerId::Nctc),
        late(ControllerId::Pd),
        late(ControllerId::NctcIntegral),
    );
    let show = |v: Option<(bool, f64)>| match v {
        Some((true, e)) => format!("{e:.2}°"),
        Some((false, _)) => "fell".to_owned(),
        None => "-".to_owned(),
    };
    // `a` did worse than `b`: it fell where `b` stayed up, or both stayed up and its late
    // error is larger.
    let worse = |(a_up, a_err): (bool, f64), (b_up, b_err): (bool, f64)| match (a_up, b_up) {
        (false, true) => true,
        (true, true) => a_err > b_err,
        _ => false,
    };
    let nctc_worse = match (nctc, pd, nctc_i) {
        (Some(n), Some(p), Some(i)) => Some(worse(n, p) && worse(n, i)),
        _ => None,
    };
    // With rows but no law of the three up, the finding does not hold; without rows it is
    // not measured.
    let judged = |rows: &[&ResultRow], best: Option<(ControllerId, f64)>, want: ControllerId| {
        if rows.is_empty() {
            None
        } else {
            Some(best.is_some_and(|(id, _)| id == want))
        }
    };
    vec![
        Finding {
            thesis: "NCTC with integral control performs best for setpoint control.",
            criterion: "of PD, NCTC, NCTC+I that stay up, NCTC+I settles to |e| < 1° first".into(),
            this_run: named(best_setpoint, "s"),
            agrees: judged(&setpoint, best_setpoint, ControllerId::NctcIntegral),
        },
        Finding {
            thesis: "The PD controller performs best for servo control.",
            criterion: "of PD, NCTC, NCTC+I that stay up, PD has the lowest RMS tracking error"
                .into(),
            this_run: named(best_servo, "° RMS"),
            agrees: judged(&servo, best_servo, ControllerId::Pd),
        },
        Finding {
            thesis: "NCTC without integral control needs smaller gains because of the nets' \
                     offset, which gives worse performance than PD and NCTC+I.",
            criterion: "setpoint: against each of PD and NCTC+I, NCTC falls where it stays up, or \
                        both stay up and NCTC's RMS error over the second half is larger"
                .into(),
            this_run: format!(
                "late RMS error: NCTC {}, PD {}, NCTC+I {}",
                show(nctc),
                show(pd),
                show(nctc_i)
            ),
            agrees: nctc_worse,
        },
    ]
}

fn identification_findings(ctx: &Context) -> Vec<Finding> {
    let Some(id) = &ctx.identification else {
        return Vec::new();
    };
    let losses: Vec<f64> = id
        .cycles
        .iter()
        .map(|c| c.report.best().best_train_loss)
        .collect();
    let rising = losses.windows(2).all(|w| w[1] >= w[0]);
    let mut findings = vec![Finding {
        thesis: "The minimum of the objective function increases after each training cycle \
                 (each cycle excites the pendulum further).",
        criterion: "the kept training loss never falls from one cycle to the next".into(),
        this_run: losses
            .iter()
            .map(|l| num(*l))
            .collect::<Vec<_>>()
            .join(" → "),
        agrees: (losses.len() > 1).then_some(rising),
    }];
    if let Some(last) = id.kept_cycle() {
        let fit = last.simulation.angles.fit_percent;
        findings.push(Finding {
            thesis: "Training as a prediction model gives the best results, and the trained net \
                     can be used as a simulation model with no decrease of performance.",
            criterion: format!(
                "the identified net (cycle {}'s, the best-simulating one), run as a simulation \
                 model on the held-out input, fits both angles to at least \
                 {SIMULATION_FIT_AGREES} %",
                last.cycle
            ),
            this_run: format!(
                "one-step fit α̈ {} %, β̈ {} %; simulation fit α {} %, β {} %{} ({})",
                num(last.one_step_test.fit_percent[0]),
                num(last.one_step_test.fit_percent[1]),
                num(fit[0]),
                num(fit[1]),
                match last.simulation.diverged_at {
                    Some(k) => format!(", diverged at sample {k}"),
                    None => String::new(),
                },
                ctx.config.training.model.describe()
            ),
            agrees: Some(
                last.simulation.diverged_at.is_none()
                    && fit.iter().all(|f| *f >= SIMULATION_FIT_AGREES),
            ),
        });
    }
    findings
}

fn study_findings() -> Vec<Finding> {
    [
        "Scaling the initial weights with the input converges faster than Nguyen–Widrow.",
        "Levenberg–Marquardt converges faster than steepest descent.",
        "More neurons (100) or more samples do not give a better identifier.",
    ]
    .into_iter()
    .map(|thesis| Finding {
        thesis,
        criterion: "Appendix E's studies".into(),
        this_run: "`neurocan study` measures it (not part of `train`)".into(),
        agrees: None,
    })
    .collect()
}

/// The findings stage (see the module doc).
pub fn findings_stage(ctx: &mut Context) -> Result<(), PipelineError> {
    let mut findings = identification_findings(ctx);
    findings.extend(law_findings(&ctx.control_rows));
    findings.extend(study_findings());
    let mut s = Section::new("Against the thesis' findings");
    s.paragraph(
        "The conclusions of the thesis (Section V), each with the criterion this run is judged \
         by and what it measured. Laws are compared as the thesis compared them: PD, NCTC and \
         NCTC+I only, on the pendulum angle, arm drift not counted.",
    );
    let rows: Vec<Vec<String>> = findings
        .iter()
        .map(|f| {
            vec![
                f.thesis.to_owned(),
                f.criterion.clone(),
                f.this_run.clone(),
                verdict(f.agrees).to_owned(),
            ]
        })
        .collect();
    s.table(&["thesis", "criterion", "this run", "agrees"], &rows);
    ctx.report.push(s);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::metrics::Metrics;

    fn row(experiment: Experiment, controller: ControllerId, m: Metrics) -> ResultRow {
        ResultRow {
            experiment,
            case: "nominal".into(),
            controller,
            metrics: m,
        }
    }

    fn up(settling: Option<f64>, rms: f64, late: f64) -> Metrics {
        Metrics {
            settling_time: settling,
            overshoot_deg: 0.0,
            rms_error_deg: rms,
            rms_late_deg: late,
            peak_torque: 1.0,
            arm_drift: 0.0,
            final_arm_angle: 0.0,
            inside_envelope: true,
            fallback_fraction: 0.0,
            stayed_up: true,
            time_up: 10.0,
        }
    }

    #[test]
    fn the_thesis_ranking_agrees_and_a_fallen_law_is_never_best() {
        use ControllerId::*;
        let fell = Metrics {
            stayed_up: false,
            ..up(None, 50.0, 50.0)
        };
        let rows = vec![
            row(Experiment::Setpoint, Pd, up(Some(2.0), 3.0, 0.5)),
            row(Experiment::Setpoint, Nctc, up(None, 4.0, 1.5)),
            row(Experiment::Setpoint, NctcIntegral, up(Some(1.0), 2.0, 0.2)),
            // LQR is faster still, but the thesis did not compare it.
            row(Experiment::Setpoint, Lqr, up(Some(0.5), 1.0, 0.1)),
            row(Experiment::Servo, Pd, up(None, 1.0, 1.0)),
            row(Experiment::Servo, Nctc, fell),
            row(Experiment::Servo, NctcIntegral, up(None, 2.0, 1.0)),
        ];
        let f = law_findings(&rows);
        assert_eq!(f[0].agrees, Some(true), "{}", f[0].this_run);
        assert!(f[0].this_run.starts_with("NCTC+I"), "{}", f[0].this_run);
        assert_eq!(f[1].agrees, Some(true), "{}", f[1].this_run);
        assert_eq!(f[2].agrees, Some(true), "{}", f[2].this_run);

        // PD best at the setpoint: the first finding does not hold.
        let rows = vec![
            row(Experiment::Setpoint, Pd, up(Some(0.5), 1.0, 0.1)),
            row(Experiment::Setpoint, NctcIntegral, fell),
        ];
        let f = law_findings(&rows);
        assert_eq!(f[0].agrees, Some(false));
        assert_eq!(f[1].agrees, None, "no servo rows: nothing to judge");
    }
}
