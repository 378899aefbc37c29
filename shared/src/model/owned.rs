//! Owned model files for the host: build, inspect, and move to and from JSON.
//!
//! [`ModelFile`] holds the same fields as a decoded [`ModelView`](super::ModelView) in owned
//! form. Its serde form is the JSON a user sees with `neurocan model export --json` and gives
//! to `neurocan model import`; converting it to bytes always goes through [`super::encode`],
//! so a JSON file that would make an invalid model is refused with the decoder's own error.
//!
//! In the JSON form the parameters of a kind that names them ([`super::param_specs`]) are an
//! object, `"params": {"spectral_radius": 0.7, …}`, in file order; a list is accepted too.
//! Importing an object checks the names: an unknown, repeated or missing name is an error
//! that names it.

use serde::de::{MapAccess, SeqAccess, Visitor};
use serde::ser::{SerializeMap, SerializeStruct};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{
    decode, encode, encoded_len, param_specs, Activation, Affine, DecodeError, EncodeError,
    Interval, Layer, ModelHeader, NetworkKind, SignalList, FORMAT_VERSION, MAX_IO, MAX_LAYERS,
    MAX_PARAMS,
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
    /// Kind-specific scalars, in file order (JSON: a list, or an object of named values).
    #[serde(default, deserialize_with = "params_in_json_order")]
    pub params: Vec<f32>,
    /// Names and units of the inputs, as a [`SignalList`] text (`u:N·m,alpha:rad`; empty:
    /// unnamed); [`ModelFile::with_signals`] builds it.
    #[serde(default)]
    pub input_signals: String,
    /// Names and units of the outputs (as `input_signals`).
    #[serde(default)]
    pub output_signals: String,
    /// Weights in file order (see the module doc of [`super`]).
    pub weights: Vec<f32>,
}

fn current_version() -> u16 {
    FORMAT_VERSION
}

/// The format versions whose JSON form this build imports: version 1's JSON is version 2's
/// without signal names, so it imports unchanged (and is written as version 2).
pub const IMPORTED_VERSIONS: [u16; 2] = [1, FORMAT_VERSION];

/// The [`SignalList`] text of `(name, unit)` pairs.
pub fn signal_text(signals: &[(&str, &str)]) -> String {
    signals
        .iter()
        .map(|(name, unit)| {
            if unit.is_empty() {
                (*name).to_owned()
            } else {
                format!("{name}:{unit}")
            }
        })
        .collect::<Vec<_>>()
        .join(",")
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
                "format_version {v} is not supported (this build imports {IMPORTED_VERSIONS:?} \
                 and writes {FORMAT_VERSION})"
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
            input_signals: SignalList(&self.input_signals),
            output_signals: SignalList(&self.output_signals),
        })
    }

    /// Encode to the binary model file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelFileError> {
        if !IMPORTED_VERSIONS.contains(&self.format_version) {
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
            input_signals: h.input_signals.0.to_owned(),
            output_signals: h.output_signals.0.to_owned(),
            weights: view.weights.iter().collect(),
        })
    }

    /// The JSON form, pretty-printed.
    pub fn to_json(&self) -> String {
        // A ModelFile holds only strings, numbers, lists and unit enums: serialising it
        // cannot fail, but non-finite floats would become null, so callers validate first.
        serde_json::to_string_pretty(&JsonForm(self)).unwrap_or_default()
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
        named_params_in_file_order(text, model)
    }

    /// The same model with its inputs and outputs named, `(name, unit)` each, in order.
    pub fn with_signals(self, inputs: &[(&str, &str)], outputs: &[(&str, &str)]) -> Self {
        Self {
            input_signals: signal_text(inputs),
            output_signals: signal_text(outputs),
            ..self
        }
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
            input_signals: String::new(),
            output_signals: String::new(),
            weights,
        }
    }
}

/// The JSON form: the fields in declaration order, the parameters named where the kind names
/// them.
struct JsonForm<'a>(&'a ModelFile);

