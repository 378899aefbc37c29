//! The rotary inverted (Furuta) pendulum: the full nonlinear Euler–Lagrange model.
//!
//! # Convention (derived here from the Lagrangian, not copied from a closed form)
//!
//! - `α` (alpha): arm angle about the vertical motor axis, positive counter-clockwise seen
//!   from above. The torque `τ` on the arm is positive in the same sense.
//! - `β` (beta): pendulum angle about the arm's long axis, **zero upright**, positive when the
//!   pendulum tips towards increasing `α`; `β = π` hangs down.
//! - State `x = [α, β, α̇, β̇]` (the order of `PendulumState` in the firmware).
//!
//! # Inertias (the general form of Cazzolato & Prime 2011, with the pendulum's
//! principal axes aligned with the arm)
//!
//! - `arm_inertia`: the arm's moment of inertia **about its own centre of mass**, about an
//!   axis parallel to the motor axis; the arm's mass `arm_mass` sits at `arm_com` from the
//!   motor axis, so the arm contributes `arm_inertia + arm_mass · arm_com²` about the axis.
//! - `rotor_inertia`: motor rotor and hub **about the motor axis**.
//! - `pendulum_inertia`: the pendulum's moment of inertia **about its own centre of mass**,
//!   about an axis perpendicular to its long axis (the hinge direction and the third axis
//!   are taken equal, as for a rod); `pendulum_axial_inertia` is about its long axis (zero
//!   for a slender rod). Its mass `pendulum_mass` sits at `pendulum_com` from the hinge; the
//!   hinge is at `arm_length` from the motor axis.
//!
//! With `s = sin β`, `c = cos β`, `J₀ = arm_inertia + arm_mass·arm_com² + rotor_inertia +
//! pendulum_mass·arm_length²`, `Jₚ = pendulum_inertia + pendulum_mass·pendulum_com²`
//! (pendulum about its hinge), `Jₐ = pendulum_axial_inertia`, `Δ = Jₚ − Jₐ`,
//! `K = pendulum_mass·arm_length·pendulum_com` and `G = pendulum_mass·g·pendulum_com`:
//!
//! ```text
//! T = ½ (J₀ + Jₐ + Δ s²) α̇² + K c α̇ β̇ + ½ Jₚ β̇²        V = G c
//!
//! (J₀ + Jₐ + Δ s²) α̈ + K c β̈ + 2 Δ s c α̇ β̇ − K s β̇² = τ − b_α α̇
//!  K c α̈ + Jₚ β̈ − Δ s c α̇² − G s                   = −b_β β̇
//! ```
//!
//! so `E = T + V` obeys `dE/dt = τ α̇ − b_α α̇² − b_β β̇²` exactly; the tests check this
//! power balance at random states and the energy drift of the integrated model.
//!
//! # DC motor
//!
//! With [`Actuation::Voltage`] the input is the armature voltage and the torque is
//! `τ = k_m (u − k_m α̇) / R_m` (armature inductance neglected; in SI units the torque
//! constant and the back-EMF constant are the same number `k_m`).

use core::fmt;

use serde::{Deserialize, Serialize};

use super::rk4::Dynamics;

/// Standard gravity (m/s²).
pub const STANDARD_GRAVITY: f64 = 9.81;

/// The state `[α, β, α̇, β̇]` as model files name it: `(name, unit)` per entry.
pub const STATE_SIGNALS: [(&str, &str); 4] = [
    ("alpha", "rad"),
    ("beta", "rad"),
    ("alpha_dot", "rad/s"),
    ("beta_dot", "rad/s"),
];
/// The accelerations `[α̈, β̈]` an identifier predicts, as model files name them.
pub const ACCELERATION_SIGNALS: [(&str, &str); 2] =
    [("alpha_ddot", "rad/s^2"), ("beta_ddot", "rad/s^2")];

/// The inputs of every net of the NCTC chain and of the identifier: one signal, then the
/// state (`(lead, STATE_SIGNALS…)`).
pub const fn with_state<'a>(lead: (&'a str, &'a str)) -> [(&'a str, &'a str); 5] {
    [
        lead,
        STATE_SIGNALS[0],
        STATE_SIGNALS[1],
        STATE_SIGNALS[2],
        STATE_SIGNALS[3],
    ]
}

