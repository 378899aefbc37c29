//! The controller contract: which control laws there are, their configurations, and the
//! rules a configuration obeys.
//!
//! The firmware runs these laws (`neurocan_firmware::control`), the host designs them, and a
//! controller file (`crate::model::controller`) carries one [`LawConfig`] from the host to a
//! node. Every type here is the single definition both sides use: the firmware re-exports
//! them, nothing copies them.
//!
//! Conventions: the arm angle `α` and pendulum angle `β` in radians, `β = 0` upright, rates
//! in rad/s, torque in N·m on the arm, periods in seconds.
//!
//! A configuration is checked by its `validate`, which the firmware's constructors call; a
//! configuration that passes builds a controller that never fails. Limits must be finite
//! (a file carries no infinities, and JSON cannot hold them).

use core::fmt;

use serde::{Deserialize, Serialize};

/// Which control law a node runs. The code is the wire value (CAN `Controller` signals,
/// 4 bits); append only.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerId {
    /// Proportional-derivative law on the pendulum angle (the thesis' baseline).
    #[default]
    Pd = 0,
    /// Neural computed torque controller (the thesis' NCTC; needs both inverse nets).
    Nctc = 1,
    /// Linear-quadratic regulator on all four states.
    Lqr = 2,
    /// NCTC with integral action (the thesis' NCTC+I).
    #[serde(rename = "nctc-i")]
    NctcIntegral = 3,
    /// NCTC with LQR-designed arm-state feedback.
    NctcArm = 4,
}

impl ControllerId {
    /// Every law, in the order the report's tables list them.
    pub const ALL: [ControllerId; 5] = [
        Self::Pd,
        Self::Nctc,
        Self::NctcIntegral,
        Self::Lqr,
        Self::NctcArm,
    ];

    /// The law with wire code `code`.
    pub fn from_code(code: u64) -> Option<Self> {
        Self::ALL.into_iter().find(|c| *c as u64 == code)
    }

    /// The short lower-case name users type (`pd`, `nctc`, `nctc-i`, `lqr`, `nctc-arm`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Pd => "pd",
            Self::Nctc => "nctc",
            Self::Lqr => "lqr",
            Self::NctcIntegral => "nctc-i",
            Self::NctcArm => "nctc-arm",
        }
    }

    /// The law called `name` (see [`Self::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The label of reports and plots (`PD`, `NCTC`, `NCTC+I`, `LQR`, `NCTC+LQR-arm`).
    pub const fn label(self) -> &'static str {
        match self {
            Self::Pd => "PD",
            Self::Nctc => "NCTC",
            Self::Lqr => "LQR",
            Self::NctcIntegral => "NCTC+I",
            Self::NctcArm => "NCTC+LQR-arm",
        }
    }

    /// Whether the law runs the two inverse nets.
    pub const fn needs_nets(self) -> bool {
        matches!(self, Self::Nctc | Self::NctcIntegral | Self::NctcArm)
    }
}

impl fmt::Display for ControllerId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a controller configuration is refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ConfigError {
    /// The control period is not a positive finite number of seconds.
    Period,
    /// The torque limit is not a positive finite number of N·m.
    TorqueLimit,
    /// A gain (named) is not finite.
    Gain(&'static str),
    /// A limit (named) is negative, infinite or not a number.
    Limit(&'static str),
    /// The gains do not make the law the configuration says (named rule).
    Law(&'static str),
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Period => f.write_str("control period must be positive and finite (s)"),
            Self::TorqueLimit => f.write_str("torque limit must be positive and finite (N·m)"),
            Self::Gain(name) => write!(f, "gain `{name}` is not finite"),
            Self::Limit(name) => write!(f, "limit `{name}` must be finite and not negative"),
            Self::Law(rule) => write!(f, "law mismatch: {rule}"),
        }
    }
}

impl core::error::Error for ConfigError {}

fn check_period(period: f32) -> Result<(), ConfigError> {
    if period.is_finite() && period > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::Period)
    }
}

fn check_torque_limit(limit: f32) -> Result<(), ConfigError> {
    if limit.is_finite() && limit > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::TorqueLimit)
    }
}

