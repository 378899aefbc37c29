//! Golden vector files: inputs and the exact `f32` output bit patterns of a network, for
//! comparing an implementation bit for bit on another target (the Cortex-M4 under QEMU).
//!
//! # Layout
//!
//! ```text
//! offset  size  field
//! 0       4     magic b"NCGV"
//! 4       2     format version, u16 little-endian (FORMAT_VERSION)
//! 6       1     inputs per vector I (1..=255)
//! 7       1     outputs per vector O (1..=255)
//! 8       4     vector count N, u32 little-endian
//! 12      4     CRC-32 of the model file the outputs were computed with (its identity)
//! 16      1     activation kernel the outputs were computed with (0 = exact, 1 = fast)
//! 17      3     reserved, zero
//! 20      N·(I+O)·4   N records: I inputs then O outputs, each an f32 little-endian
//! end-4   4     CRC-32/ISO-HDLC over every byte before it, u32 little-endian
//! ```
//!
//! # Contract
//!
//! [`GoldenVectors::parse`] never panics and never allocates, whatever the bytes; if it
//! returns `Ok`, the length, counts and CRC agree, so [`GoldenVectors::get`] returns `Some`
//! for every index below [`GoldenVectors::len`] and [`GoldenVectors::records`] yields exactly
//! `len()` records. Outputs are compared as bit patterns ([`Record::output_bits`]), so that
//! `-0.0` and `0.0` differ and NaN compares equal to the same NaN.

use core::fmt;

use crate::model::FILE_CRC;

/// The first four bytes of every golden vector file.
pub const MAGIC: [u8; 4] = *b"NCGV";
/// The golden vector format version this build reads and writes. The one place it is defined.
pub const FORMAT_VERSION: u16 = 1;
/// Bytes before the first record.
pub const HEADER_LEN: usize = 20;
/// Bytes of the trailing CRC.
pub const CRC_LEN: usize = 4;

/// The activation kernel the outputs were computed with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum KernelId {
    /// `libm` activations (`neurocan_firmware::nn::Exact`).
    Exact,
    /// `micromath` activations (`neurocan_firmware::nn::Fast`).
    Fast,
    /// The fitted rational tanh, the firmware's default (`neurocan_firmware::nn::Minimax`).
    Minimax,
}

impl KernelId {
    /// The byte stored in the file.
    pub const fn code(self) -> u8 {
        match self {
            Self::Exact => 0,
            Self::Fast => 1,
            Self::Minimax => 2,
        }
    }

    /// The kernel for a stored byte.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Exact),
            1 => Some(Self::Fast),
            2 => Some(Self::Minimax),
            _ => None,
        }
    }

    /// `exact`, `fast` or `minimax`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Exact => "exact",
            Self::Fast => "fast",
            Self::Minimax => "minimax",
        }
    }
}

/// Why bytes are not a usable golden vector file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum GoldenError {
    /// Fewer bytes than the header or the declared records need.
    Truncated {
        /// Bytes needed.
        needed: u32,
        /// Bytes present.
        available: u32,
    },
    /// More bytes than the header declares.
    TrailingBytes {
        /// Bytes the header declares.
        declared: u32,
        /// Bytes present.
        available: u32,
    },
    /// The first four bytes are not `NCGV`.
    BadMagic,
    /// The file was written in a version this build does not read.
    UnsupportedVersion {
        /// The version in the file.
        found: u16,
    },
    /// Zero inputs or outputs per vector, an unknown kernel or non-zero reserved bytes.
    BadHeader,
    /// The CRC stored in the file does not match its contents.
    BadCrc {
        /// The CRC stored in the file.
        stored: u32,
        /// The CRC computed over the contents.
        computed: u32,
    },
    /// The vectors have other sizes than the caller's network.
    ShapeMismatch {
        /// Inputs and outputs per vector the caller expects.
        expected: (u8, u8),
        /// Inputs and outputs per vector in the file.
        found: (u8, u8),
    },
}

impl fmt::Display for GoldenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Truncated { needed, available } => {
                write!(f, "truncated: needs {needed} bytes, has {available}")
            }
            Self::TrailingBytes {
                declared,
                available,
            } => write!(
                f,
                "trailing bytes: header declares {declared} bytes, {available} given"
            ),
            Self::BadMagic => write!(f, "bad magic: not a NeuroCAN golden vector file"),
            Self::UnsupportedVersion { found } => write!(
                f,
                "unsupported golden format version {found} (this build reads {FORMAT_VERSION})"
            ),
            Self::BadHeader => write!(
                f,
                "bad header: zero sizes, unknown kernel or non-zero reserved bytes"
            ),
            Self::BadCrc { stored, computed } => write!(
                f,
                "bad CRC: file says {stored:#010x}, contents give {computed:#010x}"
            ),
            Self::ShapeMismatch { expected, found } => write!(
                f,
                "vectors are {}-in {}-out, expected {}-in {}-out",
                found.0, found.1, expected.0, expected.1
            ),
        }
    }
}

