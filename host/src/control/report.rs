//! The controller stage's part of the report: model files, gains, tables and response plots
//! written into the pipeline's output folder.
//!
//! Files written: `n_u.ncan` and `n_cr.ncan` (the inverse nets), one controller file per
//! designed law (`controller-LAW.ncan`: law, gains, limits, safe law, the CRCs of its nets),
//! `deployment.json` (see [`super::deploy`]: the plant, the experiments, every file's CRC and
//! each controller's nominal results), and `control_setpoint.png` / `control_servo.png`
//! (pendulum angle, arm rate and torque of every controller in the nominal runs). Every file
//! is written atomically.

use std::path::Path;

use neurocan_shared::model::controller::{ControllerFile, NetCrcs};
use neurocan_shared::model::ModelFile;
use thiserror::Error;

use super::deploy::{
    controller_file_name, stored_crc, Deployment, NominalResult, PlantEntry, Producer,
};
use super::experiment::{markdown_table, ControllerId, Experiment, ResultRow};
use super::stage::ControlStage;
use crate::report::plot::{draw, FigureFormat, Panel, PlotError, Series, Stroke};
use crate::report::{num, Section};

/// Why the control outputs could not be written.
#[derive(Debug, Error)]
pub enum ControlReportError {
    /// A file could not be written.
    #[error("{path}: cannot write: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A model file did not encode.
    #[error("{path}: cannot encode the model: {message}")]
    Model {
        /// The file.
        path: String,
        /// Why.
        message: String,
    },
    /// A plot failed.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), ControlReportError> {
    let path = dir.join(name);
    crate::fs::write_atomic(&path, bytes).map_err(|source| ControlReportError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// The controller file of law `id` of the stage: its configuration and the CRCs of the
/// stage's nets (for an NCTC law).
pub fn controller_file(
    stage: &ControlStage,
    model: Option<&ModelFile>,
    id: ControllerId,
    plant: &str,
) -> Result<ControllerFile, ControlReportError> {
    let nets = if id.needs_nets() {
        Deployment::net_crcs(&stage.n_u_file, &stage.n_cr_file).map_err(|e| {
            ControlReportError::Model {
                path: controller_file_name(id),
                message: e.to_string(),
            }
        })?
    } else {
        NetCrcs::default()
    };
    let tuning =
        stage
            .tuning
            .iter()
            .find(|t| t.controller == id)
            .map_or("untuned".to_owned(), |t| {
                t.omega.map_or("LQR weights from the grid".to_owned(), |w| {
                    format!("omega_n = {w} rad/s")
                })
            });
    let provenance = format!(
        "{} designed by neurocan train ({} v{}) from the model identified on {plant}; tuned on \
         the identified model's closed-loop setpoint run: {tuning}",
        id.label(),
        env!("CARGO_PKG_NAME"),
        env!("CARGO_PKG_VERSION"),
    );
    let mut file = ControllerFile::new(
        controller_file_name(id).trim_end_matches(".ncan"),
        &provenance,
        stage.set.law(id),
        nets,
    );
    if let (Some(predictor), Some(model)) = (stage.set.predictor, model) {
        let bytes = model.to_bytes().map_err(|e| ControlReportError::Model {
            path: super::deploy::MODEL_FILE.into(),
            message: e.to_string(),
        })?;
        file = file.with_predictor(predictor, stored_crc(&bytes));
    }
    file.to_bytes().map_err(|e| ControlReportError::Model {
        path: controller_file_name(id),
        message: e.to_string(),
    })?;
    Ok(file)
}

fn plot_experiment(
    stage: &ControlStage,
    experiment: Experiment,
    unit: &str,
    path: &Path,
) -> Result<(), ControlReportError> {
    let runs: Vec<_> = stage
        .traces
        .iter()
        .filter(|(e, _, _)| *e == experiment)
        .collect();
    let Some((_, _, first)) = runs.first() else {
        return Ok(());
    };
    let reference: Vec<f64> = first
        .reference
        .iter()
        .map(|r| r.beta.to_degrees())
        .collect();
    // A run that did not stay up is drawn until it leaves the successful runs' range.
    let fell = |id: ControllerId| {
        stage.rows.iter().any(|r| {
            r.case == "nominal"
                && r.controller == id
                && r.experiment == experiment
                && !r.metrics.stayed_up
        })
    };
    type Column<'a> = (String, bool, &'a [f64], Vec<f64>, Vec<f64>, Vec<f64>);
    let columns: Vec<Column<'_>> = runs
        .iter()
        .map(|(_, id, t)| {
            (
                id.label().to_owned(),
                fell(*id),
                t.time.as_slice(),
                t.state.iter().map(|x| x[1].to_degrees()).collect(),
                t.state.iter().map(|x| x[2]).collect(),
                t.torque.clone(),
            )
        })
        .collect();
    // The reference goes last so every controller has the same colour in all three panels.
    let mut beta = Vec::new();
    let mut rate = Vec::new();
    let mut torque = Vec::new();
    // Every law its own colour and pattern, the same in all three panels, so NCTC is not
    // hidden under NCTC+I.
    for (i, (name, fell, time, b, r, u)) in columns.iter().enumerate() {
        let line = |y| {
            Series::solid(name.clone(), time, y)
                .stroke(Stroke::nth(i))
                .off_scale(*fell)
        };
        beta.push(line(b));
        rate.push(line(r));
        torque.push(line(u));
    }
    beta.push(Series::solid("reference", &first.time, &reference).stroke(Stroke::Dotted));
    let title = match experiment {
        Experiment::Setpoint => "Setpoint: pendulum from 30° to 0°",
        Experiment::Servo => "Servo: pendulum angle tracks a sine",
    };
    let panels = [
        Panel {
            title: format!("{title}: pendulum angle β"),
            x_label: "t (s)".into(),
            y_label: "β (deg)".into(),
            log_y: false,
            series: beta,
        },
        Panel {
            title: "arm rate dα/dt (drift)".into(),
            x_label: "t (s)".into(),
            y_label: "dα/dt (rad/s)".into(),
            log_y: false,
            series: rate,
        },
        Panel {
            title: "torque".into(),
            x_label: "t (s)".into(),
            y_label: format!("u ({unit})"),
            log_y: false,
            series: torque,
        },
    ];
    draw(path, &panels, 1000, 330)?;
    Ok(())
}

fn rows_of(rows: &[ResultRow], nominal: bool) -> Vec<ResultRow> {
    rows.iter()
        .filter(|r| (r.case == "nominal") == nominal)
        .cloned()
        .collect()
}

/// The arm drift (|mean α̇| over the second half, rad/s) above which a law that holds the
/// pendulum still counts as failing the experiment in the report's summary.
pub const SUMMARY_MAX_ARM_DRIFT: f64 = 0.3;

/// The report summary's line for `experiment`: the best law of the nominal run among those
/// that held the pendulum with the arm still (drift under [`SUMMARY_MAX_ARM_DRIFT`]): the
/// fastest to settle for the setpoint run, the lowest RMS error for the servo run.
pub fn best_law_line(rows: &[ResultRow], experiment: Experiment) -> String {
    let held: Vec<&ResultRow> = rows
        .iter()
        .filter(|r| r.case == "nominal" && r.experiment == experiment)
        .filter(|r| r.metrics.stayed_up && r.metrics.arm_drift.abs() < SUMMARY_MAX_ARM_DRIFT)
        .collect();
    let best = match experiment {
        Experiment::Setpoint => held
            .iter()
            .filter_map(|r| r.metrics.settling_time.map(|t| (t, *r)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(t, r)| format!("{} (settles to |e| < 1° in {t:.2} s)", r.controller.label())),
        Experiment::Servo => held
            .iter()
            .map(|r| (r.metrics.rms_error_deg, *r))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(e, r)| format!("{} (RMS error {e:.2}°)", r.controller.label())),
    };
    format!(
        "Best law, nominal {} run (arm drift of {SUMMARY_MAX_ARM_DRIFT} rad/s or more counts as failing): {}.",
        experiment.name(),
        best.unwrap_or_else(|| "none held the pendulum with the arm still".to_owned())
    )
}

/// Plain-words summary of the nominal rows of one scenario: who fell, who settled fastest,
/// who tracked best, whose arm kept turning.
fn summary(rows: &[ResultRow], experiment: Experiment) -> String {
    let nominal: Vec<&ResultRow> = rows
        .iter()
        .filter(|r| r.case == "nominal" && r.experiment == experiment)
        .collect();
    let names = |f: &dyn Fn(&&ResultRow) -> bool| {
        let v: Vec<&str> = nominal
            .iter()
            .filter(|r| f(r))
            .map(|r| r.controller.label())
            .collect();
        if v.is_empty() {
            "none".to_owned()
        } else {
            v.join(", ")
        }
    };
    let fell = names(&|r| !r.metrics.stayed_up);
    let drifting = names(&|r| r.metrics.stayed_up && r.metrics.arm_drift > 1.0);
    let up: Vec<&&ResultRow> = nominal.iter().filter(|r| r.metrics.stayed_up).collect();
    let fastest = up
        .iter()
        .filter_map(|r| r.metrics.settling_time.map(|t| (t, r.controller.label())))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let tracking = up
        .iter()
        .map(|r| (r.metrics.rms_error_deg, r.controller.label()))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let mut text = format!("**{}** (nominal): fell: {fell}; ", experiment.name());
    if let Some((t, name)) = fastest {
        text.push_str(&format!("fastest to |e| < 1°: {name} ({t:.2} s); "));
    }
    if let Some((rms, name)) = tracking {
        text.push_str(&format!("lowest RMS error: {name} ({rms:.2}°); "));
    }
    text.push_str(&format!(
        "stayed up with the arm drifting (|mean α̇| > 1 rad/s over the second half): {drifting}."
    ));
    text
}

/// The delay study as one table per experiment: each law with 0, 1 and 2 samples of sensor
/// delay, without and with the delay predictor.
fn delay_tables(s: &mut Section, stage: &ControlStage) {
    use super::stage::DELAY_STUDY;
    let has_predictor = stage.delay_rows.iter().any(|r| r.predicted);
    let mut columns: Vec<(u8, bool)> = Vec::new();
    for d in DELAY_STUDY {
        columns.push((d, false));
        if d > 0 && has_predictor {
            columns.push((d, true));
        }
    }
    s.paragraph(
        "Delay: the same controllers with 0, 1 and 2 samples between sensing and the controller \
         seeing the measurement (nominal plant), without and with the delay predictor (the \
         upright identifier run forward over the torques applied since the measurement, on \
         the firmware: `firmware::control::predictor`). Setpoint cells: settling time to 1°, \
         or when the pendulum fell, and the arm drift; servo cells: RMS tracking error.",
    );
    for experiment in Experiment::ALL {
        let mut header = vec!["controller".to_owned()];
        for (d, p) in &columns {
            header.push(if *p {
                format!("{d} + predictor")
            } else {
                format!("{d} sample{}", if *d == 1 { "" } else { "s" })
            });
        }
        let rows: Vec<Vec<String>> = ControllerId::ALL
            .iter()
            .map(|&id| {
                let mut row = vec![id.label().to_owned()];
                for &(d, p) in &columns {
                    let m = stage.delay_rows.iter().find(|r| {
                        r.experiment == experiment
                            && r.controller == id
                            && r.delay == d
                            && r.predicted == p
                    });
                    row.push(m.map_or("-".to_owned(), |r| delay_cell(experiment, &r.metrics)));
                }
                row
            })
            .collect();
        let header: Vec<&str> = header.iter().map(String::as_str).collect();
        s.paragraph(format!("**{}**:", experiment.name()));
        s.table(&header, &rows);
    }
}

/// The robustness rows as one table per experiment: a row per law, a column per case.
fn robustness_pivot(s: &mut Section, rows: &[ResultRow]) {
    let mut cases: Vec<&str> = Vec::new();
    for r in rows.iter().filter(|r| r.case != "nominal") {
        if !cases.contains(&r.case.as_str()) {
            cases.push(&r.case);
        }
    }
    for experiment in Experiment::ALL {
        let mut header = vec!["controller"];
        header.extend(cases.iter().copied());
        let table: Vec<Vec<String>> = ControllerId::ALL
            .iter()
            .map(|&id| {
                let mut row = vec![id.label().to_owned()];
                for case in &cases {
                    let m = rows.iter().find(|r| {
                        r.experiment == experiment && r.controller == id && r.case == *case
                    });
                    row.push(m.map_or("-".to_owned(), |r| delay_cell(experiment, &r.metrics)));
                }
                row
            })
            .collect();
        s.paragraph(format!("**{}**:", experiment.name()));
        s.table(&header, &table);
    }
}

fn delay_cell(experiment: Experiment, m: &super::metrics::Metrics) -> String {
    if !m.stayed_up {
        return format!("falls at {:.2} s", m.time_up);
    }
    match experiment {
        Experiment::Setpoint => format!(
            "{}, drift {:.2}",
            m.settling_time
                .map_or("never settles".to_owned(), |t| format!("{t:.2} s")),
            m.arm_drift
        ),
        Experiment::Servo => format!("{:.2}°", m.rms_error_deg),
    }
}

/// Who wrote the stage's outputs and for which plant: what `deployment.json` records beyond
/// the stage itself.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputContext {
    /// The producer.
    pub producer: Producer,
    /// The plant the experiments ran on.
    pub plant: PlantEntry,
    /// The image format of the plots.
    pub figures: FigureFormat,
}

