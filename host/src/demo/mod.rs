//! Demos: each member of the lecture's network family and each robot neurocontroller shown
//! working on the problem the seeds use it for, as a report section with its figures.
//!
//! A demo is one entry of [`DEMOS`]: a name users type (`neurocan demo NAME`), a one-line
//! summary and a function that runs it and returns its report [`Section`]. The function
//! writes its PNGs into [`DemoContext::out_dir`] and links them from the section by file
//! name; with [`DemoContext::quick`] it runs the short version that `cargo xtask train`
//! includes in its report (seconds, not minutes). Every random choice derives from
//! [`DemoContext::seed`], so a demo is reproducible.
//!
//! **Adding a demo**: put the capability in its own module (config, run, report section),
//! give it a `pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError>`, and add one
//! line to [`DEMOS`]. The figures a demo reports are checked by tests against bounds stated
//! independently of the demo's own output.

use std::path::PathBuf;

use thiserror::Error;

use crate::report::Section;

/// Where and how a demo runs.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoContext {
    /// Folder for the demo's PNGs (and any files it writes).
    pub out_dir: PathBuf,
    /// The short version (for `cargo xtask train`).
    pub quick: bool,
    /// Seed of every random choice.
    pub seed: u64,
}

/// Why a demo failed.
#[derive(Debug, Error)]
pub enum DemoError {
    /// A file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The demo could not run; the message names the step and the cause.
    #[error("{0}")]
    Failed(String),
}

/// A demo function.
pub type DemoFn = fn(&DemoContext) -> Result<Section, DemoError>;

/// One demo.
#[derive(Clone, Copy, Debug)]
pub struct Demo {
    /// The name users type.
    pub name: &'static str,
    /// One line for `--help` and listings.
    pub summary: &'static str,
    /// Runs it.
    pub run: DemoFn,
}

/// Every demo, in report order.
pub const DEMOS: &[Demo] = &[
    Demo { name: "kinematics", summary: "rotations, quaternions, DH Jacobian, planar IK: identities against bounds", run: crate::robot::kinematics::demo },
    Demo { name: "learned-ik", summary: "an MLP learns the 2-link arm's inverse kinematics; error map over the workspace", run: crate::robot::learned_ik::demo },
    Demo { name: "adaptive-ik", summary: "differential inverse statics (q, x, x') -> q' adapting on the firmware to a 10 % longer link", run: crate::robot::adaptive_ik::demo },
    Demo { name: "head", summary: "3-DOF neck: 20-unit IK net and feedback-error learning against a walking trunk", run: crate::robot::head::demo },
    Demo { name: "plan", summary: "RRT-Connect and PRM + A* in the 2-link arm's configuration space", run: crate::robot::plan::demo },
    Demo { name: "dmp", summary: "movement primitives: planned path, phase stopping, goal filter, rhythmic with discrete start", run: crate::robot::dmp::demo },
    Demo { name: "chain", summary: "plan -> primitive -> firmware rollout -> learned IK -> joint references", run: crate::robot::chain::demo },
    Demo {
        name: "perceptron",
        summary: "Rosenblatt's rule: a separable set and XOR, host and device",
        run: crate::family::perceptron::demo,
    },
    Demo {
        name: "lms-predictor",
        summary: "online 10-step signal predictor, NLMS neuron learning on the device",
        run: crate::family::predictor::demo,
    },
    Demo {
        name: "rbf",
        summary: "RBF net (k-means, widths, least squares); MLP comparison on Appendix E",
        run: crate::family::rbf::demo,
    },
    Demo {
        name: "esn",
        summary: "echo state network (5-75, radius 0.7) on Mackey-Glass, NRMSE per horizon",
        run: crate::family::esn::demo,
    },
    Demo {
        name: "competitive",
        summary: "winner-take-all learning on the uniform square, host and device",
        run: crate::family::competitive::demo,
    },
    Demo {
        name: "som",
        summary: "Kohonen maps 1-D and 2-D: quantisation and topographic error",
        run: crate::family::som::demo,
    },
    Demo {
        name: "gng",
        summary: "growing neural gas learning a ring and a square, host and device",
        run: crate::family::gng::demo,
    },
    Demo {
        name: "backprop",
        summary: "back-propagation with momentum: XOR and a sine",
        run: crate::family::backprop::demo,
    },
];

/// The demo called `name`.
pub fn find(name: &str) -> Option<&'static Demo> {
    DEMOS.iter().find(|d| d.name == name)
}

/// The `demos` stage of `neurocan train` (see `crate::pipeline`): every demo, quick unless
/// the config's `[demos]` table says `quick = false`, into the run's output folder (a demo
/// names its files `demo-NAME-*.png`, so they never collide with the other stages').
///
/// ```toml
/// [demos]
/// enabled = true   # run the demos in `neurocan train`
/// quick = true     # the short version of each
/// ```
pub fn pipeline_stage(
    ctx: &mut crate::pipeline::Context,
) -> Result<(), crate::pipeline::PipelineError> {
    use serde::Deserialize;
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields, default)]
    struct DemosConfig {
        enabled: bool,
        quick: bool,
    }
    impl Default for DemosConfig {
        fn default() -> Self {
            Self {
                enabled: true,
                quick: true,
            }
        }
    }
    let stage_error = |message: String| crate::pipeline::PipelineError::Stage {
        stage: "demos",
        message,
    };
    let config = DemosConfig::deserialize(toml::Value::Table(ctx.config.demos.clone()))
        .map_err(|e| stage_error(format!("[demos]: {e}")))?;
    if !config.enabled || DEMOS.is_empty() {
        return Ok(());
    }
    let demo_ctx = DemoContext {
        out_dir: ctx.out_dir.clone(),
        quick: config.quick,
        seed: ctx.config.seed,
    };
    let bar = ctx.progress_bar(DEMOS.len() as u64);
    bar.set_prefix("demos");
    for d in DEMOS {
        bar.set_message(d.name);
        let section = (d.run)(&demo_ctx).map_err(|e| stage_error(format!("{}: {e}", d.name)))?;
        ctx.report.push(section);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(())
}
