//! Owned model files for the host: build, inspect, and move to and from JSON.
//!
//! [`ModelFile`] holds the same fields as a decoded [`ModelView`](super::ModelView) in owned
//! form. Its serde form is the JSON a user sees with `neurocan model export --json` and gives
//! to `neurocan model import`; converting it to bytes always goes through [`super::encode`],
//! so a JSON file that would make an invalid model is refused with the decoder's own error.

use serde::{Deserialize, Serialize};

use super::{
    decode, encode, encoded_len, Activation, Affine, DecodeError, EncodeError, Interval, Layer,
    ModelHeader, NetworkKind, FORMAT_VERSION, MAX_IO, MAX_LAYERS, MAX_PARAMS,
};

/// An owned model: header fields and weights.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Format version the JSON was written for (informational on import: the bytes are
    /// always written in [`FORMAT_VERSION`]).
    #[serde(default = "current_version")]
    pub format_version: u16,
    /// Network kind.
    pub kind: NetworkKind,
    /// Short name.
    pub name: String,
    /// Free-text provenance.
    pub provenance: String,
    /// Layers, input first.
    pub layers: Vec<Layer>,
    /// Input normalisation, one per input.
    pub input_norm: Vec<Affine>,
    /// Output de-normalisation, one per output.
    pub output_denorm: Vec<Affine>,
    /// Training envelope, one per input.
    pub envelope: Vec<Interval>,
    /// Kind-specific scalars.
    #[serde(default)]
    pub params: Vec<f32>,
    /// Weights in file order (see the module doc of [`super`]).
    pub weights: Vec<f32>,
}

fn current_version() -> u16 {
    FORMAT_VERSION
}

/// Why an owned model cannot become a file, or a file an owned model.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModelFileError {
    /// A list is longer than the format allows.
    TooMany {
        /// Which list.
        what: &'static str,
        /// Its length.
        found: usize,
        /// The format's limit.
        limit: usize,
    },
    /// The JSON declares a format version this build does not write.
    UnsupportedVersion(u16),
    /// Encoding refused the model.
    Encode(EncodeError),
    /// Decoding refused the bytes.
    Decode(DecodeError),
    /// The JSON does not fit the schema; `path` names the field (`weights[3]`,
    /// `layers[0].activation`, or `.` for the whole document, which the message omits).
    Json {
        /// Path of the offending field.
        path: String,
        /// What is wrong with it, with line and column.
        message: String,
    },
}

impl core::fmt::Display for ModelFileError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TooMany { what, found, limit } => {
                write!(f, "{what}: {found} entries, the format allows {limit}")
            }
            Self::UnsupportedVersion(v) => write!(
                f,
                "format_version {v} is not supported (this build writes {FORMAT_VERSION})"
            ),
            Self::Encode(e) => e.fmt(f),
            Self::Decode(e) => e.fmt(f),
            Self::Json { path, message } if path == "." => write!(f, "{message}"),
            Self::Json { path, message } => write!(f, "field {path}: {message}"),
        }
    }
}

impl std::error::Error for ModelFileError {}

fn bounded<T: Clone, const N: usize>(
    what: &'static str,
    items: &[T],
) -> Result<heapless::Vec<T, N>, ModelFileError> {
    heapless::Vec::from_slice(items).map_err(|_| ModelFileError::TooMany {
        what,
        found: items.len(),
        limit: N,
    })
}

impl ModelFile {
    /// The borrowed header for these fields.
    pub fn header(&self) -> Result<ModelHeader<'_>, ModelFileError> {
        Ok(ModelHeader {
            kind: self.kind,
            name: &self.name,
            provenance: &self.provenance,
            layers: bounded::<_, MAX_LAYERS>("layers", &self.layers)?,
            input_norm: bounded::<_, MAX_IO>("input_norm", &self.input_norm)?,
            output_denorm: bounded::<_, MAX_IO>("output_denorm", &self.output_denorm)?,
            envelope: bounded::<_, MAX_IO>("envelope", &self.envelope)?,
            params: bounded::<_, MAX_PARAMS>("params", &self.params)?,
        })
    }

    /// Encode to the binary model file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelFileError> {
        if self.format_version != FORMAT_VERSION {
            return Err(ModelFileError::UnsupportedVersion(self.format_version));
        }
        let header = self.header()?;
        let len = encoded_len(&header, self.weights.len()).map_err(ModelFileError::Encode)?;
        let mut out = vec![0u8; len];
        let written = encode(&header, &self.weights, &mut out).map_err(ModelFileError::Encode)?;
        out.truncate(written);
        Ok(out)
    }

    /// Decode and validate a binary model file.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ModelFileError> {
        let view = decode(bytes).map_err(ModelFileError::Decode)?;
        let h = &view.header;
        Ok(Self {
            format_version: FORMAT_VERSION,
            kind: h.kind,
            name: h.name.to_owned(),
            provenance: h.provenance.to_owned(),
            layers: h.layers.to_vec(),
            input_norm: h.input_norm.to_vec(),
            output_denorm: h.output_denorm.to_vec(),
            envelope: h.envelope.to_vec(),
            params: h.params.to_vec(),
            weights: view.weights.iter().collect(),
        })
    }

    /// The JSON form, pretty-printed.
    pub fn to_json(&self) -> String {
        // A ModelFile holds only strings, numbers, lists and unit enums: serialising it
        // cannot fail, but non-finite floats would become null, so callers validate first.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Parse the JSON form (no validation beyond the JSON schema; call [`Self::to_bytes`]
    /// to validate the model itself). An error names the field it is about.
    pub fn from_json(text: &str) -> Result<Self, ModelFileError> {
        let mut de = serde_json::Deserializer::from_str(text);
        let model: Self =
            serde_path_to_error::deserialize(&mut de).map_err(|e| ModelFileError::Json {
                path: e.path().to_string(),
                message: e.inner().to_string(),
            })?;
        de.end().map_err(|e| ModelFileError::Json {
            path: ".".to_owned(),
            message: e.to_string(),
        })?;
        Ok(model)
    }

    /// A two-layer MLP description with identity normalisation and an unbounded envelope,
    /// for building models in code.
    pub fn mlp(
        name: &str,
        inputs: u16,
        hidden: u16,
        outputs: u16,
        hidden_activation: Activation,
        output_bias: bool,
        weights: Vec<f32>,
    ) -> Self {
        Self {
            format_version: FORMAT_VERSION,
            kind: NetworkKind::Mlp,
            name: name.to_owned(),
            provenance: String::new(),
            layers: vec![
                Layer {
                    inputs,
                    outputs: hidden,
                    activation: hidden_activation,
                    bias: true,
                },
                Layer {
                    inputs: hidden,
                    outputs,
                    activation: Activation::Linear,
                    bias: output_bias,
                },
            ],
            input_norm: vec![Affine::IDENTITY; inputs as usize],
            output_denorm: vec![Affine::IDENTITY; outputs as usize],
            envelope: vec![
                Interval {
                    min: f32::MIN,
                    max: f32::MAX
                };
                inputs as usize
            ],
            params: Vec::new(),
            weights,
        }
    }
}