impl Serialize for JsonForm<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let m = self.0;
        let mut out = serializer.serialize_struct("ModelFile", 12)?;
        out.serialize_field("format_version", &m.format_version)?;
        out.serialize_field("kind", &m.kind)?;
        out.serialize_field("name", &m.name)?;
        out.serialize_field("provenance", &m.provenance)?;
        out.serialize_field("layers", &m.layers)?;
        out.serialize_field("input_norm", &m.input_norm)?;
        out.serialize_field("output_denorm", &m.output_denorm)?;
        out.serialize_field("envelope", &m.envelope)?;
        out.serialize_field("params", &NamedParams(m.kind, &m.params))?;
        out.serialize_field("input_signals", &m.input_signals)?;
        out.serialize_field("output_signals", &m.output_signals)?;
        out.serialize_field("weights", &m.weights)?;
        out.end()
    }
}

/// Parameters as an object in file order when the kind names exactly this many, else a list.
struct NamedParams<'a>(NetworkKind, &'a [f32]);

impl Serialize for NamedParams<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let specs = param_specs(self.0);
        if specs.is_empty() || specs.len() != self.1.len() {
            return self.1.serialize(serializer);
        }
        let mut map = serializer.serialize_map(Some(specs.len()))?;
        for (spec, value) in specs.iter().zip(self.1) {
            map.serialize_entry(spec.name, value)?;
        }
        map.end()
    }
}

/// Parameters as written in JSON: a list, or `(name, value)` pairs in the order given.
enum ParamsForm {
    List(Vec<f32>),
    Named(Vec<(String, f32)>),
}

impl<'de> Deserialize<'de> for ParamsForm {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Form;
        impl<'de> Visitor<'de> for Form {
            type Value = ParamsForm;
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("a list of numbers or an object of named numbers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<ParamsForm, A::Error> {
                let mut values = Vec::new();
                while let Some(v) = seq.next_element()? {
                    values.push(v);
                }
                Ok(ParamsForm::List(values))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<ParamsForm, A::Error> {
                let mut pairs = Vec::new();
                while let Some(pair) = map.next_entry()? {
                    pairs.push(pair);
                }
                Ok(ParamsForm::Named(pairs))
            }
        }
        deserializer.deserialize_any(Form)
    }
}

/// The values as given (names, if any, are checked by [`named_params_in_file_order`]).
fn params_in_json_order<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f32>, D::Error> {
    Ok(match ParamsForm::deserialize(deserializer)? {
        ParamsForm::List(values) => values,
        ParamsForm::Named(pairs) => pairs.into_iter().map(|(_, v)| v).collect(),
    })
}

/// If the JSON gave the parameters by name, put them in file order, refusing a name the kind
/// does not have, one given twice, or one left out.
fn named_params_in_file_order(
    text: &str,
    mut model: ModelFile,
) -> Result<ModelFile, ModelFileError> {
    #[derive(Deserialize)]
    struct KindAndParams {
        #[serde(default)]
        params: Option<ParamsForm>,
    }
    let fail = |message: String| ModelFileError::Json {
        path: "params".to_owned(),
        message,
    };
    // The document parsed once already, so this parse of the same text succeeds.
    let Ok(KindAndParams {
        params: Some(ParamsForm::Named(pairs)),
    }) = serde_json::from_str::<KindAndParams>(text)
    else {
        return Ok(model);
    };
    let specs = param_specs(model.kind);
    let names = || specs.iter().map(|s| s.name).collect::<Vec<_>>().join(", ");
    if specs.is_empty() {
        return Err(fail(format!(
            "{} has no named parameters; give them as a list",
            model.kind
        )));
    }
    let mut values: Vec<Option<f32>> = vec![None; specs.len()];
    for (name, value) in pairs {
        let Some(index) = specs.iter().position(|s| s.name == name) else {
            return Err(fail(format!(
                "unknown parameter `{name}` for {} (its parameters: {})",
                model.kind,
                names()
            )));
        };
        if values[index].replace(value).is_some() {
            return Err(fail(format!("parameter `{name}` given twice")));
        }
    }
    model.params = values
        .iter()
        .zip(specs)
        .map(|(v, spec)| v.ok_or_else(|| fail(format!("missing parameter `{}`", spec.name))))
        .collect::<Result<_, _>>()?;
    Ok(model)
}