/// A permanent-magnet DC motor driving the arm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DcMotor {
    /// Armature resistance `R_m` (Ω).
    pub resistance: f64,
    /// Torque constant = back-EMF constant `k_m` (N·m/A = V·s/rad).
    pub torque_constant: f64,
    /// Largest voltage the amplifier delivers (V); inputs are clipped to ±this.
    pub max_voltage: f64,
}

/// Physical parameters of a Furuta pendulum (SI units; see the module doc for which
/// inertia is about which point).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FurutaParams {
    /// Arm mass (kg).
    pub arm_mass: f64,
    /// Motor axis to pendulum hinge (m).
    pub arm_length: f64,
    /// Motor axis to the arm's centre of mass (m).
    pub arm_com: f64,
    /// Arm inertia about its centre of mass, axis parallel to the motor axis (kg·m²).
    pub arm_inertia: f64,
    /// Motor rotor and hub inertia about the motor axis (kg·m²).
    pub rotor_inertia: f64,
    /// Pendulum mass (kg).
    pub pendulum_mass: f64,
    /// Pendulum length, hinge to tip (m; informational, for drawings and reports).
    pub pendulum_length: f64,
    /// Hinge to the pendulum's centre of mass (m).
    pub pendulum_com: f64,
    /// Pendulum inertia about its centre of mass, perpendicular to its long axis (kg·m²).
    pub pendulum_inertia: f64,
    /// Pendulum inertia about its long axis (kg·m²; zero for a slender rod).
    pub pendulum_axial_inertia: f64,
    /// Viscous friction of the arm bearing and motor `b_α` (N·m·s/rad).
    pub arm_damping: f64,
    /// Viscous friction of the pendulum hinge `b_β` (N·m·s/rad).
    pub pendulum_damping: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
    /// The largest torque the actuator puts on the arm (N·m): a torque input is clipped to
    /// ±this, and it is the controllers' saturation when the input is torque.
    pub max_torque: f64,
    /// The motor, if the set describes one (needed for [`Actuation::Voltage`]).
    pub motor: Option<DcMotor>,
}

/// Which parameter is wrong, and why.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamError {
    /// The field name (as in [`FurutaParams`] and the TOML files).
    pub field: &'static str,
    /// The rule it breaks.
    pub rule: ParamRule,
}

/// A rule a parameter must obey.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ParamRule {
    /// Must be finite and strictly positive.
    Positive,
    /// Must be finite and zero or positive.
    NonNegative,
    /// The voltage input needs a `motor` section.
    MotorRequired,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let rule = match self.rule {
            ParamRule::Positive => "must be finite and greater than zero",
            ParamRule::NonNegative => "must be finite and not negative",
            ParamRule::MotorRequired => "is needed for a voltage input",
        };
        write!(f, "parameter `{}` {rule}", self.field)
    }
}

impl core::error::Error for ParamError {}

fn positive(field: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError {
            field,
            rule: ParamRule::Positive,
        })
    }
}

fn non_negative(field: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ParamError {
            field,
            rule: ParamRule::NonNegative,
        })
    }
}

impl FurutaParams {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ParamError> {
        non_negative("arm_mass", self.arm_mass)?;
        positive("arm_length", self.arm_length)?;
        non_negative("arm_com", self.arm_com)?;
        non_negative("arm_inertia", self.arm_inertia)?;
        non_negative("rotor_inertia", self.rotor_inertia)?;
        positive("pendulum_mass", self.pendulum_mass)?;
        non_negative("pendulum_length", self.pendulum_length)?;
        positive("pendulum_com", self.pendulum_com)?;
        non_negative("pendulum_inertia", self.pendulum_inertia)?;
        non_negative("pendulum_axial_inertia", self.pendulum_axial_inertia)?;
        non_negative("arm_damping", self.arm_damping)?;
        non_negative("pendulum_damping", self.pendulum_damping)?;
        non_negative("gravity", self.gravity)?;
        positive("max_torque", self.max_torque)?;
        if let Some(motor) = &self.motor {
            positive("motor.resistance", motor.resistance)?;
            positive("motor.torque_constant", motor.torque_constant)?;
            positive("motor.max_voltage", motor.max_voltage)?;
        }
        Ok(())
    }

