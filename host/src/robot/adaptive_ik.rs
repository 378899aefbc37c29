//! Differential (adaptive) inverse statics of the planar 3-link arm, after the lecture: a
//! net learns `(q_i, x_i, x_{i+1}) → q_{i+1}` with the Jacobian's generalised inverse as the
//! teacher, tracks a path with it, and adapts on the firmware when the arm's second link is
//! 10 % longer than the one it was trained for.
//!
//! Samples: `q_i` uniform over the path's joint envelope widened by a margin, a requested
//! tip step `δx` of random direction and length up to [`AdaptiveIkConfig::max_tip_step`],
//! the teacher's step `δq = J⁺(q_i) δx` (the minimum-norm solution of the lecture's eq. II,
//! `z = 0` in its null-space term), kept if `|δq|∞ < ε` (the lecture's 5–10 % of the
//! joint range), and the tip positions `x_i = f(q_i)`, `x_{i+1} = f(q_i + δq)` from the direct
//! model, so every sample is exact for the nominal arm. The 3-link arm is redundant for a
//! position target (2 equations, 3 joints): the generalised inverse picks one of the
//! infinitely many solutions.
//!
//! The tracking runs the firmware's `robot::differential_ik::track` (the loop the QEMU
//! image runs): each move's target is the next point of [`TRACK_PATH`], the input the
//! measured tip, the error the distance between where the tip went and the target.

use std::time::Duration;

use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};
use neurocan_firmware::nn::Mlp;
use neurocan_firmware::robot::differential_ik::{self, DifferentialIk, TrackStep};
use neurocan_firmware::robot::trace::{self, ADAPTATION};
use neurocan_shared::kinematics::planar::{right_pseudo_inverse, ThreeLink};
use neurocan_shared::model::ModelFile;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{AdaptiveIkConfig, ADAPTIVE_HIDDEN, CHANGED_LINKS, NOMINAL_LINKS, TRACK_PATH};
use super::plot::{self, Line, Scene};
use super::{failure, firmware_mlp, train_split, write_model, Spread};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self as chart, Panel, Series};
use crate::report::{num, Section};
use crate::train::{Samples, TrainReport};

/// The firmware's differential net.
pub type DifferentialNet = Mlp<7, ADAPTIVE_HIDDEN, 3>;

/// Damping of the teacher's pseudo-inverse (m): negligible away from singularities.
const TEACHER_DAMPING: f64 = 1e-3;

fn three_link(links: [f64; 3]) -> ThreeLink {
    ThreeLink::new(links[0], links[1], links[2]).expect("the arm constants are positive")
}

/// The arm the net is trained for.
pub fn nominal_arm() -> ThreeLink {
    three_link(NOMINAL_LINKS)
}

/// The arm it then drives.
pub fn changed_arm() -> ThreeLink {
    three_link(CHANGED_LINKS)
}

/// The teacher's joint step for a tip step `dx` at `q`: `J⁺ dx + (I − J⁺J) k (q_rest − q)`,
/// the lecture's particular solution plus a null-space term `z` that pulls the redundant
/// joint towards the rest posture (`None` at a singular Jacobian).
pub fn teacher_delta(
    arm: &ThreeLink,
    q: &Vector3<f64>,
    dx: &Vector2<f64>,
    rest: &Vector3<f64>,
    null_space_gain: f64,
) -> Option<Vector3<f64>> {
    let j = arm.position_jacobian(q);
    let pinv = right_pseudo_inverse(&j, TEACHER_DAMPING)?;
    let null = Matrix3::identity() - pinv * j;
    Some(pinv * dx + null * (rest - q) * null_space_gain)
}

/// The teacher's move from `q` towards `target` on `arm` (from the tip it measures there).
pub fn teacher_step(
    arm: &ThreeLink,
    model: &ThreeLink,
    q: &Vector3<f64>,
    target: &Vector2<f64>,
    rest: &Vector3<f64>,
    null_space_gain: f64,
) -> Vector3<f64> {
    let dx = target - arm.forward(q);
    q + teacher_delta(model, q, &dx, rest, null_space_gain).unwrap_or_else(Vector3::zeros)
}

/// The rest posture of the null-space term: the path's start configuration.
pub fn rest_posture() -> Result<Vector3<f64>, DemoError> {
    trace::track_start().map_err(|e| failure("adaptive-ik: start", e))
}

