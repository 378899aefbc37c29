//! A config's recorded data: identification from a rig's logs instead of a simulated plant.
//!
//! ```toml
//! [data.recorded]
//! format = "csv"                       # or "candump"
//! files = ["run1.csv", "run2.csv"]     # one training cycle per file, in order (relative to the config)
//! upright = ["drop1.csv", "drop2.csv"] # near-upright drop records for the controller design (optional)
//! upright_format = "candump"           # the upright records' format when it is not `format` (optional)
//! upright_delay = 1                    # samples of sensor delay in the upright records' loop (default 0)
//! upright_filter = { kind = "state-variable", sigma = 2.0 }   # the default; or { kind = "derivative" }
//! test = "held-out.csv"                # the rig's own held-out log for the simulation test (optional)
//! filter = { kind = "savitzky-golay", half_window = 15, order = 4 }   # the default; or { kind = "central-difference" }
//! derive = "missing"                   # csv: derive rates only where a column is missing, or "always"
//! node = 1                             # candump: the node whose loop was logged
//! period = 0.01                        # candump: lockstep logs, sample k at k·period (default: the log's time stamps)
//! ```
//!
//! Each file is one training cycle, split into the config's train/validation/test blocks.
//! The input's unit must be the plant's: a `u[V]` column (or a log of a voltage-driven
//! loop) given to a torque-driven plant is refused, naming the file and the column.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::candump::{read_log, CandumpError};
use super::csv_file::{read_csv_with, CsvError, Derive};
use super::{DerivativeFilter, InputUnit, Trajectory};
use crate::can::dbc::DbcError;

/// The log format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecordedFormat {
    /// The documented CSV format (`crate::data::csv_file`).
    Csv,
    /// A `candump -L` log of the CAN loop (`crate::data::candump`).
    Candump,
}

/// When to derive rates and accelerations from a CSV's angles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DeriveConfig {
    /// Only for missing columns.
    #[default]
    Missing,
    /// Always (logged rates are ignored).
    Always,
}

/// The `[data.recorded]` table.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedConfig {
    /// The log format.
    pub format: RecordedFormat,
    /// One file per training cycle.
    pub files: Vec<PathBuf>,
    /// Near-upright records, one per file: drop records (the pendulum let go near the top
    /// with the motor driven, logged until it has fallen) to start a rig with no
    /// controller, or closed-loop logs of the balanced pendulum under a known excitation
    /// (`neurocan excite`, `neurocan scenario --excite … --log`). The controller design's
    /// near-upright identifier is trained on these (each cut where |β| passes 70°).
    /// Without them the design works from the main identifier (`files`), whose data need
    /// not reach upright.
    #[serde(default)]
    pub upright: Vec<PathBuf>,
    /// The format of the `upright` records when it differs from `format` (a rig cycle's
    /// closed-loop candump logs beside open-loop CSV logs).
    #[serde(default)]
    pub upright_format: Option<RecordedFormat>,
    /// Samples of sensor delay in the loop that logged the `upright` records: a logged state
    /// is `d` samples old, so the input that moves it from sample `k` to `k + 1` is the one
    /// logged at `k − d` ([`Trajectory::delay_input`]). A rig cycle sets it to the bootstrap
    /// config's `[control] delay`.
    #[serde(default)]
    pub upright_delay: usize,
    /// How the `upright` records become training pairs: through the state-variable filter
    /// (the default: angles, rates, accelerations and input filtered alike,
    /// [`super::state_variable`]), or the `filter`'s derivatives beside the raw input.
    #[serde(default)]
    pub upright_filter: UprightFilter,
    /// A held-out log of the rig (never trained on): the identifier's simulation test runs
    /// on it, from its first state under its own input. Without it the test runs on the
    /// configured plant's response to `[test] signal`, which is not the rig.
    #[serde(default)]
    pub test: Option<PathBuf>,
    /// How rates and accelerations are derived from angles.
    #[serde(default)]
    pub filter: DerivativeFilter,
    /// CSV: when to derive.
    #[serde(default)]
    pub derive: DeriveConfig,
    /// candump: the node whose loop was logged.
    #[serde(default = "default_node")]
    pub node: u8,
    /// candump: the sample period of a lockstep log (s).
    #[serde(default)]
    pub period: Option<f64>,
}

fn default_node() -> u8 {
    1
}

/// How near-upright records become the design model's training pairs.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind", deny_unknown_fields)]
pub enum UprightFilter {
    /// Every signal through one Gaussian kernel of standard deviation `sigma` sample periods
    /// ([`super::state_variable`]): the regression keeps the plant's equation under a fast
    /// input, as a closed loop with an excitation has.
    StateVariable {
        /// The kernel's standard deviation, in sample periods (above 0, at most 20).
        #[serde(default = "default_sigma")]
        sigma: f64,
    },
    /// The `[data.recorded] filter`'s rates and accelerations beside the raw input, as the
    /// main identifier's logs are read.
    Derivative,
}

fn default_sigma() -> f64 {
    2.0
}

impl Default for UprightFilter {
    /// The state-variable filter with `sigma` = 2 sample periods.
    fn default() -> Self {
        Self::StateVariable {
            sigma: default_sigma(),
        }
    }
}

