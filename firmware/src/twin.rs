//! The closed-loop digital twin: a controller of [`crate::control`] against the Furuta
//! plant model of `neurocan_shared::plant`, one trace row per control period.
//!
//! The QEMU image (`firmware/qemu`) runs [`run`] on the emulated Cortex-M4F and the host test
//! `tests/tests/twin.rs` runs the very same function on x86-64; both print the rows with
//! [`TraceRow`]'s `Display` (every number as its IEEE-754 bit pattern in hex) and the trace
//! must be identical bit for bit: `cargo xtask qemu` compares the target's trace with
//! `firmware/qemu/golden/twin-*.txt` and the host test compares the host's with the same files.
//!
//! # Why the bits agree (the rule a caller relies on)
//!
//! - The plant is `f64` with `+ - * /` in a fixed order and `libm` for `sin`/`cos`: on the
//!   Cortex-M4F (no double-precision FPU) these are compiler-builtins' soft-float routines,
//!   which are correctly rounded like the x86-64 SSE2 instructions, and `libm` is plain Rust.
//! - The controllers are `f32` with the same rule; Rust never contracts `a * b + c` into a
//!   fused multiply-add on its own, and the M4's FPU runs with flush-to-zero and default-NaN
//!   off after reset (`FPDSCR` = 0), i.e. IEEE behaviour like SSE.
//! - The activation kernel is part of the arithmetic: the trace header names it
//!   ([`KERNEL`]). Neither the root workspace nor the QEMU image turns on `fast-math`, so
//!   both run the exact kernel; a build with a different kernel differs in the header line
//!   first, which says why.
//! - The sensor is modelled as rounding the plant's `f64` state to `f32` ([`measure`]), the
//!   torque is widened back to `f64` exactly; both conversions are exact IEEE operations.
//!
//! Nothing here allocates or panics: the caller gets each row through a closure.

use core::fmt;

use neurocan_shared::model::{self, DecodeError};
use neurocan_shared::plant::furuta::{FurutaParams, STANDARD_GRAVITY};
use neurocan_shared::plant::{Dynamics, Integrator};

use crate::control::lqr::LqrConfig;
use crate::control::nctc::{InverseNet, Nctc, NctcConfig, SafeLaw};
use crate::control::pd::PdConfig;
use crate::control::{ConfigError, Controller, PendulumState, Reference, StepFlags};

/// The activation kernel this build's controllers use (`fast` with the `fast-math` feature).
pub const KERNEL: &str = if cfg!(feature = "fast-math") {
    "fast"
} else {
    "exact"
};

/// Control period of every scenario (s): the thesis' 100 Hz, the plant's data rate.
pub const PERIOD: f32 = 0.01;

/// Torque limit of every scenario (N·m).
pub const TORQUE_LIMIT: f32 = 5.0;

/// The plant of every twin scenario: the values of the `thesis-lab` set when the traces were
/// recorded, pinned here so that retuning the default set does not change the golden traces
/// (what the twin shows, same code same bits, holds for any parameter set; the gains below
/// are designed for these values).
pub const PLANT: FurutaParams = FurutaParams {
    arm_mass: 0.5,
    arm_length: 0.3,
    arm_com: 0.15,
    arm_inertia: 0.5 * 0.3 * 0.3 / 12.0,
    rotor_inertia: 0.05,
    pendulum_mass: 0.2,
    pendulum_length: 0.6,
    pendulum_com: 0.3,
    pendulum_inertia: 0.2 * 0.6 * 0.6 / 12.0,
    pendulum_axial_inertia: 0.0,
    arm_damping: 0.5,
    pendulum_damping: 0.005,
    gravity: STANDARD_GRAVITY,
    motor: None,
};

/// PD gains that hold [`PLANT`] upright from a 0.1 rad tilt; the arm drifts, as the thesis
/// observed for PD. Found by simulating the plant; the tests below fail if they stop
/// stabilising it.
pub const PD: PdConfig = PdConfig {
    kp: -50.0,
    kd: -5.0,
    period: PERIOD,
    torque_limit: TORQUE_LIMIT,
};

/// Discrete LQR gains for [`PLANT`] at 10 ms, `Q = diag(10, 50, 1,
/// 1)`, `R = 1`, computed offline from the RK4-discretised linearisation about upright.
pub const LQR: LqrConfig = LqrConfig {
    gains: [-2.803_716, -30.620_77, -2.898_867, -5.900_938],
    period: PERIOD,
    torque_limit: TORQUE_LIMIT,
};

