//! Fritzke's Growing Neural Gas (*A Growing Neural Gas Network Learns Topologies*, NIPS 7,
//! 1995) with at most `N` nodes, learning online.
//!
//! One step for input `ξ` (Fritzke's numbering):
//!
//! 2. the nearest node `s1` and the second-nearest `s2`;
//! 3. every edge of `s1` ages by one;
//! 4. `error(s1) += ‖w_s1 − ξ‖²`;
//! 5. `w_s1 += ε_b (ξ − w_s1)`, and each neighbour `n` of `s1`: `w_n += ε_n (ξ − w_n)`;
//! 6. the edge `s1–s2` is created or its age set to 0;
//! 7. edges older than `a_max` are removed, then nodes left without edges (never below two);
//! 8. every `λ` inputs, while fewer than `N` nodes exist: a node `r` halfway between the node
//!    `q` of largest error and its neighbour `f` of largest error, edges `q–r`, `r–f`
//!    replacing `q–f`, `error(q), error(f) *= α`, `error(r) = error(q)`;
//! 9. every error is multiplied by `d`.
//!
//! Nodes stay packed in the first [`Gng::nodes`] slots: a removed node's slot takes the last
//! node (its prototype, error and edges), as in the model file, where the first `nodes` rows
//! are the active ones. Edge ages are `u16`, [`NO_EDGE`] meaning none. Distances and
//! prototypes are in normalised input units. An input that is not finite changes nothing.

use nalgebra::SVector;
use neurocan_shared::model::kinds::{GngParams, NO_EDGE as FILE_NO_EDGE};
use neurocan_shared::model::{DecodeError, Field, ModelView, NetworkKind};

use super::competitive::write_winner;
use super::load::{self, row_vectors, InputMap};
use super::prototypes::two_nearest;
use super::replay::{vector, Replay};

/// The age that means "no edge".
pub const NO_EDGE: u16 = u16::MAX;

/// What one learning step did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GngStep {
    /// The nearest node `s1` (its index when the input arrived).
    pub winner: usize,
    /// The second-nearest node `s2`.
    pub second: usize,
    /// `‖ξ − w_s1‖²` before the update.
    pub distance_sq: f32,
    /// Nodes removed in step 7.
    pub removed: usize,
    /// The slot `s1` holds after the step (it moves if a removal frees a lower slot).
    pub winner_slot: usize,
    /// The node inserted in step 8, if any.
    pub inserted: Option<usize>,
}

/// A growing neural gas of at most `N` nodes in `I` dimensions.
#[derive(Clone, Debug, PartialEq)]
pub struct Gng<const I: usize, const N: usize> {
    prototypes: [SVector<f32, I>; N],
    errors: [f32; N],
    ages: [[u16; N]; N],
    nodes: usize,
    phase: u32,
    params: GngParams,
    input: InputMap<I>,
    crc: u32,
}

impl<const I: usize, const N: usize> Gng<I, N> {
    /// Build from a `growing-neural-gas` file of `I` inputs and a capacity of `N` nodes.
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, DecodeError> {
        let header = &model.header;
        load::kind(header, NetworkKind::GrowingNeuralGas)?;
        let params = GngParams::from_params(&header.params)?;
        load::sizes([
            (Field::Layers, 2, header.layers.len()),
            (Field::Inputs, I, header.inputs()),
            (Field::Hidden, N, header.outputs()),
        ])?;
        let (w, errors) = load::layer(model, 0)?;
        let (ages, _) = load::layer(model, 1)?;
        let mismatch = load::shape(Field::Weights, N * I + N + N * N, model.weights.len());
        let mut gng = Self {
            prototypes: row_vectors(w).ok_or(mismatch)?,
            errors: [0.0; N],
            ages: [[NO_EDGE; N]; N],
            nodes: usize::from(params.nodes),
            phase: params.phase,
            params,
            input: InputMap::from_header(header)?,
            crc: model.crc,
        };
        if errors.len() != N || ages.len() != N * N || gng.nodes > N {
            return Err(mismatch);
        }
        for (slot, e) in gng.errors.iter_mut().zip(errors.iter()) {
            *slot = e;
        }
        for (slot, age) in gng.ages.iter_mut().flatten().zip(ages.iter()) {
            // The decoder checked: -1 or an integer in [0, max_age < u16::MAX].
            *slot = if age == FILE_NO_EDGE {
                NO_EDGE
            } else {
                age as u16
            };
        }
        Ok(gng)
    }