    /// `J₀`: everything that turns with the arm, about the motor axis, with the pendulum
    /// as a point mass at the hinge (kg·m²).
    pub fn j0(&self) -> f64 {
        self.arm_inertia
            + self.arm_mass * self.arm_com * self.arm_com
            + self.rotor_inertia
            + self.pendulum_mass * self.arm_length * self.arm_length
    }

    /// `Jₚ`: pendulum inertia about its hinge (kg·m²).
    pub fn jp(&self) -> f64 {
        self.pendulum_inertia + self.pendulum_mass * self.pendulum_com * self.pendulum_com
    }

    /// The same parameters without friction (for energy checks).
    pub fn frictionless(&self) -> Self {
        Self {
            arm_damping: 0.0,
            pendulum_damping: 0.0,
            ..*self
        }
    }
}

/// What the scalar input of the plant is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Actuation {
    /// Torque on the arm (N·m), as in the thesis.
    Torque,
    /// Motor voltage (V) through the [`DcMotor`] of the parameter set.
    Voltage,
}

impl Actuation {
    /// The unit of the plant's input, as the report writes it.
    pub const fn unit(self) -> &'static str {
        match self {
            Self::Torque => "N·m",
            Self::Voltage => "V",
        }
    }
}

/// A Furuta pendulum ready to integrate: parameters plus the meaning of the input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FurutaPendulum {
    params: FurutaParams,
    actuation: Actuation,
    // Constants of the equations of motion, computed once.
    j0: f64,
    jp: f64,
    ja: f64,
    delta: f64,
    k: f64,
    g: f64,
}

impl FurutaPendulum {
    /// A torque-driven pendulum (checks the parameters).
    pub fn new(params: FurutaParams) -> Result<Self, ParamError> {
        Self::with_actuation(params, Actuation::Torque)
    }

