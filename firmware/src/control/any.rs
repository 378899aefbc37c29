//! One controller of any law, built from a [`LawConfig`] and, for an NCTC law, its two nets,
//! with an optional delay compensator ([`DelayPredictor`]) in front.
//!
//! This is the type the CAN node runs and the type the host's experiments run, so a
//! controller file behaves in the report exactly as on the node: the same constructor, the
//! same `step`. [`AnyController::from_file`] also checks that the nets are the ones the file
//! names (by file CRC).

use core::fmt;

use neurocan_shared::model::controller::ControllerView;

use super::predictor::{DelayPredictor, ModelNet};
use super::{
    ConfigError, Controller, ControllerId, InverseNet, LawConfig, Lqr, Nctc, Pd, PendulumState,
    Predictor, Reference, StepOutput,
};

/// The two inverse nets an NCTC law runs.
#[derive(Clone, Debug, PartialEq)]
pub struct NctcNets {
    /// The computed-reference net `n_CR`.
    pub n_cr: InverseNet,
    /// The inverse-dynamics net `n_u`.
    pub n_u: InverseNet,
}

/// Why a controller cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BuildError {
    /// The configuration is refused.
    Config(ConfigError),
    /// An NCTC law without its nets.
    MissingNets,
    /// A predictor without its model.
    MissingModel,
    /// A net is not the one the controller file names.
    NetCrc {
        /// `n_u` or `n_cr`.
        role: &'static str,
        /// The CRC the file names.
        expected: u32,
        /// The CRC of the net given.
        found: u32,
    },
}

impl fmt::Display for BuildError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => write!(f, "{e}"),
            Self::MissingNets => f.write_str("an NCTC law needs both inverse nets"),
            Self::MissingModel => f.write_str("a predictor needs the identified model"),
            Self::NetCrc {
                role,
                expected,
                found,
            } => write!(
                f,
                "{role}: the controller file names CRC {expected:#010x}, the net is {found:#010x}"
            ),
        }
    }
}

impl core::error::Error for BuildError {}

/// A PD, LQR or NCTC-family law.
///
/// The NCTC variant holds both nets inline (no heap on the target to box them); a node holds
/// one running controller, so the size of the largest variant is what it costs anyway.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Law {
    /// [`ControllerId::Pd`].
    Pd(Pd),
    /// [`ControllerId::Lqr`].
    Lqr(Lqr),
    /// One of the NCTC laws (which one: `law`).
    Nctc {
        /// [`ControllerId::Nctc`], [`ControllerId::NctcIntegral`] or [`ControllerId::NctcArm`].
        law: ControllerId,
        /// The controller.
        nctc: Nctc,
    },
}

impl Controller for Law {
    fn step(&mut self, state: &PendulumState, reference: &Reference) -> StepOutput {
        match self {
            Self::Pd(c) => c.step(state, reference),
            Self::Lqr(c) => c.step(state, reference),
            Self::Nctc { nctc, .. } => nctc.step(state, reference),
        }
    }

    fn reset(&mut self) {
        match self {
            Self::Pd(c) => c.reset(),
            Self::Lqr(c) => c.reset(),
            Self::Nctc { nctc, .. } => nctc.reset(),
        }
    }
}

/// A law and, optionally, the delay compensator in front of it.
#[derive(Clone, Debug, PartialEq)]
pub struct AnyController {
    law: Law,
    predictor: Option<DelayPredictor>,
}

impl AnyController {
    /// Build `law`; an NCTC law takes `nets`, the others ignore them. No predictor.
    pub fn new(law: &LawConfig, nets: Option<NctcNets>) -> Result<Self, BuildError> {
        law.validate().map_err(BuildError::Config)?;
        let law = match law {
            LawConfig::Pd(c) => Law::Pd(Pd::new(*c).map_err(BuildError::Config)?),
            LawConfig::Lqr(c) => Law::Lqr(Lqr::new(*c).map_err(BuildError::Config)?),
            LawConfig::Nctc(c) | LawConfig::NctcIntegral(c) | LawConfig::NctcArm(c) => {
                let nets = nets.ok_or(BuildError::MissingNets)?;
                Law::Nctc {
                    law: law.id(),
                    nctc: Nctc::new(*c, nets.n_cr, nets.n_u).map_err(BuildError::Config)?,
                }
            }
        };
        Ok(Self {
            law,
            predictor: None,
        })
    }

    /// Put a delay compensator running `model` in front of the law (at the law's period).
    pub fn with_predictor(
        mut self,
        config: Predictor,
        model: ModelNet,
        period: f32,
    ) -> Result<Self, BuildError> {
        self.predictor =
            Some(DelayPredictor::new(config, model, period).map_err(BuildError::Config)?);
        Ok(self)
    }

    /// Build the controller of a decoded controller file with `nets` and, if the file has a
    /// predictor, `model`; both must be the ones the file names.
    pub fn from_file(
        file: &ControllerView<'_>,
        nets: Option<NctcNets>,
        model: Option<ModelNet>,
    ) -> Result<Self, BuildError> {
        let named = file.header.nets;
        let check = |role, expected: Option<u32>, found: u32| match expected {
            Some(expected) if expected != found => Err(BuildError::NetCrc {
                role,
                expected,
                found,
            }),
            _ => Ok(()),
        };
        if let Some(nets) = &nets {
            check("n_u", named.n_u, nets.n_u.model_crc())?;
            check("n_cr", named.n_cr, nets.n_cr.model_crc())?;
        }
        let built = Self::new(&file.header.law, nets)?;
        match file.header.predictor {
            None => Ok(built),
            Some(predictor) => {
                let model = model.ok_or(BuildError::MissingModel)?;
                check("model", named.model, model.model_crc())?;
                built.with_predictor(predictor, model, file.header.law.period())
            }
        }
    }

    /// Which law.
    pub fn id(&self) -> ControllerId {
        match &self.law {
            Law::Pd(_) => ControllerId::Pd,
            Law::Lqr(_) => ControllerId::Lqr,
            Law::Nctc { law, .. } => *law,
        }
    }

    /// The law.
    pub fn law(&self) -> &Law {
        &self.law
    }

    /// Whether a delay compensator runs in front of the law.
    pub fn has_predictor(&self) -> bool {
        self.predictor.is_some()
    }
}

impl Controller for AnyController {
    fn step(&mut self, state: &PendulumState, reference: &Reference) -> StepOutput {
        let Some(predictor) = self.predictor.as_mut() else {
            return self.law.step(state, reference);
        };
        let seen = predictor.predict(state);
        let out = self.law.step(&seen.state, reference);
        predictor.record(out.torque);
        out
    }

    fn reset(&mut self) {
        self.law.reset();
        if let Some(p) = self.predictor.as_mut() {
            p.reset();
        }
    }
}
