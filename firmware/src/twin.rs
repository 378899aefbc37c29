//! The closed loop: a controller of [`crate::control`] against a plant model of
//! `neurocan_shared::plant`, one trace row per control period. The one loop of the product:
//! the host's experiments (noise, delay, time-varying references), the host twin and the
//! Cortex-M4 image all call [`run`].
//!
//! # One step
//!
//! At step `k` (time `t = k·T`, `T` the integrator's sample period):
//! 1. the reference `r(t)` of the scenario ([`ReferenceSignal`], `f64`);
//! 2. the measurement: the plant state plus seeded Gaussian noise ([`Scenario::noise_std`]),
//!    delayed by [`Scenario::delay`] samples;
//! 3. the CAN path exactly as a node sees it: the measurement becomes the sensor frame the
//!    plant node sends (`SensorState::from_plant_state`: angles wrapped, out-of-range rates
//!    "not available"), is encoded and decoded, and the node's [`SensorDecoder`] counts the
//!    arm's turns; the reference goes through the reference frame the same way;
//! 4. `controller.step`, then the plant is integrated over the period with the torque held.
//!
//! Because of step 3, a run here and the same controller on the CAN node against the plant
//! node (in process, over vcan, or on the board) compute the same torques bit for bit.
//!
//! # Why the bits agree across targets (the rule a caller relies on)
//!
//! - The plant is `f64` with `+ - * /` in a fixed order and `libm` for `sin`/`cos`: on the
//!   Cortex-M4F (no double-precision FPU) these are compiler-builtins' soft-float routines,
//!   which are correctly rounded like the x86-64 SSE2 instructions, and `libm` is plain Rust.
//! - The controllers and the CAN codecs are `f32` with the same rule; Rust never contracts
//!   `a * b + c` into a fused multiply-add on its own, and the M4's FPU runs with
//!   flush-to-zero and default-NaN off after reset (`FPDSCR` = 0), i.e. IEEE behaviour.
//! - The activation kernel is part of the arithmetic: the trace header names it ([`KERNEL`]).
//! - The noise is ChaCha8 (integer arithmetic) through Box–Muller in `libm`.
//!
//! Nothing here allocates or panics: the caller gets each row through a closure.

use core::fmt;

use neurocan_shared::can::{Message, NodeId, RawFrame, ReferenceSetpoint, SensorState};
use neurocan_shared::model::{self, DecodeError};
use neurocan_shared::plant::furuta::{self, FurutaParams};
use neurocan_shared::plant::{Dynamics, Integrator};
use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

use crate::control::lqr::LqrConfig;
use crate::control::nctc::{EnvelopePolicy, InverseNet, Nctc, NctcConfig, SafeLaw};
use crate::control::pd::PdConfig;
use crate::control::{ConfigError, Controller, Reference, StepFlags};
use crate::node::sensor::SensorDecoder;

/// The activation kernel this build's controllers use: `minimax` (`nn::Minimax`, the
/// default), `fast` with the `fast-math` feature.
pub const KERNEL: &str = if cfg!(feature = "fast-math") {
    "fast"
} else {
    "minimax"
};

/// The plant of the factory controllers and of the golden twin traces: the built-in
/// parameter set [`PLANT_NAME`] (no copy of its values: they live in `neurocan_shared`).
pub const PLANT: FurutaParams = furuta::THESIS_LAB;

/// The name of [`PLANT`]'s parameter set.
pub const PLANT_NAME: &str = furuta::THESIS_LAB_NAME;

/// Control period of the factory controllers (s): the thesis' 100 Hz, the plant's data rate.
pub const PERIOD: f32 = 0.01;

/// Torque limit of the factory controllers (N·m): [`PLANT`]'s actuator limit.
pub const TORQUE_LIMIT: f32 = PLANT.max_torque as f32;

/// Factory PD gains for [`PLANT`]: hold it upright from a 0.1 rad tilt (the arm drifts, as
/// the thesis observed for PD). The pendulum-error poles at `ω_n = 15 rad/s, ζ = 0.9` on
/// the plant's linearisation; the host test `tests/tests/twin.rs` recomputes them.
pub const PD: PdConfig = PdConfig {
    kp: -402.682_43,
    kd: -14.118_333,
    period: PERIOD,
    torque_limit: TORQUE_LIMIT,
};

/// Factory discrete LQR gains for [`PLANT`] at 10 ms, `Q = diag(10, 50, 1, 1)`, `R = 1`,
/// from the RK4-discretised linearisation about upright; the host test
/// `tests/tests/twin.rs` recomputes them with the host's design.
pub const LQR: LqrConfig = LqrConfig {
    gains: [-2.963_154_6, -54.053_356, -5.652_415, -9.503_379],
    period: PERIOD,
    torque_limit: TORQUE_LIMIT,
};