/// The joints' range over one lap of the path under the teacher, widened by `margin`.
pub fn joint_envelope(config: &AdaptiveIkConfig) -> Result<[(f64, f64); 3], DemoError> {
    let arm = nominal_arm();
    let rest = rest_posture()?;
    let mut q = rest;
    let mut envelope = [(f64::INFINITY, f64::NEG_INFINITY); 3];
    for k in 0..=TRACK_PATH.points {
        for (range, v) in envelope.iter_mut().zip(q.iter()) {
            *range = (range.0.min(*v), range.1.max(*v));
        }
        let target = TRACK_PATH.target(k + 1);
        q = teacher_step(&arm, &arm, &q, &target, &rest, config.null_space_gain);
    }
    let margin = config.joint_margin;
    Ok(envelope.map(|(lo, hi)| (lo - margin, hi + margin)))
}

/// `config.samples` training samples over `envelope` (see the module doc).
pub fn samples(
    arm: &ThreeLink,
    envelope: &[(f64, f64); 3],
    rest: &Vector3<f64>,
    config: &AdaptiveIkConfig,
    rng: &mut ChaCha8Rng,
) -> Samples {
    let mut inputs = DMatrix::zeros(config.samples, 7);
    let mut targets = DMatrix::zeros(config.samples, 3);
    let mut k = 0;
    while k < config.samples {
        let q = Vector3::from_fn(|i, _| rng.random_range(envelope[i].0..=envelope[i].1));
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let length = rng.random_range(0.0..config.max_tip_step);
        let dx = Vector2::new(angle.cos(), angle.sin()) * length;
        let Some(dq) = teacher_delta(arm, &q, &dx, rest, config.null_space_gain) else {
            continue;
        };
        if dq.amax() >= config.max_joint_step {
            continue;
        }
        let next = q + dq;
        let (x, x_next) = (arm.forward(&q), arm.forward(&next));
        let row = [q[0], q[1], q[2], x[0], x[1], x_next[0], x_next[1]];
        inputs.row_mut(k).copy_from_slice(&row);
        targets.row_mut(k).copy_from_slice(next.as_slice());
        k += 1;
    }
    Samples { inputs, targets }
}

/// The trained differential net.
#[derive(Clone, Debug)]
pub struct TrainedNet {
    /// Its model file.
    pub model: ModelFile,
    /// The trainer's report.
    pub report: TrainReport,
    /// Training time.
    pub time: Duration,
    /// The joint envelope the samples covered.
    pub envelope: [(f64, f64); 3],
}

/// Train the 7-H-3 net as `config` says.
pub fn train_net(config: &AdaptiveIkConfig, seed: u64) -> Result<TrainedNet, DemoError> {
    let arm = nominal_arm();
    let envelope = joint_envelope(config)?;
    let rest = rest_posture()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let all = samples(&arm, &envelope, &rest, config, &mut rng);
    let trained = train_split(
        "adaptive-ik",
        &all,
        config.validation_share,
        ADAPTIVE_HIDDEN,
        config.max_epochs,
        config.restarts,
        seed,
    )?;
    let model = trained.net.to_model_file(
        "differential-ik-3link",
        &format!(
            "(q_i, x_i, x_i+1) -> q_i+1 of the planar 3-link arm l = {NOMINAL_LINKS:?} m; \
             teacher J+ (damping {TEACHER_DAMPING}), {} samples, tip steps < {} m, joint steps \
             < {} rad; Levenberg-Marquardt, seed {seed}",
            config.samples, config.max_tip_step, config.max_joint_step
        ),
    );
    Ok(TrainedNet {
        model,
        report: trained.report,
        time: trained.time,
        envelope,
    })
}

/// One lap's tracking errors (m).
pub fn lap_errors(steps: &[TrackStep], lap: usize) -> Vec<f64> {
    let per_lap = TRACK_PATH.points as usize;
    steps
        .iter()
        .skip(lap * per_lap)
        .take(per_lap)
        .map(|s| s.error)
        .collect()
}

