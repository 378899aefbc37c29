//! Head stabilisation in walking, after the lecture's model: a feedback-error-learning (FEL)
//! controller computes the head orientation relative to the trunk that keeps the head level,
//! and a net with one hidden layer of 20 units maps that orientation `(roll, pitch, yaw)` to
//! the three neck joints.
//!
//! The neck is a pitch joint, a roll joint and a yaw joint from the trunk up:
//! `R_neck(θ) = Ry(θ1) · Rx(θ2) · Rz(θ3)`; the head's orientation relative to the trunk is
//! expressed as roll-pitch-yaw (z-y′-x″) angles, another axis order than the joints', so
//! the inverse is a nonlinear map the net learns from forward kinematics. The head's world
//! orientation is `R_trunk · R_neck`; the reference is level and straight ahead (`I`).
//!
//! The walking trunk swings in roll once per gait cycle and in pitch twice (one per step),
//! with a fourth-harmonic pitch component and a little yaw: the lecture's trunk moved about
//! 15° peak to peak in pitch and 8° in roll. The amplitudes vary from stride to stride and
//! the vestibular signal is noisy, so the walk is not exactly periodic. Each neck joint follows its command through a
//! first-order servo lag; the vestibular measurement of the head reaches the controller
//! [`HeadConfig::sensor_delay`] periods late.
//!
//! The controller (Kawato's FEL): the feedback command `u_fb = −K e` (from the delayed head
//! error `e`, as roll-pitch-yaw angles) plus a feedforward `u_ff = W φ(p)` linear in
//! features of the gait phase `p` (a constant and `sin kp, cos kp` for
//! `k = 1..=`[`HeadConfig::harmonics`]). The feedback command is the learning signal:
//! `Ẇ = η u_fb φᵀ`. Learning stops when the feedback has nothing left to do, i.e. when the
//! feedforward anticipates the trunk (through the lag and the delay, which a function of
//! the phase can). The figure of merit is the lecture's: the head's peak-to-peak
//! orientation over a gait cycle.

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::{DMatrix, DVector, Rotation3, Vector3};
use neurocan_firmware::nn::Mlp;
use neurocan_shared::kinematics::rotation::{rot_x, rot_y, rot_z, RollPitchYaw};
use neurocan_shared::model::ModelFile;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{HeadConfig, HEAD_HIDDEN};
use super::{failure, firmware_mlp, train_split, write_model};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self as chart, Panel, Series};
use crate::report::{num, Section};
use crate::train::{Samples, TrainReport};

/// The firmware net of the neck's inverse kinematics.
pub type NeckNet = Mlp<3, HEAD_HIDDEN, 3>;

/// `R_neck(θ) = Ry(θ1) · Rx(θ2) · Rz(θ3)`.
pub fn neck(theta: &Vector3<f64>) -> Rotation3<f64> {
    rot_y(theta[0]) * rot_x(theta[1]) * rot_z(theta[2])
}

/// Roll, pitch, yaw of `r` as a vector.
pub fn rpy(r: &Rotation3<f64>) -> Vector3<f64> {
    let a = RollPitchYaw::from_rotation(r).angles;
    Vector3::new(a.roll, a.pitch, a.yaw)
}

/// The rotation of roll, pitch, yaw `o`.
pub fn from_rpy(o: &Vector3<f64>) -> Rotation3<f64> {
    RollPitchYaw {
        roll: o[0],
        pitch: o[1],
        yaw: o[2],
    }
    .to_rotation()
}

/// Training samples of the inverse: joints uniform within the limits, inputs the head's
/// roll-pitch-yaw relative to the trunk, targets the joints.
pub fn samples(config: &HeadConfig, rng: &mut ChaCha8Rng) -> Samples {
    let mut inputs = DMatrix::zeros(config.samples, 3);
    let mut targets = DMatrix::zeros(config.samples, 3);
    for k in 0..config.samples {
        let theta = Vector3::from_fn(|i, _| {
            let limit = config.joint_limits[i];
            rng.random_range(-limit..=limit)
        });
        inputs
            .row_mut(k)
            .copy_from_slice(rpy(&neck(&theta)).as_slice());
        targets.row_mut(k).copy_from_slice(theta.as_slice());
    }
    Samples { inputs, targets }
}