/// Factory NCTC gains: the error dynamics `ë + 10 ė + 25 e = 0`, LQR fallback.
pub const NCTC: NctcConfig = NctcConfig {
    l0: 25.0,
    l1: 10.0,
    ki: 0.0,
    integral_limit: 1.0,
    arm_gains: [0.0, 0.0],
    pendulum_accel_limit: 50.0,
    arm_accel_limit: 50.0,
    period: PERIOD,
    torque_limit: TORQUE_LIMIT,
    fallback: SafeLaw::Lqr(LQR),
    envelope_policy: EnvelopePolicy::Fallback,
};

/// Why the NCTC of a twin scenario cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum SetupError {
    /// A model file does not decode, or is not a 5-20-1 MLP.
    Model(DecodeError),
    /// The controller configuration is refused.
    Config(ConfigError),
}

impl fmt::Display for SetupError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Model(e) => write!(f, "twin model file: {e}"),
            Self::Config(e) => write!(f, "twin controller configuration: {e}"),
        }
    }
}

impl core::error::Error for SetupError {}

/// An inverse net from a model file's bytes.
pub fn inverse_net(bytes: &[u8]) -> Result<InverseNet, DecodeError> {
    let view = model::decode(bytes)?;
    InverseNet::from_model(&view).map_err(Into::into)
}

/// The factory NCTC ([`NCTC`] gains) with the nets `n_CR` and `n_u` from model files.
///
/// The `nctc` golden trace uses the golden 5-20-1 net (`tests/golden/mlp_5_20_1.ncan`,
/// trained-like random weights) for both: the trace then pins the NCTC arithmetic, both
/// forward passes, the envelope checks and the LQR fallback bit for bit, not the control
/// quality, which needs nets trained on the plant (`cargo xtask train`).
pub fn nctc_from_models(n_cr: &[u8], n_u: &[u8]) -> Result<Nctc, SetupError> {
    let n_cr = inverse_net(n_cr).map_err(SetupError::Model)?;
    let n_u = inverse_net(n_u).map_err(SetupError::Model)?;
    Nctc::new(NCTC, n_cr, n_u).map_err(SetupError::Config)
}

/// What the pendulum angle should do at a time: `β_d`, `β̇_d`, `β̈_d` (f64, as the plant node
/// computes it before the reference frame rounds it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReferencePoint {
    /// `β_d` (rad).
    pub beta: f64,
    /// `β̇_d` (rad/s).
    pub beta_rate: f64,
    /// `β̈_d` (rad/s²).
    pub beta_accel: f64,
}

/// The reference of a scenario as a function of time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ReferenceSignal {
    /// `β_d` held (the setpoint experiment: 0, upright).
    Hold {
        /// `β_d` (rad).
        beta: f64,
    },
    /// `β_d = A sin(2π f t)` (the servo experiment).
    Sine {
        /// `A` (rad).
        amplitude: f64,
        /// `f` (Hz).
        frequency: f64,
    },
}

impl ReferenceSignal {
    /// The reference at time `t` (s).
    pub fn at(&self, t: f64) -> ReferencePoint {
        match *self {
            Self::Hold { beta } => ReferencePoint {
                beta,
                beta_rate: 0.0,
                beta_accel: 0.0,
            },
            Self::Sine {
                amplitude,
                frequency,
            } => {
                let w = 2.0 * core::f64::consts::PI * frequency;
                let (s, c) = (libm::sin(w * t), libm::cos(w * t));
                ReferencePoint {
                    beta: amplitude * s,
                    beta_rate: amplitude * w * c,
                    beta_accel: -amplitude * w * w * s,
                }
            }
        }
    }

    /// Whether the reference changes with time (a plant node sends it every period then).
    pub fn varies(&self) -> bool {
        matches!(self, Self::Sine { .. })
    }
}

/// Samples of measurement delay the loop can model at most.
pub const MAX_DELAY: usize = 4;

/// One closed-loop run: where it starts, what it tracks, for how long, and what the sensor
/// adds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scenario {
    /// A short name (a golden file is `twin-NAME.txt`).
    pub name: &'static str,
    /// Initial plant state `[α, β, α̇, β̇]`.
    pub initial: [f64; 4],
    /// The reference.
    pub reference: ReferenceSignal,
    /// Control periods to run.
    pub steps: u32,
    /// Standard deviation of the Gaussian measurement noise per state component (rad, rad,
    /// rad/s, rad/s); zero for none.
    pub noise_std: [f64; 4],
    /// Samples between measuring and the controller seeing the measurement (at most
    /// [`MAX_DELAY`]).
    pub delay: u8,
    /// Seed of the noise.
    pub seed: u64,
}