fn check_gain(name: &'static str, gain: f32) -> Result<(), ConfigError> {
    if gain.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::Gain(name))
    }
}

fn check_limit(name: &'static str, limit: f32) -> Result<(), ConfigError> {
    // `>= 0.0` is false for NaN.
    if limit.is_finite() && limit >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::Limit(name))
    }
}

/// PD on the pendulum angle: `u = K_p·e + K_d·ė`, `e = β_d − β`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdConfig {
    /// Proportional gain on `e = β_d − β` (N·m/rad, signed).
    pub kp: f32,
    /// Derivative gain on `ė = β̇_d − β̇` (N·m·s/rad, signed).
    pub kd: f32,
    /// Control period (s).
    pub period: f32,
    /// Torque saturation (N·m), positive.
    pub torque_limit: f32,
}

impl PdConfig {
    /// Check every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_gain("kp", self.kp)?;
        check_gain("kd", self.kd)?;
        check_period(self.period)?;
        check_torque_limit(self.torque_limit)
    }
}

/// State feedback `u = −K·(x − x_d)` on `x = [α, β, α̇, β̇]`, `x_d = [0, β_d, 0, β̇_d]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqrConfig {
    /// Gains `K` on `[α, β − β_d, α̇, β̇ − β̇_d]`.
    pub gains: [f32; 4],
    /// Control period (s) the gains were designed for.
    pub period: f32,
    /// Torque saturation (N·m), positive.
    pub torque_limit: f32,
}

impl LqrConfig {
    /// Check every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        const NAMES: [&str; 4] = ["k_alpha", "k_beta", "k_alpha_rate", "k_beta_rate"];
        for (name, gain) in NAMES.iter().zip(self.gains.iter()) {
            check_gain(name, *gain)?;
        }
        check_period(self.period)?;
        check_torque_limit(self.torque_limit)
    }
}

/// The law that replaces NCTC when a net's input leaves its training envelope.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafeLaw {
    /// Zero torque.
    ZeroTorque,
    /// Four-state feedback with these gains (its period and limit are ignored: the NCTC's
    /// own apply).
    Lqr(LqrConfig),
}

/// What the NCTC does when a net's input leaves the net's training envelope.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnvelopePolicy {
    /// Use the [`SafeLaw`] for that step (and clear the integrator).
    #[default]
    Fallback,
    /// Keep running the nets outside their envelope; only flag the step.
    FlagOnly,
}

/// The neural computed-torque controller (see `neurocan_firmware::control::nctc`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NctcConfig {
    /// Gain `L0` on `e` (1/s²).
    pub l0: f32,
    /// Gain `L1` on `ė` (1/s).
    pub l1: f32,
    /// Integral gain `K_i` on `∫e` (1/s³); zero without integral action.
    pub ki: f32,
    /// Clamp on `|∫e|` (rad·s).
    pub integral_limit: f32,
    /// Arm-state feedback `[k_α, k_α̇]` subtracted from the wanted pendulum acceleration
    /// (1/s², 1/s); zero for the thesis' NCTC.
    pub arm_gains: [f32; 2],
    /// Clip on `|a|` (rad/s²): the pendulum accelerations `n_CR` was trained on.
    pub pendulum_accel_limit: f32,
    /// Clip on `|α̈_w|` (rad/s²): the arm accelerations `n_u` was trained on.
    pub arm_accel_limit: f32,
    /// Control period (s).
    pub period: f32,
    /// Torque saturation (N·m), positive.
    pub torque_limit: f32,
    /// Law used when a net's input leaves its envelope.
    pub fallback: SafeLaw,
    /// Whether leaving the envelope switches to [`Self::fallback`].
    pub envelope_policy: EnvelopePolicy,
}

