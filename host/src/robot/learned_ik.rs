//! Learned inverse kinematics of the planar 2-link arm (the lecture's recipe): a data set of
//! `<joint positions, end-effector positions>` from forward kinematics over the joint box,
//! an MLP trained on the inverse map `x → q`, and its accuracy over a test grid of the
//! workspace, measured through the firmware's `f32` net.
//!
//! The error at a test point `x` is `‖FK(net(x)) − x‖`, the distance by which the arm misses
//! the target when it moves to the net's joints: what a user of the net sees (a joint
//! error alone would weigh both joints alike although the first moves the tip further).
//! Test points are the cells of a grid over the workspace's bounding box whose closed-form
//! elbow-down inverse lies in the joint box; the others are outside the learned map.

use std::time::Duration;

use nalgebra::{DMatrix, Vector2};
use neurocan_firmware::nn::Mlp;
use neurocan_shared::kinematics::planar::{Elbow, TwoLink};
use neurocan_shared::model::ModelFile;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{ArmConfig, LearnedIkConfig, ARM, LEARNED_IK_HIDDEN};
use super::plot::{self, Grid, Line, Scene};
use super::{failure, firmware_mlp, train_split, write_model, Spread};
use crate::demo::{DemoContext, DemoError};
use crate::report::{num, Section};
use crate::train::{Samples, TrainReport};

/// The firmware net of the learned inverse kinematics.
pub type InverseNet = Mlp<2, LEARNED_IK_HIDDEN, 2>;

/// The arm of [`ARM`].
pub fn arm() -> TwoLink {
    TwoLink::new(ARM.links[0], ARM.links[1]).expect("ARM's link lengths are positive constants")
}

/// `count` samples uniformly over the joint box: inputs the tip `x`, targets the joints `q`.
pub fn samples(arm: &TwoLink, box_: &ArmConfig, count: usize, rng: &mut ChaCha8Rng) -> Samples {
    let mut inputs = DMatrix::zeros(count, 2);
    let mut targets = DMatrix::zeros(count, 2);
    for k in 0..count {
        let q = Vector2::new(
            rng.random_range(box_.q1.0..=box_.q1.1),
            rng.random_range(box_.q2.0..=box_.q2.1),
        );
        let x = arm.forward(&q);
        inputs.row_mut(k).copy_from_slice(x.as_slice());
        targets.row_mut(k).copy_from_slice(q.as_slice());
    }
    Samples { inputs, targets }
}

/// The error map over the test grid.
#[derive(Clone, Debug)]
pub struct ErrorMap {
    /// x range of the grid (m).
    pub x: (f64, f64),
    /// y range of the grid (m).
    pub y: (f64, f64),
    /// Cells per axis.
    pub cells: usize,
    /// Tip error per cell (m), NaN outside the learned workspace; row 0 at the bottom.
    pub errors: Vec<f64>,
}

impl ErrorMap {
    /// The finite errors.
    pub fn tested(&self) -> Vec<f64> {
        self.errors
            .iter()
            .copied()
            .filter(|e| e.is_finite())
            .collect()
    }
}

/// Evaluate `net` at the centre of every cell of a `cells × cells` grid over the
/// workspace's bounding box (from the joint box).
pub fn error_map(net: &InverseNet, arm: &TwoLink, box_: &ArmConfig, cells: usize) -> ErrorMap {
    let (lo, hi) = workspace_bounds(arm, box_);
    let cells = cells.max(1);
    let step = (hi - lo) / cells as f64;
    let mut errors = Vec::with_capacity(cells * cells);
    for row in 0..cells {
        for column in 0..cells {
            let x = lo
                + Vector2::new(
                    (column as f64 + 0.5) * step[0],
                    (row as f64 + 0.5) * step[1],
                );
            let inside = arm
                .inverse(&x, Elbow::Down)
                .map(|q| box_.contains(&q))
                .unwrap_or(false);
            let error = if inside {
                let q = net.predict(&x.map(|v| v as f32)).map(f64::from);
                (arm.forward(&q) - x).norm()
            } else {
                f64::NAN
            };
            errors.push(error);
        }
    }
    ErrorMap {
        x: (lo[0], hi[0]),
        y: (lo[1], hi[1]),
        cells,
        errors,
    }
}

/// Bounding box of the tip over the joint box (from a dense scan of it).
pub fn workspace_bounds(arm: &TwoLink, box_: &ArmConfig) -> (Vector2<f64>, Vector2<f64>) {
    let (origin, size) = box_.origin_and_size();
    let mut lo = Vector2::repeat(f64::INFINITY);
    let mut hi = Vector2::repeat(f64::NEG_INFINITY);
    for i in 0..=100 {
        for k in 0..=100 {
            let q =
                origin + size.component_mul(&(Vector2::new(f64::from(i), f64::from(k)) / 100.0));
            let x = arm.forward(&q);
            lo = lo.inf(&x);
            hi = hi.sup(&x);
        }
    }
    (lo, hi)
}

/// What [`run`] measured.
#[derive(Clone, Debug)]
pub struct LearnedIk {
    /// The trained net's model file.
    pub model: ModelFile,
    /// The firmware net built from it.
    pub net: InverseNet,
    /// The trainer's report.
    pub report: TrainReport,
    /// Errors over the test grid.
    pub map: ErrorMap,
    /// Their spread (m).
    pub spread: Spread,
    /// Training samples and validation samples.
    pub sample_counts: (usize, usize),
    /// Training time.
    pub training_time: Duration,
}