/// Track `laps` laps of [`TRACK_PATH`] on `arm` from the scenario's start.
pub fn track(
    ik: &mut DifferentialIk<ADAPTIVE_HIDDEN>,
    arm: &ThreeLink,
    laps: u32,
    adapt: bool,
) -> Result<Vec<TrackStep>, DemoError> {
    let start = trace::track_start().map_err(|e| failure("adaptive-ik: start", e))?;
    let mut steps = Vec::new();
    differential_ik::track(
        ik,
        arm,
        &TRACK_PATH,
        start,
        laps * TRACK_PATH.points,
        adapt,
        |s| steps.push(*s),
    );
    Ok(steps)
}

/// The teacher's errors over one lap of `arm`: it measures the real tip and steps with the
/// nominal arm's Jacobian.
pub fn teacher_errors(arm: &ThreeLink, config: &AdaptiveIkConfig) -> Result<Vec<f64>, DemoError> {
    let model = nominal_arm();
    let rest = rest_posture()?;
    let mut q = rest;
    let mut errors = Vec::new();
    for k in 0..TRACK_PATH.points {
        let target = TRACK_PATH.target(k + 1);
        q = teacher_step(arm, &model, &q, &target, &rest, config.null_space_gain);
        errors.push((arm.forward(&q) - target).norm());
    }
    Ok(errors)
}

/// What [`run`] measured (errors in metres).
#[derive(Clone, Debug)]
pub struct AdaptiveIk {
    /// The trained net.
    pub trained: TrainedNet,
    /// One lap on the nominal arm, no adaptation.
    pub nominal: Spread,
    /// One lap on the changed arm before any adaptation.
    pub before: Spread,
    /// Each lap on the changed arm while adapting after every move.
    pub adapting: Vec<Spread>,
    /// One more lap with the adapted net frozen.
    pub after: Spread,
    /// The generalised-inverse teacher on the nominal and on the changed arm.
    pub teacher: (Spread, Spread),
    /// Every move of the unadapted lap and of the adapting laps.
    pub moves: (Vec<TrackStep>, Vec<TrackStep>),
}

/// Train, track, change the arm, adapt.
pub fn run(config: &AdaptiveIkConfig, seed: u64) -> Result<AdaptiveIk, DemoError> {
    let trained = train_net(config, seed)?;
    run_with(config, trained)
}

/// [`run`] with an already trained net.
pub fn run_with(config: &AdaptiveIkConfig, trained: TrainedNet) -> Result<AdaptiveIk, DemoError> {
    let net: DifferentialNet =
        firmware_mlp(&trained.model).map_err(|e| failure("adaptive-ik: firmware net", e))?;
    let fresh = || DifferentialIk::new(net.clone(), ADAPTATION);
    let nominal = track(&mut fresh(), &nominal_arm(), 1, false)?;
    let before = track(&mut fresh(), &changed_arm(), 1, false)?;
    let mut learning = fresh();
    let adapting = track(&mut learning, &changed_arm(), config.laps, true)?;
    let after = track(&mut learning, &changed_arm(), 1, false)?;
    let spread = |steps: &[TrackStep], lap| Spread::of(&lap_errors(steps, lap));
    Ok(AdaptiveIk {
        nominal: spread(&nominal, 0),
        before: spread(&before, 0),
        adapting: (0..config.laps as usize)
            .map(|lap| spread(&adapting, lap))
            .collect(),
        after: spread(&after, 0),
        teacher: (
            Spread::of(&teacher_errors(&nominal_arm(), config)?),
            Spread::of(&teacher_errors(&changed_arm(), config)?),
        ),
        trained,
        moves: (before, adapting),
    })
}

