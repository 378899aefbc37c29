//! What the control stage of `neurocan train` writes so that its controllers deploy, and how
//! the tools read it back.
//!
//! Next to the nets `n_u.ncan` and `n_cr.ncan`, one controller file per designed law
//! (`controller-LAW.ncan`, [`controller_file_name`]) and `deployment.json` ([`Deployment`]):
//! the plant the report used (parameters, actuation, integrator), the experiment settings,
//! every file with its CRC, each controller's nominal results as the report's table has
//! them, and what produced the folder. `neurocan plant|scenario|deploy|twin --dir OUT` and
//! `cargo xtask qemu|hil` take everything from it, so the bus plant is the report's plant
//! and a controller on the node runs the report's experiment.
//!
//! The rule a caller relies on: [`Deployment::load`] checks that every file it names is
//! there and has the CRC it names, so a folder mixed from two runs is refused by name.

use std::path::{Path, PathBuf};

use neurocan_shared::control::ControllerId;
use neurocan_shared::model::controller::{decode_controller, ControllerFile, NetCrcs};
use neurocan_shared::model::{self, ModelFile, ModelFileError, NetworkKind};
use neurocan_shared::plant::furuta::Actuation;
use neurocan_shared::plant::{FurutaParams, FurutaPendulum, Integrator};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::experiment::{Case, Experiment, ExperimentSettings, Plant};
use super::metrics::Metrics;

/// The deployment description's file name in an output folder.
pub const DEPLOYMENT_FILE: &str = "deployment.json";
/// The format version of [`Deployment`].
pub const DEPLOYMENT_FORMAT: u32 = 1;
/// File name of the inverse-dynamics net.
pub const N_U_FILE: &str = "n_u.ncan";
/// File name of the computed-reference net.
pub const N_CR_FILE: &str = "n_cr.ncan";
/// File name of the identified model a delay predictor runs (the upright identifier).
pub const MODEL_FILE: &str = "identifier_upright.ncan";

/// The file name of law `id`'s controller file.
pub fn controller_file_name(id: ControllerId) -> String {
    format!("controller-{}.ncan", id.name())
}

/// Why a deployment cannot be written or read.
#[derive(Debug, Error)]
pub enum DeployError {
    /// A file cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `deployment.json` does not parse.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's message (line, column, field).
        message: String,
    },
    /// A file's contents do not match what `deployment.json` says.
    #[error("{path}: {message}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// The law is not in the deployment.
    #[error("{dir}: no controller for law `{law}` (the folder has: {known})")]
    UnknownLaw {
        /// The folder.
        dir: PathBuf,
        /// The law asked for.
        law: String,
        /// The laws there are.
        known: String,
    },
}

/// A file of the deployment: its name in the folder and its CRC.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileEntry {
    /// File name, relative to the folder.
    pub file: String,
    /// The file's CRC-32 (`0x…`).
    pub crc: String,
}

impl FileEntry {
    fn new(file: &str, crc: u32) -> Self {
        Self {
            file: file.to_owned(),
            crc: format!("{crc:#010x}"),
        }
    }
}

/// One experiment's nominal result of a controller, as the report's table shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalResult {
    /// `setpoint` or `servo`.
    pub experiment: Experiment,
    /// The metrics of the run.
    pub metrics: Metrics,
}

/// One designed controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerEntry {
    /// The law.
    pub law: ControllerId,
    /// Its controller file.
    pub file: FileEntry,
    /// Its nominal results.
    pub nominal: Vec<NominalResult>,
}

/// The plant of the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantEntry {
    /// Where the parameters come from (set name and parameter file).
    pub description: String,
    /// Every parameter.
    pub params: FurutaParams,
    /// What the input is.
    pub actuation: Actuation,
}

/// What produced the folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Producer {
    /// Tool and version.
    pub tool: String,
    /// CRC-32 of the `neurocan` binary that ran (`0x…`): `cargo xtask` reuses a folder only
    /// when it was written by the binary it has just built.
    pub binary_crc: String,
    /// The config the run read.
    pub config: String,
}