impl core::error::Error for GoldenError {}

/// A parsed golden vector file, borrowing its bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GoldenVectors<'a> {
    records: &'a [u8],
    inputs: u8,
    outputs: u8,
    count: u32,
    model_crc: u32,
    kernel: KernelId,
}

/// The little-endian `u32` at `at`, or 0 past the end (callers check lengths first).
fn read_u32(bytes: &[u8], at: usize) -> u32 {
    let mut raw = [0u8; 4];
    if let Some(src) = at.checked_add(4).and_then(|end| bytes.get(at..end)) {
        raw.copy_from_slice(src);
    }
    u32::from_le_bytes(raw)
}

/// The `f32` at index `index` of a little-endian `f32` array, or `None` past the end.
fn read_f32(bytes: &[u8], index: usize) -> Option<f32> {
    let at = index.checked_mul(4)?;
    let src = bytes.get(at..at.checked_add(4)?)?;
    let mut raw = [0u8; 4];
    raw.copy_from_slice(src);
    Some(f32::from_le_bytes(raw))
}

impl<'a> GoldenVectors<'a> {
    /// Parse and check a golden vector file. See the module contract.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, GoldenError> {
        let available = bytes.len().min(u32::MAX as usize) as u32;
        let magic_len = bytes.len().min(MAGIC.len());
        if bytes.get(..magic_len) != MAGIC.get(..magic_len) {
            return Err(GoldenError::BadMagic);
        }
        let Some(header) = bytes.get(..HEADER_LEN) else {
            return Err(GoldenError::Truncated {
                needed: HEADER_LEN as u32,
                available,
            });
        };
        let &[_, _, _, _, v0, v1, inputs, outputs, _, _, _, _, _, _, _, _, kernel, r0, r1, r2] =
            header
        else {
            return Err(GoldenError::Truncated {
                needed: HEADER_LEN as u32,
                available,
            });
        };
        let version = u16::from_le_bytes([v0, v1]);
        if version != FORMAT_VERSION {
            return Err(GoldenError::UnsupportedVersion { found: version });
        }
        let kernel = KernelId::from_code(kernel);
        let (Some(kernel), true) = (kernel, inputs > 0 && outputs > 0 && [r0, r1, r2] == [0; 3])
        else {
            return Err(GoldenError::BadHeader);
        };
        let count = read_u32(bytes, 8);
        let model_crc = read_u32(bytes, 12);
        let record_len = (usize::from(inputs) + usize::from(outputs)) * 4;
        let declared = (count as usize)
            .checked_mul(record_len)
            .and_then(|n| n.checked_add(HEADER_LEN + CRC_LEN));
        let Some(declared) = declared.filter(|&n| n <= u32::MAX as usize) else {
            return Err(GoldenError::Truncated {
                needed: u32::MAX,
                available,
            });
        };
        if declared > bytes.len() {
            return Err(GoldenError::Truncated {
                needed: declared as u32,
                available,
            });
        }
        if declared < bytes.len() {
            return Err(GoldenError::TrailingBytes {
                declared: declared as u32,
                available,
            });
        }
        let crc_at = declared - CRC_LEN;
        let (Some(covered), Some(records)) = (bytes.get(..crc_at), bytes.get(HEADER_LEN..crc_at))
        else {
            return Err(GoldenError::Truncated {
                needed: declared as u32,
                available,
            });
        };
        let stored = read_u32(bytes, crc_at);
        let computed = FILE_CRC.checksum(covered);
        if stored != computed {
            return Err(GoldenError::BadCrc { stored, computed });
        }
        Ok(Self {
            records,
            inputs,
            outputs,
            count,
            model_crc,
            kernel,
        })
    }

    /// Number of vectors.
    pub fn len(&self) -> usize {
        self.count as usize
    }

    /// Whether the file holds no vectors.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Inputs per vector.
    pub fn inputs(&self) -> usize {
        self.inputs.into()
    }

    /// Outputs per vector.
    pub fn outputs(&self) -> usize {
        self.outputs.into()
    }

    /// CRC-32 of the model file the outputs belong to; compare it with the model's.
    pub fn model_crc(&self) -> u32 {
        self.model_crc
    }

    /// The activation kernel the outputs were computed with.
    pub fn kernel(&self) -> KernelId {
        self.kernel
    }

    fn record_len(&self) -> usize {
        (self.inputs() + self.outputs()) * 4
    }

    /// Vector `index` as raw slices, or `None` past the end.
    pub fn get(&self, index: usize) -> Option<RawRecord<'a>> {
        let len = self.record_len();
        let start = index.checked_mul(len)?;
        let record = self.records.get(start..start.checked_add(len)?)?;
        let (inputs, outputs) = record.split_at_checked(self.inputs() * 4)?;
        Some(RawRecord { inputs, outputs })
    }

    /// The vectors as fixed-size records for a network with `I` inputs and `O` outputs, or
    /// [`GoldenError::ShapeMismatch`] if the file's sizes differ.
    pub fn records<const I: usize, const O: usize>(
        &self,
    ) -> Result<impl Iterator<Item = Record<I, O>> + 'a, GoldenError> {
        if self.inputs() != I || self.outputs() != O {
            return Err(GoldenError::ShapeMismatch {
                expected: (
                    u8::try_from(I).unwrap_or(u8::MAX),
                    u8::try_from(O).unwrap_or(u8::MAX),
                ),
                found: (self.inputs, self.outputs),
            });
        }
        let this = *self;
        Ok((0..self.len()).filter_map(move |index| this.get(index)?.typed()))
    }
}

