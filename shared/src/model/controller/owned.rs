//! Owned controller files for the host: build, inspect, and move to and from JSON.
//!
//! [`ControllerFile`]'s serde form is the JSON of `neurocan model export --json`; converting
//! it to bytes always goes through [`super::encode_controller`], so JSON that would make an
//! invalid controller is refused with the decoder's own error. In JSON the net CRCs are hex
//! strings (`"0x1a2b3c4d"`), as every tool prints them.

use serde::{Deserialize, Serialize};

use super::{
    decode_controller, encode_controller, encoded_controller_len, ControllerHeader, NetCrcs,
};
use crate::control::{LawConfig, Predictor};
use crate::model::{ModelFileError, NetworkKind, FORMAT_VERSION};

/// An owned controller file.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControllerFile {
    /// Format version the JSON was written for (informational on import).
    #[serde(default = "current_version")]
    pub format_version: u16,
    /// Always `controller`.
    pub kind: NetworkKind,
    /// Short name.
    pub name: String,
    /// Free-text provenance.
    pub provenance: String,
    /// The law and its configuration.
    pub law: LawConfig,
    /// The nets the law runs.
    pub nets: NetCrcs,
    /// A delay compensator in front of the law.
    #[serde(default)]
    pub predictor: Option<Predictor>,
}

fn current_version() -> u16 {
    FORMAT_VERSION
}

impl ControllerFile {
    /// A controller file for `law` running the nets `nets`.
    pub fn new(name: &str, provenance: &str, law: LawConfig, nets: NetCrcs) -> Self {
        Self {
            format_version: FORMAT_VERSION,
            kind: NetworkKind::Controller,
            name: name.to_owned(),
            provenance: provenance.to_owned(),
            law,
            nets,
            predictor: None,
        }
    }

    /// The same controller with a delay compensator running the model with CRC `model`.
    pub fn with_predictor(mut self, predictor: Predictor, model: u32) -> Self {
        self.predictor = Some(predictor);
        self.nets.model = Some(model);
        self
    }

    /// The borrowed header.
    pub fn header(&self) -> ControllerHeader<'_> {
        ControllerHeader {
            kind: self.kind,
            name: &self.name,
            provenance: &self.provenance,
            law: self.law,
            nets: self.nets,
            predictor: self.predictor,
        }
    }

    /// Encode to the binary file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelFileError> {
        if self.format_version != FORMAT_VERSION {
            return Err(ModelFileError::UnsupportedVersion(self.format_version));
        }
        let header = self.header();
        let len = encoded_controller_len(&header).map_err(ModelFileError::Encode)?;
        let mut out = vec![0u8; len];
        let written = encode_controller(&header, &mut out).map_err(ModelFileError::Encode)?;
        out.truncate(written);
        Ok(out)
    }

    /// Decode and validate a binary controller file.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ModelFileError> {
        let view = decode_controller(bytes).map_err(ModelFileError::Decode)?;
        let h = &view.header;
        Ok(Self {
            format_version: FORMAT_VERSION,
            kind: h.kind,
            name: h.name.to_owned(),
            provenance: h.provenance.to_owned(),
            law: h.law,
            nets: h.nets,
            predictor: h.predictor,
        })
    }

    /// The JSON form, pretty-printed.
    pub fn to_json(&self) -> String {
        // Strings, finite numbers (validated files hold no others), enums: cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Parse the JSON form; an error names the field. Call [`Self::to_bytes`] to validate
    /// the controller itself.
    pub fn from_json(text: &str) -> Result<Self, ModelFileError> {
        let mut de = serde_json::Deserializer::from_str(text);
        let file: Self =
            serde_path_to_error::deserialize(&mut de).map_err(|e| ModelFileError::Json {
                path: e.path().to_string(),
                message: e.inner().to_string(),
            })?;
        de.end().map_err(|e| ModelFileError::Json {
            path: ".".to_owned(),
            message: e.to_string(),
        })?;
        Ok(file)
    }
}
