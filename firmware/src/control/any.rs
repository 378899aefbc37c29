//! One controller of any law, built from a [`LawConfig`] and, for an NCTC law, its two nets.
//!
//! This is the type the CAN node runs and the type the host's experiments run, so a
//! controller file behaves in the report exactly as on the node: the same constructor, the
//! same `step`. [`AnyController::from_file`] also checks that the nets are the ones the file
//! names (by file CRC).

use core::fmt;

use neurocan_shared::model::controller::ControllerView;

use super::{
    ConfigError, Controller, ControllerId, InverseNet, LawConfig, Lqr, Nctc, Pd, PendulumState,
    Reference, StepOutput,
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

/// A PD, LQR or NCTC-family controller.
///
/// The NCTC variant holds both nets inline (no heap on the target to box them); a node holds
/// one running controller, so the size of the largest variant is what it costs anyway.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum AnyController {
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

impl AnyController {
    /// Build `law`; an NCTC law takes `nets`, the others ignore them.
    pub fn new(law: &LawConfig, nets: Option<NctcNets>) -> Result<Self, BuildError> {
        law.validate().map_err(BuildError::Config)?;
        Ok(match law {
            LawConfig::Pd(c) => Self::Pd(Pd::new(*c).map_err(BuildError::Config)?),
            LawConfig::Lqr(c) => Self::Lqr(Lqr::new(*c).map_err(BuildError::Config)?),
            LawConfig::Nctc(c) | LawConfig::NctcIntegral(c) | LawConfig::NctcArm(c) => {
                let nets = nets.ok_or(BuildError::MissingNets)?;
                Self::Nctc {
                    law: law.id(),
                    nctc: Nctc::new(*c, nets.n_cr, nets.n_u).map_err(BuildError::Config)?,
                }
            }
        })
    }

    /// Build the controller of a decoded controller file with `nets`, which must be the
    /// nets the file names.
    pub fn from_file(
        file: &ControllerView<'_>,
        nets: Option<NctcNets>,
    ) -> Result<Self, BuildError> {
        if let Some(nets) = &nets {
            let named = file.header.nets;
            for (role, expected, net) in [
                ("n_u", named.n_u, &nets.n_u),
                ("n_cr", named.n_cr, &nets.n_cr),
            ] {
                if let Some(expected) = expected {
                    if expected != net.model_crc() {
                        return Err(BuildError::NetCrc {
                            role,
                            expected,
                            found: net.model_crc(),
                        });
                    }
                }
            }
        }
        Self::new(&file.header.law, nets)
    }

    /// Which law.
    pub fn id(&self) -> ControllerId {
        match self {
            Self::Pd(_) => ControllerId::Pd,
            Self::Lqr(_) => ControllerId::Lqr,
            Self::Nctc { law, .. } => *law,
        }
    }
}

impl Controller for AnyController {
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
