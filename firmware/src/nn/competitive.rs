//! Winner-take-all competitive learning: `K` prototypes compete for each input, the nearest
//! (the lecture's method 2, smallest Euclidean distance) wins and moves towards it,
//! `w_win += η(t) (N(x) − w_win)`, with the rate decaying exponentially over `steps` inputs.
//!
//! [`Competitive::from_model`] takes only a `competitive` file with `I` inputs and `K` units.
//! Distances are in normalised input units. An input that is not finite has no winner and
//! changes nothing.

use nalgebra::SVector;
use neurocan_shared::model::kinds::CompetitiveParams;
use neurocan_shared::model::{DecodeError, Field, ModelView, NetworkKind};

use super::load::{self, row_vectors, InputMap};
use super::prototypes::{two_nearest, Schedule};
use super::replay::{vector, Replay};

/// The unit that won an input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Winner {
    /// Its index.
    pub unit: usize,
    /// `‖N(x) − w‖²` before any update.
    pub distance_sq: f32,
}

/// A winner-take-all layer of `K` prototypes in `I` dimensions.
#[derive(Clone, Debug, PartialEq)]
pub struct Competitive<const I: usize, const K: usize> {
    prototypes: [SVector<f32, I>; K],
    rate: Schedule,
    step: u32,
    input: InputMap<I>,
    crc: u32,
}

impl<const I: usize, const K: usize> Competitive<I, K> {
    /// Build from a `competitive` file of `I` inputs and `K` units.
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, DecodeError> {
        let header = &model.header;
        load::kind(header, NetworkKind::Competitive)?;
        let params = CompetitiveParams::from_params(&header.params)?;
        load::sizes([
            (Field::Layers, 1, header.layers.len()),
            (Field::Inputs, I, header.inputs()),
            (Field::Hidden, K, header.outputs()),
        ])?;
        let (w, _) = load::layer(model, 0)?;
        Ok(Self {
            prototypes: row_vectors(w).ok_or(load::shape(Field::Weights, K * I, w.len()))?,
            rate: Schedule::new(params.learning_rate, params.steps),
            step: params.step,
            input: InputMap::from_header(header)?,
            crc: model.crc,
        })
    }

    /// The CRC-32 of the model file this layer was built from.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// The prototypes, in normalised input units.
    pub fn prototypes(&self) -> &[SVector<f32, I>; K] {
        &self.prototypes
    }

    /// Inputs learnt so far (the schedule's position).
    pub fn step(&self) -> u32 {
        self.step
    }

    /// The nearest prototype to `x`.
    pub fn winner(&self, x: &SVector<f32, I>) -> Option<Winner> {
        let xn = self.input.normalise(x);
        two_nearest(self.prototypes.iter(), &xn)
            .map(|((unit, distance_sq), _)| Winner { unit, distance_sq })
    }

    /// One learning step: the winner moves towards `x` by the current rate.
    pub fn learn(&mut self, x: &SVector<f32, I>) -> Option<Winner> {
        let xn = self.input.normalise(x);
        let ((unit, distance_sq), _) = two_nearest(self.prototypes.iter(), &xn)?;
        let eta = self.rate.at(self.step);
        if let Some(w) = self.prototypes.get_mut(unit) {
            *w += (xn - *w) * eta;
        }
        self.step = self.step.saturating_add(1);
        Some(Winner { unit, distance_sq })
    }
}

/// Golden record of a learning sequence: input `x (I)`; outputs the winner's index (−1 for
/// none) and its prototype after the update (`I`).
impl<const I: usize, const K: usize> Replay for Competitive<I, K> {
    const INPUTS: usize = I;
    const OUTPUTS: usize = I + 1;

    fn model_crc(&self) -> u32 {
        self.crc
    }

    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        let winner = self.learn(&vector::<I>(inputs));
        write_winner(
            outputs,
            winner.map(|w| w.unit),
            winner.and_then(|w| self.prototypes.get(w.unit)),
        );
    }
}

/// Write `[index or −1, prototype…]` into a golden record (shared by the prototype nets).
pub(crate) fn write_winner<const I: usize>(
    outputs: &mut [f32],
    unit: Option<usize>,
    prototype: Option<&SVector<f32, I>>,
) {
    let index = unit.map_or(-1.0, |u| u as f32);
    let nan = SVector::<f32, I>::from_element(f32::NAN);
    let values = core::iter::once(&index).chain(prototype.unwrap_or(&nan).iter());
    for (slot, value) in outputs.iter_mut().zip(values) {
        *slot = *value;
    }
}