/// Train the inverse net as `config` says and measure it.
pub fn run(config: &LearnedIkConfig, seed: u64) -> Result<LearnedIk, DemoError> {
    let arm = arm();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let all = samples(&arm, &ARM, config.samples, &mut rng);
    let trained = train_split(
        "learned-ik",
        &all,
        config.validation_share,
        LEARNED_IK_HIDDEN,
        config.max_epochs,
        config.restarts,
        seed,
    )?;
    let validation_count = ((config.samples as f64) * config.validation_share).round() as usize;
    let train_count = config.samples - validation_count;
    let model = trained.net.to_model_file(
        "learned-ik-2link",
        &format!(
            "inverse kinematics x -> q of the planar arm l = {:?} m, elbow down, q1 in {:?}, \
             q2 in {:?}; {} samples from forward kinematics, Levenberg-Marquardt, seed {seed}",
            ARM.links, ARM.q1, ARM.q2, config.samples
        ),
    );
    let firmware: InverseNet =
        firmware_mlp(&model).map_err(|e| failure("learned-ik: firmware net", e))?;
    let map = error_map(&firmware, &arm, &ARM, config.grid);
    let spread = Spread::of(&map.tested());
    Ok(LearnedIk {
        model,
        net: firmware,
        report: trained.report,
        map,
        spread,
        sample_counts: (train_count, validation_count),
        training_time: trained.time,
    })
}

/// `neurocan demo learned-ik`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = LearnedIkConfig::new(ctx.quick);
    let result = run(&config, ctx.seed)?;
    write_model(&ctx.out_dir, "demo-learned-ik.ncan", &result.model)?;
    let file = "demo-learned-ik-error.png";
    let map_mm: Vec<f64> = result.map.errors.iter().map(|e| e * 1e3).collect();
    let p95 = result.spread.p95 * 1e3;
    let arm = arm();
    let boundary: Vec<(f64, f64)> = box_outline(&ARM)
        .iter()
        .map(|q| {
            let x = arm.forward(q);
            (x[0], x[1])
        })
        .collect();
    plot::draw(
        &ctx.out_dir.join(file),
        &[Scene {
            title: "Learned IK: tip error over the workspace".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            x: result.map.x,
            y: result.map.y,
            grid: Some(Grid {
                x: result.map.x,
                y: result.map.y,
                columns: result.map.cells,
                values: &map_mm,
                max: (2.0 * p95).max(1e-3),
                label: "error [mm]".into(),
            }),
            discs: Vec::new(),
            lines: vec![Line {
                label: "joint box boundary".into(),
                points: &boundary,
                colour: 0,
                dots: false,
            }],
        }],
        720,
        640,
    )
    .map_err(|e| failure("learned-ik: plot", e))?;
    let s = result.spread;
    let best = result.report.best();
    let mut section = Section::new("Robot: learned inverse kinematics");
    section
        .paragraph(format!(
            "A planar 2-link arm (links {} m and {} m, q1 in [{}, {}] rad, q2 in [{}, {}] rad, \
             elbow down). {} samples `<q, x>` from forward kinematics, split 70:30 into \
             training ({}) and early-stopping validation ({}), train a 2-{}-2 tanh MLP `x -> q` \
             with Levenberg-Marquardt ({} epochs, {}, {:.2} s). The error is the distance by \
             which the arm misses each target of a {}×{} grid over the workspace when it moves \
             to the firmware net's joints (f32); {} grid points lie in the learned workspace.",
            ARM.links[0],
            ARM.links[1],
            ARM.q1.0,
            ARM.q1.1,
            ARM.q2.0,
            ARM.q2.1,
            config.samples,
            result.sample_counts.0,
            result.sample_counts.1,
            LEARNED_IK_HIDDEN,
            best.history.len().saturating_sub(1),
            best.stop,
            result.training_time.as_secs_f64(),
            config.grid,
            config.grid,
            result.map.tested().len(),
        ))
        .table(
            &[
                "mean [mm]",
                "95th percentile [mm]",
                "max [mm]",
                "validation loss",
            ],
            &[vec![
                num(s.mean * 1e3),
                num(s.p95 * 1e3),
                num(s.max * 1e3),
                num(best.best_validation_loss.unwrap_or(f64::NAN)),
            ]],
        )
        .paragraph(
            "The lecture's soft 6-DOF arm reached 5.58 mm mean position error with a learned \
             inverse; the errors here grow towards the edges of the joint box, where the \
             inverse map bends fastest (near the stretched and folded arm).",
        )
        .figure(
            file,
            "Tip error of the learned inverse kinematics over the workspace",
        );
    Ok(section)
}

/// The joint box's boundary as a closed polyline in joint space.
fn box_outline(box_: &ArmConfig) -> Vec<Vector2<f64>> {
    let (o, s) = box_.origin_and_size();
    let mut outline = Vec::new();
    for k in 0..=50 {
        outline.push(o + Vector2::new(s[0] * f64::from(k) / 50.0, 0.0));
    }
    for k in 0..=50 {
        outline.push(o + Vector2::new(s[0], s[1] * f64::from(k) / 50.0));
    }
    for k in 0..=50 {
        outline.push(o + Vector2::new(s[0] * (1.0 - f64::from(k) / 50.0), s[1]));
    }
    for k in 0..=50 {
        outline.push(o + Vector2::new(0.0, s[1] * (1.0 - f64::from(k) / 50.0)));
    }
    outline
}