/// The trained neck net.
#[derive(Clone, Debug)]
pub struct TrainedNeck {
    /// Its model file.
    pub model: ModelFile,
    /// The trainer's report.
    pub report: TrainReport,
    /// Training time.
    pub time: Duration,
    /// Largest orientation error of the firmware net over the validation samples (rad).
    pub max_error: f64,
}

/// Train the 3-20-3 net.
pub fn train_net(config: &HeadConfig, seed: u64) -> Result<TrainedNeck, DemoError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let all = samples(config, &mut rng);
    const VALIDATION_SHARE: f64 = 0.3;
    let trained = train_split(
        "head",
        &all,
        VALIDATION_SHARE,
        HEAD_HIDDEN,
        config.max_epochs,
        1,
        seed,
    )?;
    let validation = ((config.samples as f64) * VALIDATION_SHARE).round() as usize;
    let held_out = all.rows(config.samples - validation, validation);
    let model = trained.net.to_model_file(
        "neck-ik",
        &format!(
            "neck inverse kinematics (roll, pitch, yaw) -> (pitch, roll, yaw joints), \
             R = Ry Rx Rz, limits {:?} rad; {} samples, Levenberg-Marquardt, seed {seed}",
            config.joint_limits, config.samples
        ),
    );
    let firmware: NeckNet = firmware_mlp(&model).map_err(|e| failure("head: firmware net", e))?;
    let max_error = (0..held_out.len())
        .map(|k| {
            let o = Vector3::from_fn(|i, _| held_out.inputs[(k, i)]);
            let theta = firmware.predict(&o.map(|v| v as f32)).map(f64::from);
            neurocan_shared::kinematics::rotation::angle(&(from_rpy(&o).transpose() * neck(&theta)))
        })
        .fold(0.0f64, f64::max);
    Ok(TrainedNeck {
        model,
        report: trained.report,
        time: trained.time,
        max_error,
    })
}

/// The trunk's roll, pitch, yaw at time `t`: the gait's harmonics, their amplitude
/// modulated slowly by `1 + v (0.6 sin 0.37p + 0.4 sin(0.61p + 1))` (`p` the gait phase).
pub fn trunk(config: &HeadConfig, t: f64) -> Vector3<f64> {
    let p = std::f64::consts::TAU * t / config.gait_period;
    let stride =
        1.0 + config.trunk_variability * (0.6 * (0.37 * p).sin() + 0.4 * (0.61 * p + 1.0).sin());
    Vector3::new(
        config.trunk_roll * p.sin(),
        config.trunk_pitch * ((2.0 * p + 0.4).sin() + 0.2 * (4.0 * p).sin()),
        config.trunk_yaw * (p + 1.0).sin(),
    ) * stride
}

/// The regressor's features at gait phase `p`.
fn features(p: f64, harmonics: usize) -> DVector<f64> {
    let mut phi = DVector::zeros(1 + 2 * harmonics);
    phi[0] = 1.0;
    for k in 1..=harmonics {
        phi[2 * k - 1] = (k as f64 * p).sin();
        phi[2 * k] = (k as f64 * p).cos();
    }
    phi
}

/// One recorded control period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Time (s).
    pub time: f64,
    /// Trunk roll, pitch, yaw (rad).
    pub trunk: Vector3<f64>,
    /// Head roll, pitch, yaw in the world (rad): the error from level.
    pub head: Vector3<f64>,
}

/// The walking robot with its neck controller.
pub struct Walker<'a> {
    config: &'a HeadConfig,
    net: &'a NeckNet,
    /// The FEL regressor's weights (3 × features).
    pub weights: DMatrix<f64>,
    joints: Vector3<f64>,
    measurements: VecDeque<Vector3<f64>>,
    time: f64,
    noise: ChaCha8Rng,
}

