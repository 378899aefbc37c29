//! Golden sequences for the network family: a record's inputs go through a net, in order,
//! and its outputs are compared bit for bit with the stored ones, the same way on the host
//! and on the Cortex-M4.
//!
//! Stateful nets (the echo state network) and online learners (perceptron, LMS predictor,
//! competitive layer, SOM, growing neural gas) carry their state from one record to the
//! next, so a file checks a whole run from the model file's initial state: every learning
//! step shows in the outputs of that step and of every later one. Each type's [`Replay`]
//! impl documents its record layout.
//!
//! [`replay`] never panics: a file of other record sizes, or for another model, is an error.

use core::fmt;

use nalgebra::SVector;
use neurocan_shared::golden::{GoldenError, GoldenVectors};

/// Most inputs or outputs per record.
pub const MAX_RECORD: usize = 16;

/// How a net turns one golden record's inputs into its outputs.
pub trait Replay {
    /// Inputs per record.
    const INPUTS: usize;
    /// Outputs per record.
    const OUTPUTS: usize;
    /// The CRC-32 of the model file the net was built from.
    fn model_crc(&self) -> u32;
    /// Run one record: `inputs` has [`Self::INPUTS`] values, `outputs` room for
    /// [`Self::OUTPUTS`].
    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]);
}

/// A vector from the first `N` values (NaN where there are fewer).
pub(crate) fn vector<const N: usize>(values: &[f32]) -> SVector<f32, N> {
    let mut v = SVector::<f32, N>::from_element(f32::NAN);
    for (slot, value) in v.iter_mut().zip(values) {
        *slot = *value;
    }
    v
}

/// One output whose bits differ.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mismatch {
    /// Record index.
    pub vector: usize,
    /// Output index.
    pub output: usize,
    /// Stored bits.
    pub expected: u32,
    /// Computed bits.
    pub found: u32,
}

/// The counts of one replay.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplaySummary {
    /// Records run.
    pub vectors: usize,
    /// Outputs compared.
    pub outputs: usize,
    /// Outputs with identical bits.
    pub identical: usize,
}

impl ReplaySummary {
    /// Whether every output matched and there was at least one.
    pub fn passed(&self) -> bool {
        self.outputs > 0 && self.identical == self.outputs
    }
}

/// Why a golden file cannot be replayed through a net.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ReplayError {
    /// The records have other sizes than the net's [`Replay`] layout.
    Golden(GoldenError),
    /// The vectors were made with another model file.
    ModelCrc {
        /// CRC in the vector file.
        vectors: u32,
        /// CRC of the net's model.
        model: u32,
    },
    /// The layout needs more than [`MAX_RECORD`] values.
    TooWide,
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Golden(e) => e.fmt(f),
            Self::ModelCrc { vectors, model } => write!(
                f,
                "vectors are for model CRC {vectors:08x}, the model is {model:08x}"
            ),
            Self::TooWide => write!(f, "record wider than {MAX_RECORD} values"),
        }
    }
}

impl core::error::Error for ReplayError {}

/// Run every record of `golden` through `net` in order, comparing output bits; each
/// mismatch goes to `on_mismatch`.
pub fn replay<R: Replay>(
    net: &mut R,
    golden: &GoldenVectors<'_>,
    mut on_mismatch: impl FnMut(Mismatch),
) -> Result<ReplaySummary, ReplayError> {
    if R::INPUTS > MAX_RECORD || R::OUTPUTS > MAX_RECORD {
        return Err(ReplayError::TooWide);
    }
    if golden.inputs() != R::INPUTS || golden.outputs() != R::OUTPUTS {
        let size = |n: usize| u8::try_from(n).unwrap_or(u8::MAX);
        return Err(ReplayError::Golden(GoldenError::ShapeMismatch {
            expected: (size(R::INPUTS), size(R::OUTPUTS)),
            found: (size(golden.inputs()), size(golden.outputs())),
        }));
    }
    if golden.model_crc() != net.model_crc() {
        return Err(ReplayError::ModelCrc {
            vectors: golden.model_crc(),
            model: net.model_crc(),
        });
    }
    let mut summary = ReplaySummary::default();
    let mut inputs = [0.0f32; MAX_RECORD];
    for index in 0..golden.len() {
        let Some(record) = golden.get(index) else {
            break;
        };
        for (k, slot) in inputs.iter_mut().enumerate().take(R::INPUTS) {
            *slot = record.input(k).unwrap_or(f32::NAN);
        }
        let mut outputs = [0.0f32; MAX_RECORD];
        net.replay(
            inputs.get(..R::INPUTS).unwrap_or(&[]),
            outputs.get_mut(..R::OUTPUTS).unwrap_or(&mut []),
        );
        summary.vectors += 1;
        for (k, got) in outputs.iter().enumerate().take(R::OUTPUTS) {
            summary.outputs += 1;
            let expected = record.output_bits(k).unwrap_or(!got.to_bits());
            if expected == got.to_bits() {
                summary.identical += 1;
            } else {
                on_mismatch(Mismatch {
                    vector: index,
                    output: k,
                    expected,
                    found: got.to_bits(),
                });
            }
        }
    }
    Ok(summary)
}

/// The outputs of one record (host side, to write golden files): `R::OUTPUTS` values.
pub fn record<R: Replay>(net: &mut R, inputs: &[f32]) -> [f32; MAX_RECORD] {
    let mut outputs = [0.0f32; MAX_RECORD];
    net.replay(inputs, outputs.get_mut(..R::OUTPUTS).unwrap_or(&mut []));
    outputs
}

/// Golden record of the MLP: inputs `x (I)`, outputs `y (O)` with the exact kernel (the
/// family's golden files use it for the Appendix E comparison net).
impl<const I: usize, const H: usize, const O: usize> Replay for super::Mlp<I, H, O> {
    const INPUTS: usize = I;
    const OUTPUTS: usize = O;

    fn model_crc(&self) -> u32 {
        super::Mlp::model_crc(self)
    }

    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        let y = self
            .forward_with::<super::Exact>(&vector::<I>(inputs))
            .output;
        for (slot, value) in outputs.iter_mut().zip(y.iter()) {
            *slot = *value;
        }
    }
}
