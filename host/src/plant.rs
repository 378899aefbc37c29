//! Plants by name, and user parameter sets in TOML.
//!
//! Built-in names: the Furuta sets of `neurocan_shared::plant` (`thesis-lab`, the default,
//! and `qube-servo-2`) and `first-order` (Appendix E). A parameter file overrides any field
//! of a base set:
//!
//! ```toml
//! base = "qube-servo-2"     # optional, default: the --plant name or thesis-lab
//! input = "voltage"         # "torque" (default) or "voltage" (needs a motor)
//! pendulum_mass = 0.03
//! arm_damping = 0.002
//! max_torque = 0.05         # N·m, the actuator's limit (the controllers saturate there)
//! [motor]                   # replaces the base motor as a whole
//! resistance = 8.4
//! torque_constant = 0.042
//! max_voltage = 10.0
//! ```
//!
//! Unknown fields, fields of the wrong type and out-of-range values are errors that name
//! the file and the field.

use std::path::{Path, PathBuf};

use neurocan_shared::plant::furuta::Actuation;
use neurocan_shared::plant::{
    furuta_set, DcMotor, FirstOrderPlant, FurutaParams, FurutaPendulum, ParamError, DEFAULT_PLANT,
    FURUTA_SETS,
};
use serde::Deserialize;
use thiserror::Error;

/// Name of the Appendix E plant.
pub const FIRST_ORDER: &str = "first-order";

/// Why a plant cannot be built.
#[derive(Debug, Error)]
pub enum PlantError {
    /// The name is not a built-in plant.
    #[error("unknown plant `{name}` (known: {known})")]
    Unknown {
        /// The name given.
        name: String,
        /// The names there are.
        known: String,
    },
    /// The parameter file cannot be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The parameter file is not valid TOML for a parameter set.
    #[error("{path}: {message}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parser's message (line, column and field).
        message: String,
    },
    /// A parameter is out of range.
    #[error("{origin}: {source}")]
    Param {
        /// The file or set name.
        origin: String,
        /// Which field and why.
        source: ParamError,
    },
    /// A parameter file was given for a plant that takes none.
    #[error("plant `{0}` has no parameter file")]
    NoParams(String),
}

/// Every plant name, default first.
pub fn plant_names() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = FURUTA_SETS.iter().map(|s| s.name).collect();
    names.push(FIRST_ORDER);
    names
}

fn unknown(name: &str) -> PlantError {
    PlantError::Unknown {
        name: name.to_owned(),
        known: plant_names().join(", "),
    }
}

/// A plant the simulator can run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Plant {
    /// A rotary pendulum.
    Furuta(FurutaPendulum),
    /// The Appendix E plant.
    FirstOrder(FirstOrderPlant),
}

/// A Furuta parameter file (every field optional; see the module doc).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ParamFile {
    base: Option<String>,
    input: Option<Actuation>,
    arm_mass: Option<f64>,
    arm_length: Option<f64>,
    arm_com: Option<f64>,
    arm_inertia: Option<f64>,
    rotor_inertia: Option<f64>,
    pendulum_mass: Option<f64>,
    pendulum_length: Option<f64>,
    pendulum_com: Option<f64>,
    pendulum_inertia: Option<f64>,
    pendulum_axial_inertia: Option<f64>,
    arm_damping: Option<f64>,
    pendulum_damping: Option<f64>,
    gravity: Option<f64>,
    max_torque: Option<f64>,
    motor: Option<DcMotor>,
}

impl ParamFile {
    fn apply(&self, p: &mut FurutaParams) {
        let fields: [(&Option<f64>, &mut f64); 14] = [
            (&self.arm_mass, &mut p.arm_mass),
            (&self.arm_length, &mut p.arm_length),
            (&self.arm_com, &mut p.arm_com),
            (&self.arm_inertia, &mut p.arm_inertia),
            (&self.rotor_inertia, &mut p.rotor_inertia),
            (&self.pendulum_mass, &mut p.pendulum_mass),
            (&self.pendulum_length, &mut p.pendulum_length),
            (&self.pendulum_com, &mut p.pendulum_com),
            (&self.pendulum_inertia, &mut p.pendulum_inertia),
            (&self.pendulum_axial_inertia, &mut p.pendulum_axial_inertia),
            (&self.arm_damping, &mut p.arm_damping),
            (&self.pendulum_damping, &mut p.pendulum_damping),
            (&self.gravity, &mut p.gravity),
            (&self.max_torque, &mut p.max_torque),
        ];
        for (value, slot) in fields {
            if let Some(v) = value {
                *slot = *v;
            }
        }
        if let Some(m) = self.motor {
            p.motor = Some(m);
        }
    }
}