impl<'a> Walker<'a> {
    /// Standing with the neck straight, the regressor untrained; `seed` seeds the sensor
    /// noise.
    pub fn new(config: &'a HeadConfig, net: &'a NeckNet, seed: u64) -> Self {
        Self {
            config,
            net,
            weights: DMatrix::zeros(3, 1 + 2 * config.harmonics),
            joints: Vector3::zeros(),
            measurements: VecDeque::from(vec![Vector3::zeros(); config.sensor_delay + 1]),
            time: 0.0,
            noise: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Walk `cycles` gait cycles, learning if `learn`; every period goes to `record`.
    pub fn walk(&mut self, cycles: f64, learn: bool, mut record: impl FnMut(&Sample)) {
        let c = self.config;
        let steps = (cycles * c.gait_period / c.period).round() as usize;
        let servo = 1.0 - (-c.period / c.servo_lag).exp();
        for _ in 0..steps {
            let trunk_rpy = trunk(c, self.time);
            let head = rpy(&(from_rpy(&trunk_rpy) * neck(&self.joints)));
            record(&Sample {
                time: self.time,
                trunk: trunk_rpy,
                head,
            });
            let noise = c.sensor_noise;
            let noisy = head.map(|v| v + self.noise.random_range(-noise..=noise));
            self.measurements.push_back(noisy);
            let measured = self.measurements.pop_front().unwrap_or_else(Vector3::zeros);
            let phase = std::f64::consts::TAU * self.time / c.gait_period;
            let phi = features(phase, c.harmonics);
            let feedback = -measured * c.feedback_gain;
            let command = &self.weights * &phi + DVector::from_column_slice(feedback.as_slice());
            if learn {
                self.weights += DVector::from_column_slice(feedback.as_slice())
                    * phi.transpose()
                    * (c.learning_rate * c.period);
            }
            let wanted = Vector3::new(command[0], command[1], command[2]);
            let target = self.net.predict(&wanted.map(|v| v as f32)).map(f64::from);
            let limited =
                Vector3::from_fn(|i, _| target[i].clamp(-c.joint_limits[i], c.joint_limits[i]));
            self.joints += (limited - self.joints) * servo;
            self.time += c.period;
        }
    }
}

/// Peak-to-peak of each head angle over `samples` (rad).
pub fn peak_to_peak(samples: &[Sample], of: impl Fn(&Sample) -> Vector3<f64>) -> Vector3<f64> {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for s in samples {
        let v = of(s);
        lo = lo.inf(&v);
        hi = hi.sup(&v);
    }
    hi - lo
}

/// What [`run`] measured (angles in radians).
#[derive(Clone, Debug)]
pub struct HeadStabilisation {
    /// The neck net.
    pub trained: TrainedNeck,
    /// Trunk peak-to-peak (roll, pitch, yaw).
    pub trunk: Vector3<f64>,
    /// Head peak-to-peak over one gait cycle with feedback only, before learning.
    pub before: Vector3<f64>,
    /// The same after learning, the regressor frozen.
    pub after: Vector3<f64>,
    /// Two gait cycles before and after.
    pub records: (Vec<Sample>, Vec<Sample>),
}

/// Train the neck net, walk before and after feedback-error learning.
pub fn run(config: &HeadConfig, seed: u64) -> Result<HeadStabilisation, DemoError> {
    let trained = train_net(config, seed)?;
    let net: NeckNet =
        firmware_mlp(&trained.model).map_err(|e| failure("head: firmware net", e))?;
    let cycle = (config.gait_period / config.period).round() as usize;
    let mut walker = Walker::new(config, &net, seed);
    let mut before = Vec::new();
    walker.walk(5.0, false, |s| before.push(*s));
    let before = before.split_off(before.len() - 2 * cycle);
    walker.walk(config.learning_cycles as f64, true, |_| {});
    let mut after = Vec::new();
    walker.walk(3.0, false, |s| after.push(*s));
    let after = after.split_off(after.len() - 2 * cycle);
    Ok(HeadStabilisation {
        trunk: peak_to_peak(&before, |s| s.trunk),
        before: peak_to_peak(&before, |s| s.head),
        after: peak_to_peak(&after, |s| s.head),
        trained,
        records: (before, after),
    })
}

/// `neurocan demo head`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = HeadConfig::new(ctx.quick);
    let result = run(&config, ctx.seed)?;
    write_model(
        &ctx.out_dir,
        "demo-head-neck-ik.ncan",
        &result.trained.model,
    )?;
    let (before, after) = &result.records;
    let degrees = |samples: &[Sample], of: fn(&Sample) -> f64| {
        samples
            .iter()
            .map(|s| of(s).to_degrees())
            .collect::<Vec<_>>()
    };
    let t0 = before.first().map_or(0.0, |s| s.time);
    let t: Vec<f64> = before.iter().map(|s| s.time - t0).collect();
    let series = |samples: &[Sample]| {
        [
            degrees(samples, |s| s.head[0]),
            degrees(samples, |s| s.head[1]),
            degrees(samples, |s| s.head[2]),
        ]
    };
    let trunk = [
        degrees(before, |s| s.trunk[0]),
        degrees(before, |s| s.trunk[1]),
        degrees(before, |s| s.trunk[2]),
    ];
    let (hb, ha) = (series(before), series(after));
    let file = "demo-head-stabilisation.png";
    fn panel<'a>(title: String, values: &'a [Vec<f64>; 3], t: &'a [f64]) -> Panel<'a> {
        const NAMES: [&str; 3] = ["roll", "pitch", "yaw"];
        Panel {
            title,
            x_label: "t (s) (two gait cycles)".into(),
            y_label: "angle (deg)".into(),
            log_y: false,
            series: values
                .iter()
                .zip(NAMES)
                .map(|(v, n)| Series::solid(n, t, v))
                .collect(),
        }
    }
    chart::draw(
        &ctx.out_dir.join(file),
        &[
            panel("Trunk while walking".into(), &trunk, &t),
            panel("Head, feedback only (before learning)".into(), &hb, &t),
            panel(
                format!(
                    "Head after {} gait cycles of feedback-error learning",
                    config.learning_cycles
                ),
                &ha,
                &t,
            ),
        ],
        900,
        280,
    )
    .map_err(|e| failure("head: plot", e))?;
    let deg = |v: &Vector3<f64>| v.map(f64::to_degrees);
    let row = |name: &str, v: Vector3<f64>| vec![name.to_string(), num(v[0]), num(v[1]), num(v[2])];
    let best = result.trained.report.best();
    let mut section = Section::new("Robot: head stabilisation");
    section
        .paragraph(format!(
            "A 3-DOF neck (pitch, roll, yaw joints, R = Ry·Rx·Rz) whose inverse kinematics is a \
             3-{HEAD_HIDDEN}-3 net (the lecture's one hidden layer of 20 units) from the head's \
             roll-pitch-yaw relative to the trunk to the joints: {} samples, Levenberg-Marquardt \
             ({} epochs, {:.2} s), worst orientation error {}° on held-out samples. A walking \
             trunk (gait cycle {} s) moves the neck's base; joint servos lag by {} ms, the \
             vestibular signal arrives {} ms late. Feedback-error learning: feedback gain {}, a \
             regressor on {} harmonics of the gait phase learning from the feedback command \
             (rate {}) for {} gait cycles, then frozen.",
            config.samples,
            best.history.len().saturating_sub(1),
            result.trained.time.as_secs_f64(),
            num(result.trained.max_error.to_degrees()),
            config.gait_period,
            config.servo_lag * 1e3,
            (config.sensor_delay as f64 * config.period * 1e3).round(),
            config.feedback_gain,
            config.harmonics,
            config.learning_rate,
            config.learning_cycles
        ))
        .table(
            &["peak to peak [deg]", "roll", "pitch", "yaw"],
            &[
                row("trunk", deg(&result.trunk)),
                row("head, before learning", deg(&result.before)),
                row("head, after learning", deg(&result.after)),
            ],
        )
        .paragraph("The lecture reports a head peak-to-peak below 2° over the walking pattern.")
        .figure(file, "Trunk and head orientation before and after learning");
    Ok(section)
}