/// Write the model files, the controller files, `deployment.json` and the plots into `dir`,
/// and return the report section.
pub fn write_control_outputs(
    stage: &ControlStage,
    model: Option<&ModelFile>,
    settings: &super::experiment::ExperimentSettings,
    context: &OutputContext,
    dir: &Path,
    elapsed_s: f64,
) -> Result<Section, ControlReportError> {
    for (name, file) in [
        (super::deploy::N_U_FILE, &stage.n_u_file),
        (super::deploy::N_CR_FILE, &stage.n_cr_file),
    ] {
        let bytes = file.to_bytes().map_err(|e| ControlReportError::Model {
            path: dir.join(name).display().to_string(),
            message: e.to_string(),
        })?;
        write(dir, name, &bytes)?;
    }
    let mut files = Vec::new();
    for id in ControllerId::ALL {
        let file = controller_file(stage, model, id, &context.plant.description)?;
        let bytes = file.to_bytes().map_err(|e| ControlReportError::Model {
            path: controller_file_name(id),
            message: e.to_string(),
        })?;
        write(dir, &controller_file_name(id), &bytes)?;
        let nominal: Vec<NominalResult> = stage
            .rows
            .iter()
            .filter(|r| r.case == "nominal" && r.controller == id)
            .map(|r| NominalResult {
                experiment: r.experiment,
                metrics: r.metrics,
            })
            .collect();
        files.push((id, file, stored_crc(&bytes), nominal));
    }
    let deployment = Deployment::new(
        context.producer.clone(),
        context.plant.clone(),
        *settings,
        &stage.n_u_file,
        &stage.n_cr_file,
        model.filter(|_| stage.set.predictor.is_some()),
        files
            .iter()
            .map(|(id, file, _, nominal)| (*id, file, nominal.clone()))
            .collect(),
    )
    .map_err(|message| ControlReportError::Model {
        path: super::deploy::DEPLOYMENT_FILE.into(),
        message,
    })?;
    deployment
        .write(dir)
        .map_err(|e| ControlReportError::Model {
            path: super::deploy::DEPLOYMENT_FILE.into(),
            message: e.to_string(),
        })?;
    let unit = context.plant.actuation.unit();
    plot_experiment(
        stage,
        Experiment::Setpoint,
        unit,
        &dir.join(context.figures.file("control_setpoint")),
    )?;
    plot_experiment(
        stage,
        Experiment::Servo,
        unit,
        &dir.join(context.figures.file("control_servo")),
    )?;

    let mut s = Section::new("Control: NCTC against PD and LQR");
    let a = &stage.linear.a;
    let b = &stage.linear.b;
    s.paragraph(format!(
        "Linearisation of the identified model about upright (central differences): \
         α̈ = {}·β + {}·α̇ + {}·β̇ + {}·u, β̈ = {}·β + {}·α̇ + {}·β̇ + {}·u; its offset at x = 0, u = 0 \
         (the thesis' non-zero output for zero input) is [{}, {}] rad/s².",
        num(a[(2, 1)]),
        num(a[(2, 2)]),
        num(a[(2, 3)]),
        num(b[2]),
        num(a[(3, 1)]),
        num(a[(3, 2)]),
        num(a[(3, 3)]),
        num(b[3]),
        num(stage.offset[0]),
        num(stage.offset[1]),
    ));
    let k = stage.set.lqr.gains;
    s.paragraph(format!(
        "LQR (zero-order hold at {} s, discrete Riccati iterated to a relative change below 1e-10 in {} \
         iterations): K = [{}, {}, {}, {}] on [α, β, α̇, β̇]; closed-loop spectral radius {:.4} (< 1 asserted). \
         NCTC+LQR-arm: LQR on the feedback-linearised n_CR (input: wanted pendulum acceleration), \
         L0 = {}, L1 = {}, arm gains [{}, {}], spectral radius {:.4}.",
        stage.set.lqr.period, stage.lqr.iterations, num(k[0].into()), num(k[1].into()),
        num(k[2].into()), num(k[3].into()), stage.lqr.spectral_radius,
        num(stage.set.nctc_arm.l0.into()), num(stage.set.nctc_arm.l1.into()),
        num(stage.set.nctc_arm.arm_gains[0].into()), num(stage.set.nctc_arm.arm_gains[1].into()),
        stage.arm_lqr.spectral_radius,
    ));
    let net_row = |name: &str, t: &super::inverse::TrainedInverse| {
        let best = t.report.best();
        vec![
            name.to_owned(),
            format!("{}", t.report.total_epochs()),
            num(best.best_train_loss),
            best.best_validation_loss.map_or("-".into(), num),
            best.stop.to_string(),
            format!(
                "[{}, {}]",
                num(t.net.envelope[0].0),
                num(t.net.envelope[0].1)
            ),
        ]
    };
    s.paragraph(format!(
        "Inverse nets: 5-20-1 tanh, Levenberg–Marquardt, trained on samples drawn from the identified \
         model inside u ∈ [{}, {}] {unit}, α ∈ [{}, {}] rad, β ∈ [{}, {}] rad, α̇ ∈ [{}, {}] rad/s, \
         β̇ ∈ [{}, {}] rad/s. Losses are mean squared errors in normalised output units.",
        num(stage.sample_box[0].0), num(stage.sample_box[0].1), num(stage.sample_box[1].0),
        num(stage.sample_box[1].1), num(stage.sample_box[2].0), num(stage.sample_box[2].1),
        num(stage.sample_box[3].0), num(stage.sample_box[3].1), num(stage.sample_box[4].0),
        num(stage.sample_box[4].1),
    ));
    s.table(
        &[
            "net",
            "epochs",
            "train loss",
            "validation loss",
            "stopped",
            "acceleration input range",
        ],
        &[
            net_row("n_u (u from α̈)", &stage.n_u_training),
            net_row("n_CR (α̈ from β̈)", &stage.n_cr_training),
        ],
    );
    let tuning_rows: Vec<Vec<String>> = ControllerId::ALL
        .iter()
        .filter_map(|id| stage.tuning.iter().find(|t| t.controller == *id))
        .map(|t| {
            vec![
                t.controller.label().to_owned(),
                t.omega
                    .map_or("LQR weights grid".into(), |w| format!("ω_n = {w} rad/s")),
                t.metrics
                    .settling_time
                    .map_or("never".into(), |v| format!("{v:.2}")),
            ]
        })
        .collect();
    s.paragraph(
        "Tuning: each controller gets the same budget, a small grid (natural frequency of the \
         pendulum-error poles with ζ = 0.9 for PD, NCTC and NCTC+I; Q/R weights for the two LQR \
         designs), and keeps the candidate that stays up longest and then settles fastest in the \
         nominal setpoint run on the design model. A run that leaves the design model's \
         training data is scored by the worse of it and the same run on the model's \
         linearisation about upright (outside its data a net extrapolates flat; the \
         linearisation as the physics near upright does).",
    );
    s.table(
        &["controller", "chosen", "nominal setpoint settling (s)"],
        &tuning_rows,
    );
    s.paragraph(format!(
        "Nominal runs (plant: the true Furuta model, RK4; the controller sees it through the CAN sensor and reference frames, as on a node; input limit {} {unit}; control period {} s). Every run is the firmware's closed loop, which `cargo xtask qemu` runs bit for bit on the Cortex-M4 and `cargo xtask hil` on the node over vcan:",
        stage.set.pd.torque_limit, stage.set.pd.period
    ));
    let mut nominal_table = markdown_table(&rows_of(&stage.rows, true), unit);
    // The servo's baseline: not tracking at all (β ≡ 0) has the reference's own RMS.
    if let Some((_, _, trace)) = stage
        .traces
        .iter()
        .find(|(e, _, _)| *e == Experiment::Servo)
    {
        let rms = |from: usize| {
            let part = &trace.reference[from.min(trace.reference.len())..];
            (part.iter().map(|r| r.beta * r.beta).sum::<f64>() / part.len().max(1) as f64)
                .sqrt()
                .to_degrees()
        };
        nominal_table.push_str(&format!(
            "| servo | nominal | baseline: no tracking (β ≡ 0) | - | - | {:.2} | {:.2} | - | - | - | - | - |\n",
            rms(0),
            rms(trace.reference.len() / 2)
        ));
    }
    s.paragraph(nominal_table);
    s.paragraph(
        "The baseline row is the servo error of not tracking at all: a law whose servo RMS \
         error is not below it does not track the sine.",
    );
    s.paragraph(summary(&stage.rows, Experiment::Setpoint));
    s.paragraph(summary(&stage.rows, Experiment::Servo));
    s.paragraph(
        "Controller files: each row of the table is one file in this folder, the controller \
         the node runs after `neurocan deploy --dir OUT --law LAW` (the NCTC laws name the \
         CRCs of the nets above; the node refuses to commit them with other nets):",
    );
    let up = |id: ControllerId, e: Experiment| {
        stage
            .rows
            .iter()
            .find(|r| r.case == "nominal" && r.controller == id && r.experiment == e)
            .map_or("-", |r| if r.metrics.stayed_up { "yes" } else { "falls" })
    };
    let file_rows: Vec<Vec<String>> = files
        .iter()
        .map(|(id, _, crc, _)| {
            vec![
                id.label().to_owned(),
                format!("`{}`", controller_file_name(*id)),
                format!("{crc:#010x}"),
                up(*id, Experiment::Setpoint).to_owned(),
                up(*id, Experiment::Servo).to_owned(),
            ]
        })
        .collect();
    s.table(
        &[
            "controller",
            "file",
            "CRC",
            "setpoint: stays up",
            "servo: stays up",
        ],
        &file_rows,
    );
    let best = stage
        .recoverable
        .iter()
        .filter_map(|(id, a)| a.map(|a| (a, *id)))
        .max_by(|a, b| a.0.total_cmp(&b.0));
    s.paragraph(format!(
        "Largest recoverable angle: the largest initial pendulum angle each law catches the \
         pendulum from and then holds it with the arm still (up the whole run, settled to 1°, \
         |mean α̇| < 0.3 rad/s over the second half), setpoint experiment on the nominal plant \
         at the input limit of {} (5° scan to {}°, then bisection to 0.5°). {}",
        num(settings.torque_limit),
        super::stage::MAX_START_DEG,
        match best {
            Some((a, id)) => format!(
                "The actuator allows at least {a:.1}° (reached by {}).",
                id.label()
            ),
            None => "No law catches the pendulum from 5°.".to_owned(),
        }
    ));
    let angle_rows: Vec<Vec<String>> = stage
        .recoverable
        .iter()
        .map(|(id, a)| {
            vec![
                id.label().to_owned(),
                a.map_or("below 5".to_owned(), |a| format!("{a:.1}")),
            ]
        })
        .collect();
    s.table(
        &["controller", "largest recoverable angle (°)"],
        &angle_rows,
    );
    delay_tables(&mut s, stage);
    s.paragraph(
        "Robustness (pendulum mass with its inertia and both frictions ±20 %, Gaussian sensor \
         noise, one and two samples of measurement delay; gains, nets and predictor unchanged), \
         one cell per law and case as in the delay tables:",
    );
    robustness_pivot(&mut s, &stage.rows);
    s.paragraph(format!(
        "<details><summary>Every robustness run, all metrics</summary>\n\n{}\n\n</details>",
        markdown_table(&rows_of(&stage.rows, false), unit)
    ));
    s.paragraph(format!(
        "Files: n_u.ncan, n_cr.ncan (the inverse nets), controller-*.ncan (the controllers), \
         deployment.json (plant, experiments, CRCs and nominal results for the CAN tools). \
         Stage time {elapsed_s:.1} s."
    ));
    s.figure(
        context.figures.file("control_setpoint"),
        "Setpoint from 30°: pendulum angle, arm rate and torque of every controller (nominal plant).",
    );
    s.figure(
        context.figures.file("control_servo"),
        "Servo: pendulum angle against the sine reference, arm rate and torque (nominal plant).",
    );
    Ok(s)
}