/// Why recorded data cannot be used.
#[derive(Debug, Error)]
pub enum RecordedError {
    /// A setting is wrong (the message names it).
    #[error("[data.recorded] {0}")]
    Config(String),
    /// A file cannot be opened.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A CSV is not in the documented format.
    #[error("{path}: {source}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// The line, column and what is wrong.
        source: CsvError,
    },
    /// A log cannot be read.
    #[error(transparent)]
    Candump(#[from] CandumpError),
    /// A near-upright record the state-variable filter refuses.
    #[error("{path}: {source}")]
    Filter {
        /// The record.
        path: PathBuf,
        /// Why.
        source: super::state_variable::StateVariableError,
    },
    /// The DBC cannot be read.
    #[error(transparent)]
    Dbc(#[from] DbcError),
    /// The input's unit is not the plant's.
    #[error("{path}: the input column is u[{found}] but the plant takes u[{expected}] ({why})")]
    Unit {
        /// The file.
        path: PathBuf,
        /// The unit in the file.
        found: &'static str,
        /// The plant's.
        expected: &'static str,
        /// What to change.
        why: &'static str,
    },
}

impl RecordedConfig {
    /// Check the settings.
    pub fn validate(&self) -> Result<(), RecordedError> {
        if self.files.is_empty() {
            return Err(RecordedError::Config("`files` names no file".into()));
        }
        self.filter.validate().map_err(RecordedError::Config)?;
        if let UprightFilter::StateVariable { sigma } = self.upright_filter {
            if !(sigma.is_finite() && sigma > 0.0 && sigma <= 20.0) {
                return Err(RecordedError::Config(format!(
                    "`upright_filter` sigma = {sigma} must be above 0 and at most 20 (sample periods)"
                )));
            }
        }
        if self.node > 15 {
            return Err(RecordedError::Config(format!(
                "`node` = {} is not a node id (0..=15)",
                self.node
            )));
        }
        if let Some(p) = self.period {
            if !(p.is_finite() && p > 0.0) {
                return Err(RecordedError::Config(format!(
                    "`period` = {p} must be positive and finite (s)"
                )));
            }
        }
        Ok(())
    }

    /// Read every training file (`files`, paths relative to `base_dir`) for a plant whose
    /// input is `unit`.
    pub fn load(
        &self,
        base_dir: &Path,
        unit: InputUnit,
    ) -> Result<Vec<(PathBuf, Trajectory)>, RecordedError> {
        self.load_files(&self.files, self.format, base_dir, unit)
    }

    /// Read the near-upright records (`upright`; empty when there are none), each checked
    /// for identifiability ([`super::candump::check_identifiable`]) and then re-paired for
    /// the loop's delay and filtered as `upright_filter` says.
    pub fn load_upright(
        &self,
        base_dir: &Path,
        unit: InputUnit,
    ) -> Result<Vec<(PathBuf, Trajectory)>, RecordedError> {
        let format = self.upright_format.unwrap_or(self.format);
        let records = self.load_files(&self.upright, format, base_dir, unit)?;
        records
            .into_iter()
            .map(|(path, t)| {
                let t = t.delay_input(self.upright_delay);
                // A closed-loop log of a state feedback alone cannot tell the plant from the
                // law: every record must have an input a linear state feedback does not
                // explain. Checked on the record as logged, before any filter.
                super::candump::check_identifiable(&path, &t)?;
                match self.upright_filter {
                    UprightFilter::Derivative => Ok((path, t)),
                    UprightFilter::StateVariable { sigma } => {
                        match super::state_variable::filter(&t, sigma) {
                            Ok(t) => Ok((path, t)),
                            Err(source) => Err(RecordedError::Filter { path, source }),
                        }
                    }
                }
            })
            .collect()
    }

    /// Read the held-out test log (`test`), if one is named.
    pub fn load_test(
        &self,
        base_dir: &Path,
        unit: InputUnit,
    ) -> Result<Option<(PathBuf, Trajectory)>, RecordedError> {
        let Some(file) = &self.test else {
            return Ok(None);
        };
        Ok(self
            .load_files(std::slice::from_ref(file), self.format, base_dir, unit)?
            .pop())
    }

    fn load_files(
        &self,
        files: &[PathBuf],
        format: RecordedFormat,
        base_dir: &Path,
        unit: InputUnit,
    ) -> Result<Vec<(PathBuf, Trajectory)>, RecordedError> {
        self.validate()?;
        let db = match format {
            RecordedFormat::Candump => Some(crate::can::dbc::embedded()?),
            RecordedFormat::Csv => None,
        };
        let mut out = Vec::with_capacity(files.len());
        for file in files {
            let path = base_dir.join(file);
            let t = match &db {
                Some(db) => read_log(&path, db, self.node, unit, self.filter, self.period)?,
                None => {
                    let f = std::fs::File::open(&path).map_err(|source| RecordedError::Io {
                        path: path.clone(),
                        source,
                    })?;
                    let derive = match self.derive {
                        DeriveConfig::Missing => Derive::Missing,
                        DeriveConfig::Always => Derive::Always,
                    };
                    read_csv_with(std::io::BufReader::new(f), self.filter, derive).map_err(
                        |source| RecordedError::Csv {
                            path: path.clone(),
                            source,
                        },
                    )?
                }
            };
            if t.input_unit != unit {
                return Err(RecordedError::Unit {
                    path,
                    found: t.input_unit.header_unit(),
                    expected: unit.header_unit(),
                    why: match unit {
                        InputUnit::Torque => {
                            "a voltage log needs `input = \"voltage\"` in the plant's parameter file"
                        }
                        InputUnit::Voltage => "the plant is voltage-driven; log the voltage",
                    },
                });
            }
            out.push((path, t));
        }
        Ok(out)
    }
}