/// `neurocan demo adaptive-ik`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = AdaptiveIkConfig::new(ctx.quick);
    let result = run(&config, ctx.seed)?;
    write_model(&ctx.out_dir, "demo-adaptive-ik.ncan", &result.trained.model)?;
    let (before, adapting) = &result.moves;
    let moves_mm = |steps: &[TrackStep]| steps.iter().map(|s| s.error * 1e3).collect::<Vec<_>>();
    let index = |steps: &[TrackStep]| {
        steps
            .iter()
            .map(|s| f64::from(s.step + 1))
            .collect::<Vec<_>>()
    };
    let (bx, by) = (index(before), moves_mm(before));
    let (ax, ay) = (index(adapting), moves_mm(adapting));
    let errors_file = "demo-adaptive-ik-error.png";
    chart::draw(
        &ctx.out_dir.join(errors_file),
        &[Panel {
            title: "Tracking error on the arm with a 10 % longer second link".into(),
            x_label: "move".into(),
            y_label: "error (mm)".into(),
            log_y: true,
            series: vec![
                Series::solid("adapting after every move", &ax, &ay),
                Series::dashed("no adaptation (first lap)", &bx, &by),
            ],
        }],
        900,
        360,
    )
    .map_err(|e| failure("adaptive-ik: plot", e))?;
    let per_lap = TRACK_PATH.points as usize;
    let points = |steps: &[TrackStep]| -> Vec<(f64, f64)> {
        steps
            .iter()
            .map(|s| (f64::from(s.reached[0]), f64::from(s.reached[1])))
            .collect()
    };
    let targets: Vec<(f64, f64)> = (0..=TRACK_PATH.points)
        .map(|k| {
            let t = TRACK_PATH.target(k);
            (t[0], t[1])
        })
        .collect();
    let first = points(before);
    let last = points(&adapting[adapting.len().saturating_sub(per_lap)..]);
    let path_file = "demo-adaptive-ik-path.png";
    let c = TRACK_PATH.centre;
    let r = TRACK_PATH.radius * 1.3;
    plot::draw(
        &ctx.out_dir.join(path_file),
        &[Scene {
            title: "Tip on the changed arm: before and after adaptation".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            x: (c[0] - r, c[0] + r),
            y: (c[1] - r, c[1] + r),
            grid: None,
            discs: Vec::new(),
            lines: vec![
                Line {
                    label: "targets".into(),
                    points: &targets,
                    colour: 0,
                    dots: false,
                },
                Line {
                    label: "before".into(),
                    points: &first,
                    colour: 2,
                    dots: true,
                },
                Line {
                    label: format!("lap {} adapting", config.laps),
                    points: &last,
                    colour: 3,
                    dots: true,
                },
            ],
        }],
        640,
        600,
    )
    .map_err(|e| failure("adaptive-ik: plot", e))?;
    let row = |name: String, s: &Spread| {
        vec![name, num(s.mean * 1e3), num(s.rms * 1e3), num(s.max * 1e3)]
    };
    let mut rows = vec![
        row("nominal arm, trained net".into(), &result.nominal),
        row("changed arm, before adaptation".into(), &result.before),
    ];
    for (lap, s) in result.adapting.iter().enumerate() {
        if lap == 0 || lap + 1 == result.adapting.len() {
            rows.push(row(format!("changed arm, adapting, lap {}", lap + 1), s));
        }
    }
    rows.push(row("changed arm, adapted net frozen".into(), &result.after));
    rows.push(row(
        "teacher J⁺ (nominal model), nominal arm".into(),
        &result.teacher.0,
    ));
    rows.push(row(
        "teacher J⁺ (nominal model), changed arm".into(),
        &result.teacher.1,
    ));
    let best = result.trained.report.best();
    let mut section = Section::new("Robot: adaptive inverse kinematics");
    section
        .paragraph(format!(
            "A planar 3-link arm (links {NOMINAL_LINKS:?} m) tracks a circle of {} cm radius \
             ({} targets per lap, {:.1} mm apart) with a 7-{ADAPTIVE_HIDDEN}-3 net \
             `(q_i, x_i, x_{{i+1}}) -> q_{{i+1}}`, trained on {} samples with the Jacobian's \
             generalised inverse as the teacher ({} epochs, {}, {:.2} s). Then the second link \
             is 10 % longer ({CHANGED_LINKS:?} m) and the firmware adapts the net after every \
             move with one back-propagation step (rate {}) on the move it just made, \
             `(q_i, x_i, x̃_{{i+1}}) -> q_{{i+1}}` with the tip x̃ where it actually went, for {} \
             laps.",
            TRACK_PATH.radius * 100.0,
            TRACK_PATH.points,
            TRACK_PATH.radius * std::f64::consts::TAU / f64::from(TRACK_PATH.points) * 1e3,
            config.samples,
            best.history.len().saturating_sub(1),
            best.stop,
            result.trained.time.as_secs_f64(),
            ADAPTATION.rate,
            config.laps
        ))
        .table(&["run", "mean [mm]", "RMS [mm]", "max [mm]"], &rows)
        .figure(
            errors_file,
            "Tracking error per move before and while adapting",
        )
        .figure(path_file, "The tip's path on the changed arm");
    Ok(section)
}