impl NctcConfig {
    /// Check every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_gain("l0", self.l0)?;
        check_gain("l1", self.l1)?;
        check_gain("ki", self.ki)?;
        check_gain("k_alpha", self.arm_gains[0])?;
        check_gain("k_alpha_rate", self.arm_gains[1])?;
        check_limit("integral_limit", self.integral_limit)?;
        check_limit("pendulum_accel_limit", self.pendulum_accel_limit)?;
        check_limit("arm_accel_limit", self.arm_accel_limit)?;
        check_period(self.period)?;
        check_torque_limit(self.torque_limit)?;
        match &self.fallback {
            SafeLaw::ZeroTorque => Ok(()),
            SafeLaw::Lqr(lqr) => LqrConfig {
                period: self.period,
                torque_limit: self.torque_limit,
                ..*lqr
            }
            .validate(),
        }
    }

    /// Whether the arm-state feedback is on.
    pub fn has_arm_feedback(&self) -> bool {
        self.arm_gains != [0.0, 0.0]
    }
}

/// Samples of sensor delay a [`Predictor`] can undo at most.
pub const MAX_PREDICTED_DELAY: u8 = 4;

/// A delay compensator in front of a law: the measurement arrives `delay` samples late, and
/// the controller predicts the state its torque will meet by running the identified model
/// (`[α̈, β̈] = n(u, α, β, α̇, β̇)`) forward over the torques it applied since.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Predictor {
    /// Samples between measuring and the controller seeing the measurement (1 to
    /// [`MAX_PREDICTED_DELAY`]).
    pub delay: u8,
}

impl Predictor {
    /// Check the delay.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if (1..=MAX_PREDICTED_DELAY).contains(&self.delay) {
            Ok(())
        } else {
            Err(ConfigError::Limit("predictor.delay"))
        }
    }
}

/// One law with its whole configuration: what a controller file carries.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LawConfig {
    /// [`ControllerId::Pd`].
    Pd(PdConfig),
    /// [`ControllerId::Lqr`].
    Lqr(LqrConfig),
    /// [`ControllerId::Nctc`]: no integral action, no arm feedback.
    Nctc(NctcConfig),
    /// [`ControllerId::NctcIntegral`]: `ki ≠ 0`, no arm feedback.
    #[serde(rename = "nctc-i")]
    NctcIntegral(NctcConfig),
    /// [`ControllerId::NctcArm`]: arm feedback, no integral action.
    NctcArm(NctcConfig),
}

impl LawConfig {
    /// Which law.
    pub const fn id(&self) -> ControllerId {
        match self {
            Self::Pd(_) => ControllerId::Pd,
            Self::Lqr(_) => ControllerId::Lqr,
            Self::Nctc(_) => ControllerId::Nctc,
            Self::NctcIntegral(_) => ControllerId::NctcIntegral,
            Self::NctcArm(_) => ControllerId::NctcArm,
        }
    }

    /// The NCTC configuration of an NCTC law.
    pub const fn nctc(&self) -> Option<&NctcConfig> {
        match self {
            Self::Nctc(c) | Self::NctcIntegral(c) | Self::NctcArm(c) => Some(c),
            Self::Pd(_) | Self::Lqr(_) => None,
        }
    }

    /// The NCTC law `id` with configuration `config`, or `None` if `id` is not an NCTC.
    pub const fn nctc_law(id: ControllerId, config: NctcConfig) -> Option<Self> {
        match id {
            ControllerId::Nctc => Some(Self::Nctc(config)),
            ControllerId::NctcIntegral => Some(Self::NctcIntegral(config)),
            ControllerId::NctcArm => Some(Self::NctcArm(config)),
            ControllerId::Pd | ControllerId::Lqr => None,
        }
    }

    /// Control period (s).
    pub fn period(&self) -> f32 {
        match self {
            Self::Pd(c) => c.period,
            Self::Lqr(c) => c.period,
            Self::Nctc(c) | Self::NctcIntegral(c) | Self::NctcArm(c) => c.period,
        }
    }

    /// Torque saturation (N·m).
    pub fn torque_limit(&self) -> f32 {
        match self {
            Self::Pd(c) => c.torque_limit,
            Self::Lqr(c) => c.torque_limit,
            Self::Nctc(c) | Self::NctcIntegral(c) | Self::NctcArm(c) => c.torque_limit,
        }
    }

