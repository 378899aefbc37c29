//! Kohonen's self-organising map on a 1-D or 2-D lattice of `N` units.
//!
//! The best-matching unit `c` is the nearest prototype; every unit `j` then learns
//! `w_j += η(t) · h_cj(t) · (N(x) − w_j)` with the Gaussian neighbourhood
//! `h_cj = exp(−‖r_c − r_j‖² / (2 σ(t)²))` over lattice positions `r` (Kohonen, *Self-
//! Organizing Maps*, eq. 3.3 with the Gaussian kernel), and `η`, `σ` decaying exponentially
//! over `steps` inputs. The map's output is the lattice position of the winner.
//!
//! [`Som::from_model`] takes only a `som` file with `I` inputs and `N` units (`rows · cols`).
//! An input that is not finite has no winner and changes nothing.

use nalgebra::SVector;
use neurocan_shared::model::kinds::SomParams;
use neurocan_shared::model::{DecodeError, Field, ModelView, NetworkKind};

use super::competitive::write_winner;
use super::load::{self, row_vectors, InputMap};
use super::prototypes::{two_nearest, Schedule};
use super::replay::{vector, Replay};

/// The best-matching unit of an input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bmu {
    /// Its index (row-major on the lattice).
    pub unit: usize,
    /// Its lattice row and column.
    pub position: (f32, f32),
    /// `‖N(x) − w‖²` before any update.
    pub distance_sq: f32,
    /// The second-best unit, for the topographic error.
    pub second: Option<usize>,
}

/// A self-organising map of `N` prototypes in `I` dimensions.
#[derive(Clone, Debug, PartialEq)]
pub struct Som<const I: usize, const N: usize> {
    prototypes: [SVector<f32, I>; N],
    positions: [(f32, f32); N],
    rate: Schedule,
    radius: Schedule,
    step: u32,
    params: SomParams,
    input: InputMap<I>,
    crc: u32,
}

impl<const I: usize, const N: usize> Som<I, N> {
    /// Build from a `som` file of `I` inputs and `N` units.
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, DecodeError> {
        let header = &model.header;
        load::kind(header, NetworkKind::Som)?;
        let params = SomParams::from_params(&header.params)?;
        load::sizes([
            (Field::Layers, 2, header.layers.len()),
            (Field::Inputs, I, header.inputs()),
            (Field::Hidden, N, params.units()),
        ])?;
        let (w, _) = load::layer(model, 0)?;
        let mut positions = [(0.0, 0.0); N];
        for (unit, slot) in positions.iter_mut().enumerate() {
            *slot = params.position(unit);
        }
        Ok(Self {
            prototypes: row_vectors(w).ok_or(load::shape(Field::Weights, N * I, w.len()))?,
            positions,
            rate: Schedule::new(params.learning_rate, params.steps),
            radius: Schedule::new(params.radius, params.steps),
            step: params.step,
            params,
            input: InputMap::from_header(header)?,
            crc: model.crc,
        })
    }

    /// The CRC-32 of the model file this map was built from.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// The prototypes, in normalised input units, row-major on the lattice.
    pub fn prototypes(&self) -> &[SVector<f32, I>; N] {
        &self.prototypes
    }

    /// The lattice and schedules.
    pub fn params(&self) -> &SomParams {
        &self.params
    }

    /// Inputs learnt so far.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// The best-matching unit of `x`.
    pub fn bmu(&self, x: &SVector<f32, I>) -> Option<Bmu> {
        self.bmu_normalised(&self.input.normalise(x))
    }

    fn bmu_normalised(&self, xn: &SVector<f32, I>) -> Option<Bmu> {
        let ((unit, distance_sq), second) = two_nearest(self.prototypes.iter(), xn)?;
        Some(Bmu {
            unit,
            position: self.positions.get(unit).copied().unwrap_or((0.0, 0.0)),
            distance_sq,
            second: second.map(|(s, _)| s),
        })
    }

    /// One learning step: every unit moves towards `x`, weighted by its lattice
    /// neighbourhood to the best-matching unit.
    pub fn learn(&mut self, x: &SVector<f32, I>) -> Option<Bmu> {
        let xn = self.input.normalise(x);
        let bmu = self.bmu_normalised(&xn)?;
        let eta = self.rate.at(self.step);
        let sigma = self.radius.at(self.step);
        let inv_two_sigma_sq = 0.5 / (sigma * sigma);
        let (row, col) = bmu.position;
        for (w, (r, c)) in self.prototypes.iter_mut().zip(self.positions.iter()) {
            let lattice_sq = (r - row) * (r - row) + (c - col) * (c - col);
            let h = libm::expf(-lattice_sq * inv_two_sigma_sq);
            *w += (xn - *w) * (eta * h);
        }
        self.step = self.step.saturating_add(1);
        Some(bmu)
    }
}

/// Golden record of a learning sequence: input `x (I)`; outputs the winner's index (−1 for
/// none) and its prototype after the update (`I`).
impl<const I: usize, const N: usize> Replay for Som<I, N> {
    const INPUTS: usize = I;
    const OUTPUTS: usize = I + 1;

    fn model_crc(&self) -> u32 {
        self.crc
    }

    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        let bmu = self.learn(&vector::<I>(inputs));
        write_winner(
            outputs,
            bmu.map(|b| b.unit),
            bmu.and_then(|b| self.prototypes.get(b.unit)),
        );
    }
}