/// NCTC gains of the twin scenario: the error dynamics `ë + 10 ė + 25 e = 0`, LQR fallback.
pub const NCTC: NctcConfig = NctcConfig {
    l0: 25.0,
    l1: 10.0,
    ki: 0.0,
    integral_limit: f32::INFINITY,
    arm_gains: [0.0, 0.0],
    pendulum_accel_limit: 50.0,
    arm_accel_limit: 50.0,
    period: PERIOD,
    torque_limit: TORQUE_LIMIT,
    fallback: SafeLaw::Lqr(LQR),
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

/// The twin's NCTC ([`NCTC`] gains) with the nets `n_CR` and `n_u` from model files.
///
/// The twin scenario uses the golden 5-20-1 net (`tests/golden/mlp_5_20_1.ncan`, trained-like
/// random weights) for both: the trace then pins the NCTC arithmetic, both forward passes,
/// the envelope checks and the LQR fallback bit for bit, not the control quality, which needs
/// nets trained on the plant (`cargo xtask train`).
pub fn nctc_from_models(n_cr: &[u8], n_u: &[u8]) -> Result<Nctc, SetupError> {
    let net = |bytes: &[u8]| -> Result<InverseNet, SetupError> {
        let view = model::decode(bytes).map_err(SetupError::Model)?;
        InverseNet::from_model(&view).map_err(|e| SetupError::Model(e.into()))
    };
    Nctc::new(NCTC, net(n_cr)?, net(n_u)?).map_err(SetupError::Config)
}

/// One closed-loop run: where it starts, what it tracks and for how long.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scenario {
    /// A short name (the golden file is `twin-NAME.txt`).
    pub name: &'static str,
    /// Initial plant state `[α, β, α̇, β̇]`.
    pub initial: [f64; 4],
    /// The reference held for the whole run.
    pub reference: Reference,
    /// Control periods to run.
    pub steps: u32,
}

/// The scenario every twin trace uses: upright, tilted by 0.1 rad, held for 3 s.
pub const fn tilt(name: &'static str) -> Scenario {
    Scenario {
        name,
        initial: [0.0, 0.1, 0.0, 0.0],
        reference: Reference {
            beta: 0.0,
            beta_rate: 0.0,
            beta_accel: 0.0,
        },
        steps: 300,
    }
}

/// The header line of a trace: scenario, kernel and the row format.
#[derive(Clone, Copy, Debug)]
pub struct Header<'a>(pub &'a Scenario);

impl fmt::Display for Header<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self.0;
        write!(
            f,
            "twin {} kernel={} steps={} period={:08x} initial={:016x},{:016x},{:016x},{:016x} \
             row=step alpha beta alpha_rate beta_rate (f64 bits) torque (f32 bits) flags",
            s.name,
            KERNEL,
            s.steps,
            PERIOD.to_bits(),
            s.initial[0].to_bits(),
            s.initial[1].to_bits(),
            s.initial[2].to_bits(),
            s.initial[3].to_bits(),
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

/// The sensor model: the plant's `f64` state rounded to the controller's `f32`.
pub fn measure(state: &[f64; 4]) -> PendulumState {
    PendulumState {
        alpha: state[0] as f32,
        beta: state[1] as f32,
        alpha_rate: state[2] as f32,
        beta_rate: state[3] as f32,
    }
}

/// Run `controller` in closed loop with `plant` (integrated by `integrator`, one call per
/// control period, torque held over the period) for `scenario.steps` periods, handing each
/// row to `row`. Returns the final plant state.
pub fn run<D, C>(
    plant: &D,
    integrator: &Integrator,
    controller: &mut C,
    scenario: &Scenario,
    mut row: impl FnMut(&TraceRow),
) -> [f64; 4]
where
    D: Dynamics<4>,
    C: Controller + ?Sized,
{
    controller.reset();
    let mut state = scenario.initial;
    for step in 0..scenario.steps {
        let out = controller.step(&measure(&state), &scenario.reference);
        row(&TraceRow {
            step,
            state,
            torque: out.torque,
            flags: out.flags,
        });
        state = integrator.step(plant, &state, f64::from(out.torque));
    }
    state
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
        let last = run(
            &plant,
            &Integrator::DEFAULT,
            controller,
            &tilt("test"),
            |row| {
                worst = worst.max(row.state[1].abs());
            },
        );
        (worst, last)
    }

    #[test]
    fn pd_keeps_the_pendulum_up() {
        let (worst, last) = max_tilt(&mut Pd::new(PD).unwrap());
        assert!(worst <= 0.1, "pendulum tilted to {worst} rad");
        assert!(last[1].abs() < 0.02, "final tilt {} rad", last[1]);
    }

    #[test]
    fn lqr_brings_every_state_back() {
        let (worst, last) = max_tilt(&mut Lqr::new(LQR).unwrap());
        assert!(worst <= 0.1, "pendulum tilted to {worst} rad");
        for (i, v) in last.iter().enumerate() {
            assert!(v.abs() < 0.01, "state {i} ends at {v}");
        }
    }

    #[test]
    fn rows_print_bit_patterns() {
        let row = TraceRow {
            step: 7,
            state: [0.0, 1.0, -2.0, 0.5],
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
}