impl Scenario {
    /// A noise-free, delay-free scenario.
    pub const fn clean(
        name: &'static str,
        initial: [f64; 4],
        reference: ReferenceSignal,
        steps: u32,
    ) -> Self {
        Self {
            name,
            initial,
            reference,
            steps,
            noise_std: [0.0; 4],
            delay: 0,
            seed: 0,
        }
    }
}

/// The scenario of the golden twin traces: upright, tilted by 0.1 rad, held for 3 s.
pub const fn tilt(name: &'static str) -> Scenario {
    Scenario::clean(
        name,
        [0.0, 0.1, 0.0, 0.0],
        ReferenceSignal::Hold { beta: 0.0 },
        300,
    )
}

/// The header line of a trace: scenario, kernel and the row format.
#[derive(Clone, Copy, Debug)]
pub struct Header<'a>(pub &'a Scenario);

impl fmt::Display for Header<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self.0;
        write!(
            f,
            "twin {} kernel={} steps={} initial={:016x},{:016x},{:016x},{:016x} reference=",
            s.name,
            KERNEL,
            s.steps,
            s.initial[0].to_bits(),
            s.initial[1].to_bits(),
            s.initial[2].to_bits(),
            s.initial[3].to_bits(),
        )?;
        match s.reference {
            ReferenceSignal::Hold { beta } => write!(f, "hold:{:016x}", beta.to_bits())?,
            ReferenceSignal::Sine {
                amplitude,
                frequency,
            } => write!(
                f,
                "sine:{:016x},{:016x}",
                amplitude.to_bits(),
                frequency.to_bits()
            )?,
        }
        write!(
            f,
            " delay={} noise={:016x},{:016x},{:016x},{:016x} seed={} sensor=can \
             row=step alpha beta alpha_rate beta_rate (f64 bits) torque (f32 bits) flags",
            s.delay,
            s.noise_std[0].to_bits(),
            s.noise_std[1].to_bits(),
            s.noise_std[2].to_bits(),
            s.noise_std[3].to_bits(),
            s.seed,
        )
    }
}

/// The plant state at the start of one control period and what the controller did with it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceRow {
    /// Control period index, from 0.
    pub step: u32,
    /// Plant state `[α, β, α̇, β̇]` (before the torque is applied).
    pub state: [f64; 4],
    /// The reference at this step (before the reference frame rounds it).
    pub reference: ReferencePoint,
    /// The controller's (saturated) torque.
    pub torque: f32,
    /// The controller's flags.
    pub flags: StepFlags,
}

impl fmt::Display for TraceRow {
    /// `step α β α̇ β̇ torque flags`: numbers as hex bit patterns, flags as four letters
    /// (`s`aturated, `e`nvelope violation, `f`allback, `n`on-finite input, `-` when clear).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let flag = |set: bool, letter: char| if set { letter } else { '-' };
        write!(
            f,
            "{:04} {:016x} {:016x} {:016x} {:016x} {:08x} {}{}{}{}",
            self.step,
            self.state[0].to_bits(),
            self.state[1].to_bits(),
            self.state[2].to_bits(),
            self.state[3].to_bits(),
            self.torque.to_bits(),
            flag(self.flags.saturated, 's'),
            flag(self.flags.envelope_violation, 'e'),
            flag(self.flags.fallback, 'f'),
            flag(self.flags.non_finite_input, 'n'),
        )
    }
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// The plant state after the last step run.
    pub final_state: [f64; 4],
    /// Steps run (fewer than the scenario's when the plant state became non-finite).
    pub steps: u32,
    /// Whether the plant state stayed finite.
    pub finite: bool,
}

/// Why a scenario cannot run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum LoopError {
    /// The delay exceeds [`MAX_DELAY`].
    Delay {
        /// The delay asked for.
        samples: u8,
    },
    /// A noise standard deviation is negative or not finite.
    Noise,
    /// The reference at `step` does not fit the reference frame's signals.
    Reference {
        /// The step.
        step: u32,
    },
    /// The sensor frame at `step` did not encode (cannot happen for states the frame
    /// clips; kept so that no step can panic).
    Sensor {
        /// The step.
        step: u32,
    },
}