/// `deployment.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deployment {
    /// [`DEPLOYMENT_FORMAT`].
    pub format: u32,
    /// What produced it.
    pub producer: Producer,
    /// The plant.
    pub plant: PlantEntry,
    /// The experiments (integrator period and sub-steps included).
    pub settings: ExperimentSettings,
    /// `n_u`.
    pub n_u: FileEntry,
    /// `n_CR`.
    pub n_cr: FileEntry,
    /// The identified model the controllers' delay predictors run (when they have one).
    #[serde(default)]
    pub model: Option<FileEntry>,
    /// Every designed controller, in table order.
    pub controllers: Vec<ControllerEntry>,
}

/// A controller loaded from a deployment: the entry and the bytes of its files.
#[derive(Clone, Debug, PartialEq)]
pub struct DeployedController {
    /// The entry.
    pub entry: ControllerEntry,
    /// The controller file.
    pub controller: Vec<u8>,
    /// `n_u` and `n_CR`, if the law runs nets.
    pub nets: Option<(Vec<u8>, Vec<u8>)>,
    /// The identified model, if the controller has a delay predictor.
    pub model: Option<Vec<u8>>,
}

/// CRC-32 of the running executable, `0x…` (empty if it cannot be read).
pub fn own_binary_crc() -> String {
    std::env::current_exe()
        .and_then(std::fs::read)
        .map(|bytes| format!("{:#010x}", model::FILE_CRC.checksum(&bytes)))
        .unwrap_or_default()
}

fn read(path: &Path) -> Result<Vec<u8>, DeployError> {
    std::fs::read(path).map_err(|source| DeployError::Io {
        path: path.to_owned(),
        source,
    })
}