/// One vector as little-endian byte slices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawRecord<'a> {
    inputs: &'a [u8],
    outputs: &'a [u8],
}

impl RawRecord<'_> {
    /// Input `index`, or `None` past the end.
    pub fn input(&self, index: usize) -> Option<f32> {
        read_f32(self.inputs, index)
    }

    /// The bit pattern of output `index`, or `None` past the end.
    pub fn output_bits(&self, index: usize) -> Option<u32> {
        read_f32(self.outputs, index).map(f32::to_bits)
    }

    /// As a fixed-size record, or `None` if the sizes are not `I` and `O`.
    pub fn typed<const I: usize, const O: usize>(&self) -> Option<Record<I, O>> {
        if self.inputs.len() != I * 4 || self.outputs.len() != O * 4 {
            return None;
        }
        let mut record = Record {
            inputs: [0.0; I],
            output_bits: [0; O],
        };
        for (index, slot) in record.inputs.iter_mut().enumerate() {
            *slot = self.input(index)?;
        }
        for (index, slot) in record.output_bits.iter_mut().enumerate() {
            *slot = self.output_bits(index)?;
        }
        Some(record)
    }
}

/// One vector of a network with `I` inputs and `O` outputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Record<const I: usize, const O: usize> {
    /// Raw (un-normalised) network inputs.
    pub inputs: [f32; I],
    /// The expected outputs as IEEE-754 bit patterns.
    pub output_bits: [u32; O],
}

impl<const I: usize, const O: usize> Record<I, O> {
    /// The expected outputs as numbers.
    pub fn outputs(&self) -> [f32; O] {
        self.output_bits.map(f32::from_bits)
    }

    /// The index of the first output whose bits differ from `actual`, if any.
    pub fn first_mismatch(&self, actual: &[f32; O]) -> Option<usize> {
        self.output_bits
            .iter()
            .zip(actual)
            .position(|(expected, got)| *expected != got.to_bits())
    }
}