impl fmt::Display for LoopError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Delay { samples } => {
                write!(f, "delay of {samples} samples exceeds {MAX_DELAY}")
            }
            Self::Noise => f.write_str("noise standard deviations must be finite and >= 0"),
            Self::Reference { step } => write!(
                f,
                "step {step}: the reference does not fit the reference frame's range"
            ),
            Self::Sensor { step } => write!(f, "step {step}: the sensor frame does not encode"),
        }
    }
}

impl core::error::Error for LoopError {}

/// The node id frames are encoded for inside the loop (the values do not depend on it).
const LOOP_NODE: Option<NodeId> = NodeId::new(1);

/// Seeded Gaussian samples: ChaCha8, uniforms with 53 random bits, Box–Muller.
struct Noise(ChaCha8Rng);

impl Noise {
    fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    fn gaussian(&mut self) -> f64 {
        let u1 = self.uniform().max(f64::MIN_POSITIVE);
        let u2 = self.uniform();
        libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(2.0 * core::f64::consts::PI * u2)
    }
}

/// The reference as the node holds it after the reference frame: `None` if it does not fit.
pub fn reference_through_frame(r: &ReferencePoint) -> Option<Reference> {
    let node = LOOP_NODE?;
    let message = Message::Reference(ReferenceSetpoint {
        beta: r.beta as f32,
        beta_rate: r.beta_rate as f32,
        beta_accel: r.beta_accel as f32,
    });
    let frame: RawFrame = message.encode(node).ok()?;
    match Message::decode_frame(&frame) {
        Ok((_, Message::Reference(r))) => Some(Reference {
            beta: r.beta,
            beta_rate: r.beta_rate,
            beta_accel: r.beta_accel,
        }),
        _ => None,
    }
}

/// The sensor frame the plant node sends for `x` at step `seq`, as decoded by a node.
fn sensor_through_frame(x: &[f64; 4], seq: u8) -> Option<SensorState> {
    let node = LOOP_NODE?;
    let (sensor, _) = SensorState::from_plant_state(x, seq);
    let frame: RawFrame = Message::Sensor(sensor).encode(node).ok()?;
    match Message::decode_frame(&frame) {
        Ok((_, Message::Sensor(s))) => Some(s),
        _ => None,
    }
}