    /// Check the configuration and that its gains make the law it names: plain NCTC has
    /// neither integral action nor arm feedback, NCTC+I has integral action only, NCTC+arm
    /// arm feedback only.
    pub fn validate(&self) -> Result<(), ConfigError> {
        match self {
            Self::Pd(c) => c.validate(),
            Self::Lqr(c) => c.validate(),
            Self::Nctc(c) => {
                c.validate()?;
                if c.ki != 0.0 || c.has_arm_feedback() {
                    return Err(ConfigError::Law("nctc has ki = 0 and no arm gains"));
                }
                Ok(())
            }
            Self::NctcIntegral(c) => {
                c.validate()?;
                if c.ki == 0.0 || c.has_arm_feedback() {
                    return Err(ConfigError::Law("nctc-i has ki != 0 and no arm gains"));
                }
                Ok(())
            }
            Self::NctcArm(c) => {
                c.validate()?;
                if c.ki != 0.0 || !c.has_arm_feedback() {
                    return Err(ConfigError::Law("nctc-arm has arm gains and ki = 0"));
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nctc(ki: f32, arm: [f32; 2]) -> NctcConfig {
        NctcConfig {
            l0: 25.0,
            l1: 10.0,
            ki,
            integral_limit: 1.0,
            arm_gains: arm,
            pendulum_accel_limit: 50.0,
            arm_accel_limit: 50.0,
            period: 0.01,
            torque_limit: 5.0,
            fallback: SafeLaw::ZeroTorque,
            envelope_policy: EnvelopePolicy::Fallback,
        }
    }

    #[test]
    fn checks_name_the_field() {
        let mut c = nctc(0.0, [0.0; 2]);
        c.arm_accel_limit = -1.0;
        assert_eq!(c.validate(), Err(ConfigError::Limit("arm_accel_limit")));
        c.arm_accel_limit = f32::INFINITY;
        assert_eq!(c.validate(), Err(ConfigError::Limit("arm_accel_limit")));
        let mut c = nctc(0.0, [0.0; 2]);
        c.fallback = SafeLaw::Lqr(LqrConfig {
            gains: [f32::NAN, 0.0, 0.0, 0.0],
            period: 0.0,
            torque_limit: 0.0,
        });
        assert_eq!(c.validate(), Err(ConfigError::Gain("k_alpha")));
        let pd = PdConfig {
            kp: 1.0,
            kd: f32::NAN,
            period: 0.01,
            torque_limit: 1.0,
        };
        assert_eq!(pd.validate(), Err(ConfigError::Gain("kd")));
        let lqr = LqrConfig {
            gains: [0.0; 4],
            period: 0.0,
            torque_limit: 1.0,
        };
        assert_eq!(lqr.validate(), Err(ConfigError::Period));
    }

    #[test]
    fn the_law_must_match_its_gains() {
        assert!(LawConfig::Nctc(nctc(0.0, [0.0; 2])).validate().is_ok());
        assert!(LawConfig::Nctc(nctc(1.0, [0.0; 2])).validate().is_err());
        assert!(LawConfig::NctcIntegral(nctc(1.0, [0.0; 2]))
            .validate()
            .is_ok());
        assert!(LawConfig::NctcIntegral(nctc(0.0, [0.0; 2]))
            .validate()
            .is_err());
        assert!(LawConfig::NctcArm(nctc(0.0, [1.0, 0.0])).validate().is_ok());
        assert!(LawConfig::NctcArm(nctc(0.0, [0.0; 2])).validate().is_err());
        assert_eq!(
            LawConfig::NctcArm(nctc(0.0, [1.0, 2.0])).id(),
            ControllerId::NctcArm
        );
    }

    #[test]
    fn serde_names_are_the_command_line_names() {
        for id in ControllerId::ALL {
            let json = serde_json::to_string(&id).unwrap();
            assert_eq!(json, format!("\"{}\"", id.name()));
        }
    }

    #[test]
    fn names_and_codes_round_trip() {
        for id in ControllerId::ALL {
            assert_eq!(ControllerId::from_name(id.name()), Some(id));
            assert_eq!(ControllerId::from_code(id as u64), Some(id));
        }
        assert_eq!(ControllerId::from_code(5), None);
    }
}