/// Write a golden vector file (host side). Every record must have `inputs` inputs and
/// `outputs` outputs; `None` if not, if a size is 0 or above 255, or the file would exceed
/// 4 GiB.
#[cfg(feature = "std")]
pub fn to_bytes(
    inputs: usize,
    outputs: usize,
    model_crc: u32,
    kernel: KernelId,
    records: &[(std::vec::Vec<f32>, std::vec::Vec<f32>)],
) -> Option<std::vec::Vec<u8>> {
    let inputs_u8 = u8::try_from(inputs).ok().filter(|&n| n > 0)?;
    let outputs_u8 = u8::try_from(outputs).ok().filter(|&n| n > 0)?;
    let count = u32::try_from(records.len()).ok()?;
    let total = records
        .len()
        .checked_mul((inputs + outputs) * 4)?
        .checked_add(HEADER_LEN + CRC_LEN)?;
    u32::try_from(total).ok()?;
    let mut out = std::vec::Vec::with_capacity(total);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&[inputs_u8, outputs_u8]);
    out.extend_from_slice(&count.to_le_bytes());
    out.extend_from_slice(&model_crc.to_le_bytes());
    out.extend_from_slice(&[kernel.code(), 0, 0, 0]);
    for (x, y) in records {
        if x.len() != inputs || y.len() != outputs {
            return None;
        }
        for v in x.iter().chain(y) {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    let crc = FILE_CRC.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample() -> std::vec::Vec<u8> {
        let records = [
            (std::vec![1.0, -2.0, 0.5], std::vec![0.25, -0.0]),
            (std::vec![f32::MIN, 0.0, 3.0], std::vec![f32::NAN, 7.0]),
        ];
        to_bytes(3, 2, 0xdead_beef, KernelId::Exact, &records).unwrap()
    }

    #[test]
    fn written_file_parses_back() {
        let bytes = sample();
        assert_eq!(bytes.len(), HEADER_LEN + 2 * 5 * 4 + CRC_LEN);
        let v = GoldenVectors::parse(&bytes).unwrap();
        assert_eq!((v.len(), v.inputs(), v.outputs()), (2, 3, 2));
        assert_eq!(v.model_crc(), 0xdead_beef);
        assert_eq!(v.kernel(), KernelId::Exact);
        let records: std::vec::Vec<Record<3, 2>> = v.records().unwrap().collect();
        assert_eq!(records[0].inputs, [1.0, -2.0, 0.5]);
        assert_eq!(records[0].output_bits, [0.25f32.to_bits(), 0x8000_0000]);
        assert_eq!(records[1].output_bits[0], f32::NAN.to_bits());
        assert_eq!(records[0].first_mismatch(&[0.25, -0.0]), None);
        assert_eq!(records[0].first_mismatch(&[0.25, 0.0]), Some(1));
        assert!(v.get(2).is_none());
        assert_eq!(
            v.records::<3, 1>().err(),
            Some(GoldenError::ShapeMismatch {
                expected: (3, 1),
                found: (3, 2)
            })
        );
    }

    #[test]
    fn damage_is_reported() {
        let good = sample();
        for len in 0..good.len() {
            assert!(
                matches!(
                    GoldenVectors::parse(&good[..len]),
                    Err(GoldenError::Truncated { .. })
                ),
                "truncated to {len}"
            );
        }
        for byte in 0..good.len() {
            for bit in 0..8 {
                let mut bad = good.clone();
                bad[byte] ^= 1 << bit;
                let err = GoldenVectors::parse(&bad).unwrap_err();
                let ok = match byte {
                    0..=3 => err == GoldenError::BadMagic,
                    4 | 5 => matches!(err, GoldenError::UnsupportedVersion { .. }),
                    6 | 7 => matches!(
                        err,
                        GoldenError::BadHeader
                            | GoldenError::Truncated { .. }
                            | GoldenError::TrailingBytes { .. }
                    ),
                    // Kernel 0 with bit 0 flipped is kernel 1: valid, so the CRC catches it.
                    16 => matches!(err, GoldenError::BadHeader | GoldenError::BadCrc { .. }),
                    17..=19 => err == GoldenError::BadHeader,
                    8..=11 => matches!(
                        err,
                        GoldenError::Truncated { .. } | GoldenError::TrailingBytes { .. }
                    ),
                    _ => matches!(err, GoldenError::BadCrc { .. }),
                };
                assert!(ok, "bit {bit} of byte {byte}: {err:?}");
            }
        }
        let mut long = good.clone();
        long.push(0);
        assert!(matches!(
            GoldenVectors::parse(&long),
            Err(GoldenError::TrailingBytes { .. })
        ));
    }

    #[test]
    fn writer_refuses_bad_shapes() {
        let short = [(std::vec![1.0], std::vec![2.0])];
        assert!(to_bytes(2, 1, 0, KernelId::Exact, &short).is_none());
        assert!(to_bytes(0, 1, 0, KernelId::Exact, &[]).is_none());
        assert!(to_bytes(256, 1, 0, KernelId::Exact, &[]).is_none());
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            if let Ok(v) = GoldenVectors::parse(&bytes) {
                for index in 0..v.len() {
                    prop_assert!(v.get(index).is_some());
                }
            }
        }

        #[test]
        fn mutated_files_with_fixed_crc_never_panic(
            edits in proptest::collection::vec((0usize..64, any::<u8>()), 1..6),
        ) {
            let mut bytes = sample();
            for (at, value) in edits {
                bytes[at] = value;
            }
            let at = bytes.len() - 4;
            let crc = FILE_CRC.checksum(&bytes[..at]);
            bytes[at..].copy_from_slice(&crc.to_le_bytes());
            if let Ok(v) = GoldenVectors::parse(&bytes) {
                prop_assert_eq!(v.len() * (v.inputs() + v.outputs()) * 4 + 24, bytes.len());
                for index in 0..v.len() {
                    prop_assert!(v.get(index).is_some());
                }
            }
        }
    }
}