/// Run `controller` in closed loop with `plant` (integrated by `integrator`, one call per
/// control period, torque held over the period) for `scenario.steps` periods, handing each
/// row to `row`. Stops early when the plant state becomes non-finite.
pub fn run<D, C>(
    plant: &D,
    integrator: &Integrator,
    controller: &mut C,
    scenario: &Scenario,
    mut row: impl FnMut(&TraceRow),
) -> Result<Outcome, LoopError>
where
    D: Dynamics<4>,
    C: Controller + ?Sized,
{
    let delay = usize::from(scenario.delay);
    if delay > MAX_DELAY {
        return Err(LoopError::Delay {
            samples: scenario.delay,
        });
    }
    if !scenario
        .noise_std
        .iter()
        .all(|s| s.is_finite() && *s >= 0.0)
    {
        return Err(LoopError::Noise);
    }
    controller.reset();
    let mut noise = Noise(ChaCha8Rng::seed_from_u64(scenario.seed));
    let mut decoder = SensorDecoder::new();
    let mut measurements = [[0.0f64; 4]; MAX_DELAY + 1];
    let period = integrator.sample_period();
    let mut state = scenario.initial;
    let mut outcome = Outcome {
        final_state: state,
        steps: 0,
        finite: true,
    };
    for step in 0..scenario.steps {
        let t = f64::from(step) * period;
        let target = scenario.reference.at(t);
        let mut measured = state;
        for (m, s) in measured.iter_mut().zip(scenario.noise_std) {
            if s > 0.0 {
                *m += s * noise.gaussian();
            }
        }
        let slot = step as usize % (MAX_DELAY + 1);
        if let Some(m) = measurements.get_mut(slot) {
            *m = measured;
        }
        // The measurement taken `delay` steps ago (the first one until there is one).
        let seen_step = (step as usize).saturating_sub(delay);
        let seen = measurements
            .get(seen_step % (MAX_DELAY + 1))
            .copied()
            .unwrap_or(measured);
        let reference = reference_through_frame(&target).ok_or(LoopError::Reference { step })?;
        let sensor = sensor_through_frame(&seen, step as u8).ok_or(LoopError::Sensor { step })?;
        let out = controller.step(&decoder.state(&sensor), &reference);
        row(&TraceRow {
            step,
            state,
            reference: target,
            torque: out.torque,
            flags: out.flags,
        });
        state = integrator.step(plant, &state, f64::from(out.torque));
        outcome.steps = step + 1;
        outcome.final_state = state;
        if !state.iter().all(|v| v.is_finite()) {
            outcome.finite = false;
            break;
        }
    }
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use neurocan_shared::plant::FurutaPendulum;

    use super::*;
    use crate::control::lqr::Lqr;
    use crate::control::pd::Pd;

    fn max_tilt<C: Controller>(controller: &mut C) -> (f64, [f64; 4]) {
        let plant = FurutaPendulum::new(PLANT).unwrap();
        let mut worst = 0.0f64;
        let outcome = run(
            &plant,
            &Integrator::DEFAULT,
            controller,
            &tilt("test"),
            |row| {
                worst = worst.max(row.state[1].abs());
            },
        )
        .unwrap();
        (worst, outcome.final_state)
    }

    #[test]
    fn pd_keeps_the_pendulum_up() {
        let (worst, last) = max_tilt(&mut Pd::new(PD).unwrap());
        assert!(worst <= 0.1, "pendulum tilted to {worst} rad");
        assert!(last[1].abs() < 0.02, "final tilt {} rad", last[1]);
    }

    #[test]
    fn lqr_brings_every_state_back() {
        // From a 0.1 rad tilt, after 3 s every state is back within a fifth of the tilt
        // (the arm, slowed by its friction of 2 N·m·s/rad, is the last to arrive).
        let (worst, last) = max_tilt(&mut Lqr::new(LQR).unwrap());
        assert!(worst <= 0.1, "pendulum tilted to {worst} rad");
        for (i, v) in last.iter().enumerate() {
            assert!(v.abs() < 0.02, "state {i} ends at {v}");
        }
    }

    #[test]
    fn rows_print_bit_patterns() {
        let row = TraceRow {
            step: 7,
            state: [0.0, 1.0, -2.0, 0.5],
            reference: ReferencePoint::default(),
            torque: -1.0,
            flags: StepFlags {
                saturated: true,
                fallback: true,
                ..StepFlags::default()
            },
        };
        let mut text = heapless::String::<128>::new();
        core::fmt::write(&mut text, format_args!("{row}")).unwrap();
        assert_eq!(
            text.as_str(),
            "0007 0000000000000000 3ff0000000000000 c000000000000000 3fe0000000000000 \
             bf800000 s-f-"
        );
    }

    #[test]
    fn delay_shows_an_older_measurement() {
        // PD on β only: with a delay of 2 the torque at step k is the law on β at step k − 2.
        let plant = FurutaPendulum::new(PLANT).unwrap();
        let mut rows = heapless::Vec::<TraceRow, 16>::new();
        let scenario = Scenario {
            delay: 2,
            steps: 10,
            ..tilt("delay")
        };
        run(
            &plant,
            &Integrator::DEFAULT,
            &mut Pd::new(PD).unwrap(),
            &scenario,
            |r| {
                let _ = rows.push(*r);
            },
        )
        .unwrap();
        let mut undelayed = heapless::Vec::<TraceRow, 16>::new();
        run(
            &plant,
            &Integrator::DEFAULT,
            &mut Pd::new(PD).unwrap(),
            &Scenario {
                steps: 1,
                ..scenario
            },
            |r| {
                let _ = undelayed.push(*r);
            },
        )
        .unwrap();
        // Steps 0..=2 see the initial measurement.
        assert_eq!(rows[0].torque, undelayed[0].torque);
        assert_eq!(rows[1].torque, rows[0].torque);
        assert_eq!(rows[2].torque, rows[0].torque);
        assert_ne!(rows[3].torque, rows[0].torque);
        assert!(matches!(
            run(
                &plant,
                &Integrator::DEFAULT,
                &mut Pd::new(PD).unwrap(),
                &Scenario {
                    delay: MAX_DELAY as u8 + 1,
                    ..scenario
                },
                |_| {}
            ),
            Err(LoopError::Delay { .. })
        ));
    }

    #[test]
    fn noise_is_seeded() {
        let plant = FurutaPendulum::new(PLANT).unwrap();
        let noisy = |seed| {
            let mut torques = heapless::Vec::<f32, 32>::new();
            let scenario = Scenario {
                noise_std: [0.0, 0.01, 0.0, 0.1],
                seed,
                steps: 20,
                ..tilt("noise")
            };
            run(
                &plant,
                &Integrator::DEFAULT,
                &mut Pd::new(PD).unwrap(),
                &scenario,
                |r| {
                    let _ = torques.push(r.torque);
                },
            )
            .unwrap();
            torques
        };
        assert_eq!(noisy(3), noisy(3));
        assert_ne!(noisy(3), noisy(4));
    }
}