/// A Furuta pendulum: the built-in set `name` (default [`DEFAULT_PLANT`]), overridden by the
/// parameter file `params` if given. Returns the pendulum and a one-line description.
pub fn furuta(
    name: Option<&str>,
    params: Option<&Path>,
) -> Result<(FurutaPendulum, String), PlantError> {
    let mut file = ParamFile::default();
    let mut text_crc = 0;
    if let Some(path) = params {
        let text = std::fs::read_to_string(path).map_err(|source| PlantError::Io {
            path: path.to_owned(),
            source,
        })?;
        text_crc = neurocan_shared::model::FILE_CRC.checksum(text.as_bytes());
        file = toml::from_str(&text).map_err(|e| PlantError::Toml {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
    }
    let base = file
        .base
        .as_deref()
        .or(name)
        .unwrap_or(DEFAULT_PLANT)
        .to_owned();
    let set = furuta_set(&base).ok_or_else(|| unknown(&base))?;
    let mut p = set.params;
    file.apply(&mut p);
    let actuation = file.input.unwrap_or(Actuation::Torque);
    let origin = params.map_or_else(|| base.clone(), |p| p.display().to_string());
    let plant =
        FurutaPendulum::with_actuation(p, actuation).map_err(|source| PlantError::Param {
            origin: origin.clone(),
            source,
        })?;
    let description = match params {
        // The file's name and the CRC of its text, never its path: the description goes
        // into artefacts, whose bytes must not depend on the folder a run was made in.
        Some(path) => format!(
            "{base} with overrides from {} (text CRC-32 {text_crc:#010x})",
            artefact_name(path)
        ),
        None => format!("{base} ({})", set.source),
    };
    Ok((plant, description))
}

/// How an input file is named in an artefact: its file name only (a path would make the
/// artefact's bytes depend on the folder the run was made in, and leak the machine's layout).
pub fn artefact_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Any plant by name (parameter files apply to Furuta plants only).
pub fn by_name(name: &str, params: Option<&Path>) -> Result<Plant, PlantError> {
    if name == FIRST_ORDER {
        if params.is_some() {
            return Err(PlantError::NoParams(name.to_owned()));
        }
        return Ok(Plant::FirstOrder(FirstOrderPlant::THESIS));
    }
    if furuta_set(name).is_none() {
        return Err(unknown(name));
    }
    Ok(Plant::Furuta(furuta(Some(name), params)?.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("neurocan-plant-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn overrides_apply_on_the_base_set() {
        let path = write(
            "ok.toml",
            "base = \"qube-servo-2\"\npendulum_mass = 0.03\ninput = \"voltage\"\n",
        );
        let (plant, _) = furuta(None, Some(&path)).unwrap();
        assert_eq!(plant.params().pendulum_mass, 0.03);
        assert_eq!(plant.params().arm_length, 0.085);
        assert_eq!(plant.actuation(), Actuation::Voltage);
    }

    #[test]
    fn errors_name_the_field() {
        let unknown_field = write("typo.toml", "pendulum_mas = 0.03\n");
        let e = furuta(None, Some(&unknown_field)).unwrap_err().to_string();
        assert!(e.contains("pendulum_mas") && e.contains("typo.toml"), "{e}");
        let wrong_type = write("type.toml", "arm_length = \"long\"\n");
        let e = furuta(None, Some(&wrong_type)).unwrap_err().to_string();
        assert!(e.contains("arm_length") && e.contains("line 1"), "{e}");
        let negative = write("neg.toml", "arm_damping = -1.0\n");
        let e = furuta(None, Some(&negative)).unwrap_err().to_string();
        assert!(e.contains("arm_damping") && e.contains("neg.toml"), "{e}");
        let e = by_name("furuta-xl", None).unwrap_err().to_string();
        assert!(e.contains("furuta-xl") && e.contains("thesis-lab"), "{e}");
        let no_motor = write("motor.toml", "input = \"voltage\"\n");
        let e = furuta(Some("thesis-lab"), Some(&no_motor))
            .unwrap_err()
            .to_string();
        assert!(e.contains("motor"), "{e}");
    }
}