fn checked(dir: &Path, entry: &FileEntry) -> Result<Vec<u8>, DeployError> {
    let path = dir.join(&entry.file);
    let bytes = read(&path)?;
    let decoded = match model::file_kind(&bytes) {
        Ok(NetworkKind::Controller) => decode_controller(&bytes).map(|v| v.crc),
        Ok(_) => model::decode(&bytes).map(|v| v.crc),
        Err(e) => Err(e),
    };
    let crc = decoded.map_err(|e| DeployError::Mismatch {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let named = format!("{crc:#010x}");
    if named != entry.crc {
        return Err(DeployError::Mismatch {
            path,
            message: format!(
                "CRC {named}, {DEPLOYMENT_FILE} names {} (files of two runs mixed?)",
                entry.crc
            ),
        });
    }
    Ok(bytes)
}

impl Deployment {
    /// The description of a control stage's outputs.
    pub fn new(
        producer: Producer,
        plant: PlantEntry,
        settings: ExperimentSettings,
        n_u: &ModelFile,
        n_cr: &ModelFile,
        model: Option<&ModelFile>,
        controllers: Vec<(ControllerId, &ControllerFile, Vec<NominalResult>)>,
    ) -> Result<Self, String> {
        let crc = |bytes: Result<Vec<u8>, ModelFileError>| -> Result<u32, String> {
            bytes.map(|b| stored_crc(&b)).map_err(|e| e.to_string())
        };
        let controllers = controllers
            .into_iter()
            .map(|(law, file, nominal)| {
                Ok(ControllerEntry {
                    law,
                    file: FileEntry::new(&controller_file_name(law), crc(file.to_bytes())?),
                    nominal,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(Self {
            format: DEPLOYMENT_FORMAT,
            producer,
            plant,
            settings,
            n_u: FileEntry::new(N_U_FILE, crc(n_u.to_bytes())?),
            n_cr: FileEntry::new(N_CR_FILE, crc(n_cr.to_bytes())?),
            model: model
                .map(|m| Ok::<_, String>(FileEntry::new(MODEL_FILE, crc(m.to_bytes())?)))
                .transpose()?,
            controllers,
        })
    }

    /// Read `DIR/deployment.json` and check every file it names (see the module doc).
    pub fn load(dir: &Path) -> Result<Self, DeployError> {
        let path = dir.join(DEPLOYMENT_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| DeployError::Io {
            path: path.clone(),
            source,
        })?;
        let mut de = serde_json::Deserializer::from_str(&text);
        let deployment: Self =
            serde_path_to_error::deserialize(&mut de).map_err(|e| DeployError::Json {
                path: path.clone(),
                message: format!("field {}: {}", e.path(), e.inner()),
            })?;
        if deployment.format != DEPLOYMENT_FORMAT {
            return Err(DeployError::Json {
                path,
                message: format!(
                    "format {} (this build reads {DEPLOYMENT_FORMAT})",
                    deployment.format
                ),
            });
        }
        checked(dir, &deployment.n_u)?;
        checked(dir, &deployment.n_cr)?;
        if let Some(model) = &deployment.model {
            checked(dir, model)?;
        }
        for c in &deployment.controllers {
            let bytes = checked(dir, &c.file)?;
            let view = decode_controller(&bytes).map_err(|e| DeployError::Mismatch {
                path: dir.join(&c.file.file),
                message: e.to_string(),
            })?;
            if view.header.law.id() != c.law {
                return Err(DeployError::Mismatch {
                    path: dir.join(&c.file.file),
                    message: format!(
                        "a {} controller, {DEPLOYMENT_FILE} says {}",
                        view.header.law.id(),
                        c.law
                    ),
                });
            }
        }
        Ok(deployment)
    }

    /// Write it as `DIR/deployment.json`.
    pub fn write(&self, dir: &Path) -> Result<PathBuf, DeployError> {
        let path = dir.join(DEPLOYMENT_FILE);
        let text = serde_json::to_string_pretty(self).map_err(|e| DeployError::Json {
            path: path.clone(),
            message: e.to_string(),
        })?;
        crate::fs::write_atomic(&path, format!("{text}\n").as_bytes()).map_err(|source| {
            DeployError::Io {
                path: path.clone(),
                source,
            }
        })?;
        Ok(path)
    }

    /// The plant the report used, at its integrator.
    pub fn plant(&self) -> Result<Plant, String> {
        let pendulum = FurutaPendulum::with_actuation(self.plant.params, self.plant.actuation)
            .map_err(|e| format!("deployment plant: {e}"))?;
        let integrator = Integrator::new(self.settings.period, self.settings.substeps)
            .map_err(|e| format!("deployment integrator: {e}"))?;
        Ok(Plant {
            pendulum,
            integrator,
        })
    }

    /// The nominal closed-loop scenario of `experiment`.
    pub fn scenario(&self, experiment: Experiment) -> neurocan_firmware::twin::Scenario {
        experiment.scenario(&self.settings, &Case::nominal())
    }

    /// The controller of law `law` with its files, from folder `dir`.
    pub fn controller(
        &self,
        dir: &Path,
        law: ControllerId,
    ) -> Result<DeployedController, DeployError> {
        let entry = self
            .controllers
            .iter()
            .find(|c| c.law == law)
            .cloned()
            .ok_or_else(|| DeployError::UnknownLaw {
                dir: dir.to_owned(),
                law: law.name().to_owned(),
                known: self
                    .controllers
                    .iter()
                    .map(|c| c.law.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            })?;
        let controller = checked(dir, &entry.file)?;
        let nets = if law.needs_nets() {
            Some((checked(dir, &self.n_u)?, checked(dir, &self.n_cr)?))
        } else {
            None
        };
        let predicted = decode_controller(&controller)
            .map(|v| v.header.predictor.is_some())
            .unwrap_or(false);
        let model = match (&self.model, predicted) {
            (Some(m), true) => Some(checked(dir, m)?),
            (None, true) => {
                return Err(DeployError::Mismatch {
                    path: dir.join(&entry.file.file),
                    message: format!("has a delay predictor but {DEPLOYMENT_FILE} names no model"),
                })
            }
            (_, false) => None,
        };
        Ok(DeployedController {
            entry,
            controller,
            nets,
            model,
        })
    }

    /// The CRCs of `n_u` and `n_cr`, as a controller file names them.
    pub fn net_crcs(n_u: &ModelFile, n_cr: &ModelFile) -> Result<NetCrcs, ModelFileError> {
        Ok(NetCrcs {
            n_u: Some(stored_crc(&n_u.to_bytes()?)),
            n_cr: Some(stored_crc(&n_cr.to_bytes()?)),
            model: None,
        })
    }
}

/// The CRC stored in the last four bytes of an encoded file (0 for fewer bytes).
pub fn stored_crc(file: &[u8]) -> u32 {
    file.len()
        .checked_sub(4)
        .and_then(|at| file.get(at..))
        .map_or(0, |c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}
