//! Controller files: one designed controller (its law, every gain and limit, the safe law and
//! envelope policy, and the CRCs of the nets it runs) in the model-file family.
//!
//! # Layout
//!
//! The same frame as every model file (magic `NCAN`, [`FORMAT_VERSION`](super::FORMAT_VERSION),
//! total length, CRC-32 over everything before it; see [`super`]); the body is
//! `postcard(ControllerHeader)` and nothing else: its first field is the kind,
//! [`NetworkKind::Controller`], so a reader tells a controller file from a network by that
//! field alone ([`super::file_kind`]).
//!
//! # Contract
//!
//! [`decode_controller`] never panics and never allocates, and is canonical like
//! [`super::decode`] (one controller, one file, one CRC). If it returns `Ok`, the law's
//! configuration passed [`LawConfig::validate`] (the firmware builds it without failing) and
//! the net CRCs agree with the law: an NCTC law names both nets, PD and LQR name none, and a
//! [`Predictor`] (any law may have one) names the identified model it runs. The
//! CRC of the file ([`ControllerView::crc`]) is the controller's identity on the bus, as a
//! net's file CRC is the net's.

use serde::{Deserialize, Serialize};

use super::{
    body_kind, canonical, checked_body, frame, DecodeError, EncodeError, NetworkKind, PREFIX_LEN,
};
use crate::control::{ConfigError, LawConfig, Predictor};

/// The file CRCs of the nets a controller runs (`None`: the law runs no net).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetCrcs {
    /// CRC of the inverse-dynamics net `n_u`.
    #[serde(with = "crc_text")]
    pub n_u: Option<u32>,
    /// CRC of the computed-reference net `n_CR`.
    #[serde(with = "crc_text")]
    pub n_cr: Option<u32>,
    /// CRC of the identified model (`Mlp<5, 40, 2>`, `[u, α, β, α̇, β̇] → [α̈, β̈]`) the
    /// [`Predictor`] runs.
    #[serde(with = "crc_text", default)]
    pub model: Option<u32>,
}

/// A CRC as `"0x1a2b3c4d"` in human-readable formats (JSON), as a plain `u32` in postcard.
mod crc_text {
    use core::fmt::Write as _;

    use serde::de::Error as _;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(crc: &Option<u32>, s: S) -> Result<S::Ok, S::Error> {
        if !s.is_human_readable() {
            return crc.serialize(s);
        }
        match crc {
            None => s.serialize_none(),
            Some(crc) => {
                let mut text = heapless::String::<10>::new();
                // 10 characters always fit "0x" and eight hex digits.
                let _ = write!(text, "{crc:#010x}");
                s.serialize_some(text.as_str())
            }
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<u32>, D::Error> {
        if !d.is_human_readable() {
            return Option::<u32>::deserialize(d);
        }
        let Some(text) = Option::<heapless::String<16>>::deserialize(d)? else {
            return Ok(None);
        };
        let digits = text
            .strip_prefix("0x")
            .ok_or_else(|| D::Error::custom("a CRC is written 0x followed by 8 hex digits"))?;
        if digits.len() != 8 {
            return Err(D::Error::custom("a CRC has 8 hex digits"));
        }
        u32::from_str_radix(digits, 16)
            .map(Some)
            .map_err(|_| D::Error::custom("a CRC has 8 hex digits"))
    }
}

/// Everything in a controller file. Strings borrow from the file's bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerHeader<'a> {
    /// Always [`NetworkKind::Controller`].
    pub kind: NetworkKind,
    /// A short name, e.g. `controller-nctc-arm`.
    pub name: &'a str,
    /// Free text: plant, design, tuning, tool version.
    pub provenance: &'a str,
    /// The law and its configuration.
    pub law: LawConfig,
    /// The nets the law runs.
    pub nets: NetCrcs,
    /// A delay compensator in front of the law (it needs [`NetCrcs::model`]).
    pub predictor: Option<Predictor>,
}

impl ControllerHeader<'_> {
    /// The checks of the module contract.
    pub fn validate(&self) -> Result<(), DecodeError> {
        if self.kind != NetworkKind::Controller {
            return Err(DecodeError::NotAController { found: self.kind });
        }
        self.law.validate().map_err(DecodeError::BadController)?;
        let named = (self.nets.n_u.is_some(), self.nets.n_cr.is_some());
        match (self.law.id().needs_nets(), named) {
            (true, (true, true)) | (false, (false, false)) => Ok(()),
            (true, _) => Err(DecodeError::BadController(ConfigError::Law(
                "an NCTC law names the CRCs of both n_u and n_cr",
            ))),
            (false, _) => Err(DecodeError::BadController(ConfigError::Law(
                "PD and LQR name no nets",
            ))),
        }?;
        match (&self.predictor, self.nets.model) {
            (Some(p), Some(_)) => p.validate().map_err(DecodeError::BadController),
            (None, None) => Ok(()),
            (Some(_), None) => Err(DecodeError::BadController(ConfigError::Law(
                "a predictor names the CRC of its model",
            ))),
            (None, Some(_)) => Err(DecodeError::BadController(ConfigError::Law(
                "only a predictor runs a model",
            ))),
        }
    }
}

/// A decoded, validated controller file.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerView<'a> {
    /// The header.
    pub header: ControllerHeader<'a>,
    /// The file's CRC-32: the controller's identity.
    pub crc: u32,
}

/// Decode and validate a controller file. See the module contract. A network model file is
/// refused with [`DecodeError::NotAController`].
pub fn decode_controller(bytes: &[u8]) -> Result<ControllerView<'_>, DecodeError> {
    let (body, crc) = checked_body(bytes)?;
    let kind = body_kind(body)?;
    if kind != NetworkKind::Controller {
        return Err(DecodeError::NotAController { found: kind });
    }
    let (header, rest): (ControllerHeader<'_>, _) =
        postcard::take_from_bytes(body).map_err(|_| DecodeError::Malformed)?;
    if !rest.is_empty() {
        return Err(DecodeError::Malformed);
    }
    canonical(&header, body.len())?;
    header.validate()?;
    Ok(ControllerView { header, crc })
}

/// Write a controller file into `out` and return its length. The header is validated first,
/// so nothing [`decode_controller`] would refuse is ever written.
pub fn encode_controller(
    header: &ControllerHeader<'_>,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    header.validate().map_err(EncodeError::Invalid)?;
    let body_len = postcard::experimental::serialized_size(header)
        .map_err(|_| EncodeError::Invalid(DecodeError::Malformed))?;
    let total = PREFIX_LEN + body_len + super::CRC_LEN;
    if total > super::MAX_FILE_LEN {
        return Err(EncodeError::TooLarge {
            needed: total as u32,
        });
    }
    let too_small = EncodeError::BufferTooSmall {
        needed: total as u32,
    };
    let body = out.get_mut(PREFIX_LEN..).ok_or(too_small)?;
    let written = postcard::to_slice(header, body)
        .map_err(|_| too_small)?
        .len();
    if out.len() < total {
        return Err(too_small);
    }
    frame(out, PREFIX_LEN + written)
}

/// Bytes [`encode_controller`] writes for `header`.
pub fn encoded_controller_len(header: &ControllerHeader<'_>) -> Result<usize, EncodeError> {
    let body_len = postcard::experimental::serialized_size(header)
        .map_err(|_| EncodeError::Invalid(DecodeError::Malformed))?;
    Ok(PREFIX_LEN + body_len + super::CRC_LEN)
}

#[cfg(feature = "std")]
mod owned;
#[cfg(feature = "std")]
pub use owned::ControllerFile;
