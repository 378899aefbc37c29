//! Plant physics: the rotary inverted (Furuta) pendulum, the first-order nonlinear plant of
//! the thesis' Appendix E, and a fixed-step RK4 integrator sampled at the data rate.
//!
//! Everything here is `no_std`, `f64`, allocation-free, and uses `libm` for every
//! transcendental function, with no `mul_add` and a fixed order of operations. That is the
//! rule a caller relies on: the same state, input and step give **bit-identical** results on
//! the host, in QEMU on a Cortex-M4 and on the board (the Cortex-M4 has no f64 FPU; the
//! soft-float routines are IEEE-exact for `+ - * /`, and `libm` is plain Rust).
//!
//! - [`furuta`]: the pendulum's Euler–Lagrange model, its energy, and the parameter sets
//!   [`furuta::QUBE_SERVO_2`] and [`furuta::THESIS_LAB`] (the default, see [`DEFAULT_PLANT`]).
//! - [`first_order`]: `q̇ = 5u − q − π(atan 2q − atan q/2)`, the optimiser test bench.
//! - [`rk4`]: [`rk4::Integrator`] (sample period, internal sub-steps) and the [`Dynamics`] trait.

pub mod first_order;
pub mod furuta;
pub mod rk4;

pub use first_order::{FirstOrderParams, FirstOrderPlant};
pub use furuta::{DcMotor, FurutaParams, FurutaPendulum, ParamError};
pub use rk4::{Dynamics, Integrator, StepError};

/// The data rate of the thesis: one sample every 10 ms.
pub const SAMPLE_PERIOD: f64 = 0.01;

/// Name of the default plant parameter set: [`furuta::THESIS_LAB`], because the thesis'
/// experiment (torque amplitudes of 1–10 N·m per training cycle, Tables 2 and 4, and a
/// 6 N·m test input) is stated for a lab-scale rig of this size; the QUBE-Servo 2 saturates
/// near 0.05 N·m and would need every amplitude rescaled.
pub const DEFAULT_PLANT: &str = furuta::THESIS_LAB_NAME;

/// A named, built-in Furuta parameter set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NamedParams {
    /// The name users type (`--plant NAME`).
    pub name: &'static str,
    /// Where the values come from.
    pub source: &'static str,
    /// The parameters.
    pub params: FurutaParams,
}

/// Every built-in Furuta parameter set; the first is the default.
pub const FURUTA_SETS: [NamedParams; 2] = [
    NamedParams {
        name: furuta::THESIS_LAB_NAME,
        source: furuta::THESIS_LAB_SOURCE,
        params: furuta::THESIS_LAB,
    },
    NamedParams {
        name: furuta::QUBE_SERVO_2_NAME,
        source: furuta::QUBE_SERVO_2_SOURCE,
        params: furuta::QUBE_SERVO_2,
    },
];

/// The built-in Furuta parameter set called `name`, if there is one.
pub fn furuta_set(name: &str) -> Option<&'static NamedParams> {
    FURUTA_SETS.iter().find(|set| set.name == name)
}