    /// The CRC-32 of the model file this graph was built from.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// The parameters (rates, `a_max`, `λ`, `α`, `d`) as in the file.
    pub fn params(&self) -> &GngParams {
        &self.params
    }

    /// Active nodes.
    pub fn nodes(&self) -> usize {
        self.nodes
    }

    /// The active prototypes, in normalised input units.
    pub fn prototypes(&self) -> &[SVector<f32, I>] {
        self.prototypes.get(..self.nodes).unwrap_or(&[])
    }

    /// The active nodes' accumulated errors.
    pub fn errors(&self) -> &[f32] {
        self.errors.get(..self.nodes).unwrap_or(&[])
    }

    /// Every edge once, as `(a, b, age)` with `a < b`.
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize, u16)> + '_ {
        self.ages
            .iter()
            .take(self.nodes)
            .enumerate()
            .flat_map(|(a, row)| {
                row.iter()
                    .enumerate()
                    .take(self.nodes)
                    .skip(a + 1)
                    .filter(|(_, age)| **age != NO_EDGE)
                    .map(move |(b, age)| (a, b, *age))
            })
    }

    /// The nearest active node to `x` and its squared distance.
    pub fn nearest(&self, x: &SVector<f32, I>) -> Option<(usize, f32)> {
        two_nearest(self.prototypes().iter(), &self.input.normalise(x)).map(|(first, _)| first)
    }

    fn age(&self, a: usize, b: usize) -> u16 {
        self.ages
            .get(a)
            .and_then(|r| r.get(b))
            .copied()
            .unwrap_or(NO_EDGE)
    }

    fn set_age(&mut self, a: usize, b: usize, age: u16) {
        for (i, j) in [(a, b), (b, a)] {
            if let Some(slot) = self.ages.get_mut(i).and_then(|r| r.get_mut(j)) {
                *slot = age;
            }
        }
    }

    fn has_edges(&self, node: usize) -> bool {
        self.ages
            .get(node)
            .is_some_and(|row| row.iter().take(self.nodes).any(|a| *a != NO_EDGE))
    }

    /// Remove node `k` (without edges): the last node moves into its slot.
    fn remove(&mut self, k: usize) {
        if k >= self.nodes {
            return;
        }
        // nodes <= N, so `last` and `k` are in every array's range.
        let last = self.nodes - 1;
        if k != last {
            self.prototypes.swap(k, last);
            self.errors.swap(k, last);
            self.ages.swap(k, last);
            for row in self.ages.iter_mut() {
                row.swap(k, last);
            }
        }
        if let Some(p) = self.prototypes.get_mut(last) {
            *p = SVector::zeros();
        }
        if let Some(e) = self.errors.get_mut(last) {
            *e = 0.0;
        }
        for m in 0..N {
            self.set_age(last, m, NO_EDGE);
        }
        self.nodes = last;
    }

    /// Step 8: insert a node between the node of largest error and its neighbour of
    /// largest error; `None` when full or when that node has no neighbour.
    fn insert(&mut self) -> Option<usize> {
        if self.nodes >= N {
            return None;
        }
        let q = argmax(&self.errors, 0..self.nodes)?;
        let f = argmax(
            &self.errors,
            (0..self.nodes).filter(|&n| self.age(q, n) != NO_EDGE),
        )?;
        let r = self.nodes;
        let (wq, wf) = (*self.prototypes.get(q)?, *self.prototypes.get(f)?);
        *self.prototypes.get_mut(r)? = (wq + wf) * 0.5;
        self.set_age(q, f, NO_EDGE);
        self.set_age(q, r, 0);
        self.set_age(r, f, 0);
        let alpha = self.params.error_reduction;
        let eq = self.errors.get(q).copied().unwrap_or(0.0) * alpha;
        let ef = self.errors.get(f).copied().unwrap_or(0.0) * alpha;
        for (node, e) in [(q, eq), (f, ef), (r, eq)] {
            if let Some(slot) = self.errors.get_mut(node) {
                *slot = e;
            }
        }
        self.nodes += 1;
        Some(r)
    }

    /// One learning step for input `x` (the module doc's steps 2 to 9).
    pub fn learn(&mut self, x: &SVector<f32, I>) -> Option<GngStep> {
        let xn = self.input.normalise(x);
        let ((s1, distance_sq), second) = two_nearest(self.prototypes().iter(), &xn)?;
        let (s2, _) = second?;
        let max_age = self.params.max_age;
        let mut lost_edge = [false; N];
        // Steps 3 to 5: age s1's edges, accumulate its error, move it and its neighbours.
        if let Some(e) = self.errors.get_mut(s1) {
            *e += distance_sq;
        }
        if let Some(w) = self.prototypes.get_mut(s1) {
            *w += (xn - *w) * self.params.winner_rate;
        }
        for n in 0..self.nodes {
            let age = self.age(s1, n);
            if age == NO_EDGE {
                continue;
            }
            self.set_age(s1, n, age.saturating_add(1).min(NO_EDGE - 1));
            if let Some(w) = self.prototypes.get_mut(n) {
                *w += (xn - *w) * self.params.neighbour_rate;
            }
        }
        // Step 6, then step 7: only s1's edges aged, so only they can expire.
        self.set_age(s1, s2, 0);
        for (n, lost) in lost_edge.iter_mut().enumerate().take(self.nodes) {
            let age = self.age(s1, n);
            if age != NO_EDGE && age > max_age {
                self.set_age(s1, n, NO_EDGE);
                *lost = true;
            }
        }
        // Highest index first, so the node moved into a freed slot was already checked.
        let (mut removed, mut winner_slot) = (0, s1);
        for k in (0..self.nodes).rev() {
            if self.nodes > 2 && lost_edge.get(k) == Some(&true) && !self.has_edges(k) {
                if winner_slot == self.nodes - 1 {
                    winner_slot = k;
                }
                self.remove(k);
                removed += 1;
            }
        }
        // Step 8.
        self.phase = self.phase.saturating_add(1);
        let mut inserted = None;
        if self.phase >= self.params.insertion_interval {
            self.phase = 0;
            inserted = self.insert();
        }
        // Step 9.
        let decay = self.params.error_decay;
        for e in self.errors.iter_mut().take(self.nodes) {
            *e *= decay;
        }
        Some(GngStep {
            winner: s1,
            second: s2,
            distance_sq,
            removed,
            winner_slot,
            inserted,
        })
    }
}

/// The first of `candidates` with the largest error.
fn argmax(errors: &[f32], candidates: impl Iterator<Item = usize>) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for i in candidates {
        let e = errors.get(i).copied().unwrap_or(0.0);
        if best.is_none_or(|(_, b)| e > b) {
            best = Some((i, e));
        }
    }
    best.map(|(i, _)| i)
}

/// Golden record of a learning sequence: input `x (I)`; outputs `s1` (−1 for none), its
/// prototype after the step (`I`, at its index after any removal), the node count and `s2`.
impl<const I: usize, const N: usize> Replay for Gng<I, N> {
    const INPUTS: usize = I;
    const OUTPUTS: usize = I + 3;

    fn model_crc(&self) -> u32 {
        self.crc
    }

    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        let step = self.learn(&vector::<I>(inputs));
        write_winner(
            outputs,
            step.map(|s| s.winner),
            step.and_then(|s| self.prototypes.get(s.winner_slot)),
        );
        let tail = [self.nodes as f32, step.map_or(-1.0, |s| s.second as f32)];
        for (slot, value) in outputs.iter_mut().skip(I + 1).zip(tail) {
            *slot = value;
        }
    }
}