    /// A pendulum driven as `actuation` says (a voltage drive needs a motor).
    pub fn with_actuation(params: FurutaParams, actuation: Actuation) -> Result<Self, ParamError> {
        params.validate()?;
        if actuation == Actuation::Voltage && params.motor.is_none() {
            return Err(ParamError {
                field: "motor",
                rule: ParamRule::MotorRequired,
            });
        }
        let jp = params.jp();
        let ja = params.pendulum_axial_inertia;
        Ok(Self {
            params,
            actuation,
            j0: params.j0(),
            jp,
            ja,
            delta: jp - ja,
            k: params.pendulum_mass * params.arm_length * params.pendulum_com,
            g: params.pendulum_mass * params.gravity * params.pendulum_com,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &FurutaParams {
        &self.params
    }

    /// What the input means.
    pub fn actuation(&self) -> Actuation {
        self.actuation
    }

    /// The torque on the arm for input `u` at arm rate `alpha_rate` (N·m): a voltage is
    /// clipped to the motor's ±`max_voltage`, a torque to ±`max_torque`.
    pub fn arm_torque(&self, u: f64, alpha_rate: f64) -> f64 {
        match (self.actuation, &self.params.motor) {
            (Actuation::Voltage, Some(m)) => {
                let volts = u.clamp(-m.max_voltage, m.max_voltage);
                m.torque_constant * (volts - m.torque_constant * alpha_rate) / m.resistance
            }
            _ => u.clamp(-self.params.max_torque, self.params.max_torque),
        }
    }

    /// The largest input magnitude the actuator takes: `max_voltage` (V) for a voltage
    /// input, `max_torque` (N·m) for a torque input. Controllers saturate their output here.
    pub fn input_limit(&self) -> f64 {
        match (self.actuation, &self.params.motor) {
            (Actuation::Voltage, Some(m)) => m.max_voltage,
            _ => self.params.max_torque,
        }
    }

    /// The accelerations `[α̈, β̈]` at state `x` under input `u`.
    pub fn accelerations(&self, x: &[f64; 4], u: f64) -> [f64; 2] {
        let [_, beta, da, db] = *x;
        let s = libm::sin(beta);
        let c = libm::cos(beta);
        let m11 = self.j0 + self.ja + self.delta * s * s;
        let m12 = self.k * c;
        let m22 = self.jp;
        let tau = self.arm_torque(u, da);
        let rhs1 = tau - self.params.arm_damping * da - 2.0 * self.delta * s * c * da * db
            + self.k * s * db * db;
        let rhs2 = -self.params.pendulum_damping * db + self.delta * s * c * da * da + self.g * s;
        let det = m11 * m22 - m12 * m12;
        [
            (m22 * rhs1 - m12 * rhs2) / det,
            (m11 * rhs2 - m12 * rhs1) / det,
        ]
    }

    /// Kinetic plus potential energy (J), potential zero with the pendulum horizontal.
    pub fn energy(&self, x: &[f64; 4]) -> f64 {
        let [_, beta, da, db] = *x;
        let s = libm::sin(beta);
        let c = libm::cos(beta);
        let m11 = self.j0 + self.ja + self.delta * s * s;
        let kinetic = 0.5 * m11 * da * da + self.k * c * da * db + 0.5 * self.jp * db * db;
        kinetic + self.g * c
    }

    /// The power flowing in: `τ α̇ − b_α α̇² − b_β β̇²` (W), which `dE/dt` equals.
    pub fn power(&self, x: &[f64; 4], u: f64) -> f64 {
        let [_, _, da, db] = *x;
        self.arm_torque(u, da) * da
            - self.params.arm_damping * da * da
            - self.params.pendulum_damping * db * db
    }
}

impl Dynamics<4> for FurutaPendulum {
    fn derivative(&self, x: &[f64; 4], u: f64) -> [f64; 4] {
        let [dda, ddb] = self.accelerations(x, u);
        [x[2], x[3], dda, ddb]
    }
}

/// Name of [`QUBE_SERVO_2`].
pub const QUBE_SERVO_2_NAME: &str = "qube-servo-2";
/// Where [`QUBE_SERVO_2`] comes from.
pub const QUBE_SERVO_2_SOURCE: &str = "Quanser QUBE-Servo 2 user manual and rotary pendulum \
courseware (qube2_rotpen_param.m): motor R_m 8.4 ohm, k_m 0.042, rotor 4.0e-6 and hub 0.6e-6 \
kg m^2; arm 0.095 kg, 0.085 m, inertia m L^2/12 about the pivot as in the courseware; \
pendulum 0.024 kg, 0.129 m, inertia m L^2/12 about its centre; damping D_r 0.0015 and \
D_p 0.0005 N m s/rad";

/// Quanser QUBE-Servo 2 with the rotary pendulum module (published values; see
/// [`QUBE_SERVO_2_SOURCE`]). The courseware models the arm as `m_r L_r²/12` about the
/// pivot, which is kept here as `arm_inertia` with `arm_com = 0`.
pub const QUBE_SERVO_2: FurutaParams = FurutaParams {
    arm_mass: 0.095,
    arm_length: 0.085,
    arm_com: 0.0,
    arm_inertia: 0.095 * 0.085 * 0.085 / 12.0,
    rotor_inertia: 4.0e-6 + 0.6e-6,
    pendulum_mass: 0.024,
    pendulum_length: 0.129,
    pendulum_com: 0.129 / 2.0,
    pendulum_inertia: 0.024 * 0.129 * 0.129 / 12.0,
    pendulum_axial_inertia: 0.0,
    arm_damping: 0.0015,
    pendulum_damping: 0.0005,
    gravity: STANDARD_GRAVITY,
    // The motor's stall torque at 10 V: k_m · 10 V / R_m.
    max_torque: 0.042 * 10.0 / 8.4,
    motor: Some(DcMotor {
        resistance: 8.4,
        torque_constant: 0.042,
        max_voltage: 10.0,
    }),
};

/// Name of [`THESIS_LAB`].
pub const THESIS_LAB_NAME: &str = "thesis-lab";
/// Where [`THESIS_LAB`] comes from.
pub const THESIS_LAB_SOURCE: &str = "lab-scale rig in the spirit of the thesis' Table 1 \
(pendulum 0.2 kg, 0.6 m long); the rest chosen here: arm 0.5 kg uniform rod 0.3 m, servo \
rotor 0.1 kg m^2, arm friction 2.0 and hinge friction 0.03 N m s/rad, torque input up to 30 N m";

/// A lab-scale rig in the spirit of the thesis' Table 1, whose OCR keeps only a pendulum
/// mass of 0.2 kg and a 0.6 m dimension (taken as the pendulum length). Chosen here: a
/// uniform 0.5 kg, 0.3 m arm pivoted at one end, a geared servo with 0.1 kg·m² reflected
/// rotor inertia (the thesis' `I_m`) and 2.0 N·m·s/rad viscous friction (the thesis' `b`;
/// mechanical time constant `J₀/b` ≈ 0.07 s), and a hinge with 0.03 N·m·s/rad (damping
/// ratio ≈ 0.13, natural frequency 0.79 Hz hanging). With the thesis' torque at `T0` = 2,
/// 4, …, 10 N·m from the hanging position the pendulum swings by about 0.25, 0.55, 0.85,
/// 1.0 and 1.3 rad: the thesis' progression from weakly to strongly nonlinear, without the
/// pendulum going over the top (measured with `neurocan train`, see the report).
pub const THESIS_LAB: FurutaParams = FurutaParams {
    arm_mass: 0.5,
    arm_length: 0.3,
    arm_com: 0.15,
    arm_inertia: 0.5 * 0.3 * 0.3 / 12.0,
    rotor_inertia: 0.1,
    pendulum_mass: 0.2,
    pendulum_length: 0.6,
    pendulum_com: 0.3,
    pendulum_inertia: 0.2 * 0.6 * 0.6 / 12.0,
    pendulum_axial_inertia: 0.0,
    arm_damping: 2.0,
    pendulum_damping: 0.03,
    gravity: STANDARD_GRAVITY,
    // Catching the pendulum from 30° takes a peak of about 26 N·m under an unconstrained
    // LQR and is infeasible below 20 N·m (the arm friction eats the torque as the arm
    // speeds up); 30 N·m leaves some margin.
    max_torque: 30.0,
    motor: None,
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::rk4::Integrator;

    fn sets() -> [FurutaParams; 3] {
        let mut axial = THESIS_LAB;
        axial.pendulum_axial_inertia = 0.002;
        [THESIS_LAB, QUBE_SERVO_2, axial]
    }

    /// A small deterministic generator for test states (no dependency needed).
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn energy_rate_equals_input_power_minus_friction() {
        // dE/dt along the vector field, by a central difference, against the power balance.
        let mut seed = 7;
        for params in sets() {
            for actuation in [Actuation::Torque, Actuation::Voltage] {
                let Ok(plant) = FurutaPendulum::with_actuation(params, actuation) else {
                    continue;
                };
                for _ in 0..200 {
                    let x = [
                        3.0 * lcg(&mut seed),
                        3.2 * lcg(&mut seed),
                        8.0 * lcg(&mut seed),
                        8.0 * lcg(&mut seed),
                    ];
                    let u = 2.0 * lcg(&mut seed);
                    let f = plant.derivative(&x, u);
                    let eps = 1e-6;
                    let shifted = |sign: f64| {
                        let mut y = x;
                        for (yi, fi) in y.iter_mut().zip(&f) {
                            *yi += sign * eps * fi;
                        }
                        plant.energy(&y)
                    };
                    let rate = (shifted(1.0) - shifted(-1.0)) / (2.0 * eps);
                    let power = plant.power(&x, u);
                    let scale = 1.0 + power.abs() + rate.abs();
                    assert!(
                        (rate - power).abs() < 1e-6 * scale,
                        "{params:?} x={x:?} u={u}: dE/dt {rate} vs power {power}"
                    );
                }
            }
        }
    }

    /// Largest energy error over 10 s, unforced and frictionless, from a large swing.
    fn energy_drift(params: FurutaParams, substeps: u32) -> (f64, f64) {
        let integrator = Integrator::new(0.01, substeps).unwrap();
        let plant = FurutaPendulum::new(params.frictionless()).unwrap();
        let mut x = [0.0, 0.3, 2.0, -1.0];
        let e0 = plant.energy(&x);
        let scale = plant.g.abs() + e0.abs();
        let mut worst = 0.0f64;
        for _ in 0..1000 {
            x = integrator.step(&plant, &x, 0.0);
            worst = worst.max((plant.energy(&x) - e0).abs());
        }
        (worst, scale)
    }

    #[test]
    fn energy_is_conserved_without_input_and_friction() {
        for params in sets() {
            // 10 ms samples, 1 ms internal step (the default integrator).
            let (drift, scale) = energy_drift(params, 10);
            // Bound: 1e-6 of the energy scale `m g l + |E0|`. Measured: 2e-10 relative for
            // the lab set and 1.6e-7 for the faster QUBE (printed with --nocapture).
            assert!(
                drift < 1e-6 * scale,
                "{params:?}: drift {drift} J of {scale} J"
            );
            // The drift is integration error, not a model error: it shrinks like h⁴ (a sign
            // error in the equations would leave a drift that does not vanish with h).
            let (finer, _) = energy_drift(params, 20);
            println!(
                "energy drift {:.2e} (h = 1 ms), {:.2e} (h = 0.5 ms)",
                drift / scale,
                finer / scale
            );
            assert!(
                finer < drift / 8.0,
                "{params:?}: drift {drift} then {finer}"
            );
        }
    }

    #[test]
    fn friction_only_removes_energy() {
        let plant = FurutaPendulum::new(THESIS_LAB).unwrap();
        let integrator = Integrator::DEFAULT;
        let mut x = [0.0, 0.3, 2.0, -1.0];
        let mut last = plant.energy(&x);
        for _ in 0..500 {
            x = integrator.step(&plant, &x, 0.0);
            let e = plant.energy(&x);
            assert!(e <= last + 1e-12, "energy rose from {last} to {e}");
            last = e;
        }
    }

    #[test]
    fn upright_is_unstable_and_hanging_is_stable() {
        let plant = FurutaPendulum::new(THESIS_LAB).unwrap();
        let integrator = Integrator::DEFAULT;
        let mut up = [0.0, 0.01, 0.0, 0.0];
        let mut down = [0.0, core::f64::consts::PI + 0.01, 0.0, 0.0];
        for _ in 0..50 {
            up = integrator.step(&plant, &up, 0.0);
            down = integrator.step(&plant, &down, 0.0);
        }
        assert!(up[1] > 0.05, "upright pendulum did not fall: {up:?}");
        assert!(
            (down[1] - core::f64::consts::PI).abs() < 0.011,
            "hanging pendulum ran off: {down:?}"
        );
    }

    #[test]
    fn torque_turns_the_arm_its_way_and_tips_the_pendulum_back() {
        // Hanging (β = π, cos β = −1): a forward arm acceleration swings the pendulum
        // towards increasing β; upright (cos β = 1) it tips it towards decreasing β.
        let plant = FurutaPendulum::new(THESIS_LAB).unwrap();
        let [dda, ddb] = plant.accelerations(&[0.0, core::f64::consts::PI, 0.0, 0.0], 1.0);
        assert!(dda > 0.0);
        // Upright: a forward arm acceleration tips the pendulum backwards (β̈ < 0).
        let [dda_up, ddb_up] = plant.accelerations(&[0.0, 0.0, 0.0, 0.0], 1.0);
        assert!(dda_up > 0.0 && ddb_up < 0.0);
        assert!(ddb > 0.0);
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let mut p = THESIS_LAB;
        p.pendulum_mass = 0.0;
        assert_eq!(
            FurutaPendulum::new(p).unwrap_err(),
            ParamError {
                field: "pendulum_mass",
                rule: ParamRule::Positive
            }
        );
        let mut p = THESIS_LAB;
        p.arm_damping = f64::NAN;
        assert_eq!(FurutaPendulum::new(p).unwrap_err().field, "arm_damping");
        assert_eq!(
            FurutaPendulum::with_actuation(THESIS_LAB, Actuation::Voltage)
                .unwrap_err()
                .rule,
            ParamRule::MotorRequired
        );
    }

    #[test]
    fn motor_back_emf_brakes_the_arm() {
        let plant = FurutaPendulum::with_actuation(QUBE_SERVO_2, Actuation::Voltage).unwrap();
        assert!(plant.arm_torque(0.0, 10.0) < 0.0);
        let stall = plant.arm_torque(5.0, 0.0);
        assert!((stall - 0.042 * 5.0 / 8.4).abs() < 1e-15);
        // Clipped at the amplifier limit.
        assert_eq!(plant.arm_torque(100.0, 0.0), plant.arm_torque(10.0, 0.0));
    }
}
