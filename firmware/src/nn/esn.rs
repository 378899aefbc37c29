//! Echo state network (Jaeger 2001): a fixed sparse random reservoir driven by the inputs and
//! a trained linear read-out.
//!
//! ```text
//! x(n) = (1 − a) x(n−1) + a tanh(W_in N(u(n)) + b_in + W x(n−1))
//! y(n) = D(W_out x(n) + b_out)
//! ```
//!
//! The file stores `W` densely (row-major, zeros included); [`EchoState::from_model`] keeps
//! only the non-zero weights, at most `C` per row, so a step costs `N·I + (non-zeros) +
//! O·N` multiply-adds and `N` tanh instead of `N²` for the reservoir. It takes only an
//! `echo-state` file with `I` inputs, `N` reservoir units and `O` outputs whose rows have at
//! most `C` connections; a file that needs more names the capacity it lacks.
//!
//! The state starts at zero; the outputs are meaningful after the file's `washout` steps
//! ([`EchoState::warmed_up`]). A step never panics; an input that is not finite makes the
//! state NaN until [`EchoState::reset`].

use nalgebra::{SMatrix, SVector};
use neurocan_shared::model::kinds::{EchoStateParams, KindError};
use neurocan_shared::model::{DecodeError, Field, ModelView, NetworkKind};

use super::activation::{DefaultKernel, Kernel};
use super::load::{self, rows_from, vector_from, InputMap, OutputMap};
use super::replay::{vector, Replay};

/// An echo state network: `I` inputs, `N` reservoir units with at most `C` connections each,
/// `O` outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct EchoState<const I: usize, const N: usize, const O: usize, const C: usize> {
    w_in: SMatrix<f32, N, I>,
    b_in: SVector<f32, N>,
    /// Per reservoir row: source columns and weights of its non-zero connections.
    columns: [[u16; C]; N],
    values: [[f32; C]; N],
    connections: [u16; N],
    w_out: SMatrix<f32, O, N>,
    b_out: SVector<f32, O>,
    params: EchoStateParams,
    state: SVector<f32, N>,
    steps: u32,
    input: InputMap<I>,
    output: OutputMap<O>,
    crc: u32,
}

impl<const I: usize, const N: usize, const O: usize, const C: usize> EchoState<I, N, O, C> {
    /// Build from an `echo-state` file of `I` inputs, `N` units and `O` outputs.
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, DecodeError> {
        let header = &model.header;
        load::kind(header, NetworkKind::EchoState)?;
        let params = EchoStateParams::from_params(&header.params)?;
        load::sizes([
            (Field::Layers, 3, header.layers.len()),
            (Field::Inputs, I, header.inputs()),
            (
                Field::Hidden,
                N,
                header.layers.first().map_or(0, |l| l.outputs.into()),
            ),
            (Field::Outputs, O, header.outputs()),
        ])?;
        let (w_in, b_in) = load::layer(model, 0)?;
        let (reservoir, _) = load::layer(model, 1)?;
        let (w_out, b_out) = load::layer(model, 2)?;
        let mismatch = load::shape(
            Field::Weights,
            header.parameter_count(),
            model.weights.len(),
        );
        if reservoir.len() != N * N {
            return Err(mismatch);
        }
        let mut net = Self {
            w_in: rows_from(w_in).ok_or(mismatch)?,
            b_in: vector_from(b_in.iter()).ok_or(mismatch)?,
            columns: [[0; C]; N],
            values: [[0.0; C]; N],
            connections: [0; N],
            w_out: rows_from(w_out).ok_or(mismatch)?,
            b_out: vector_from(b_out.iter()).ok_or(mismatch)?,
            params,
            state: SVector::zeros(),
            steps: 0,
            input: InputMap::from_header(header)?,
            output: OutputMap::from_header(header)?,
            crc: model.crc,
        };
        for (row, ((columns, values), count)) in net
            .columns
            .iter_mut()
            .zip(net.values.iter_mut())
            .zip(net.connections.iter_mut())
            .enumerate()
        {
            let weights = reservoir.slice(row * N, N).ok_or(mismatch)?;
            let mut found = 0usize;
            for (column, w) in weights.iter().enumerate().filter(|(_, w)| *w != 0.0) {
                let (Some(c), Some(v)) = (columns.get_mut(found), values.get_mut(found)) else {
                    let found = weights.iter().filter(|w| *w != 0.0).count();
                    return Err(KindError::Capacity {
                        what: "reservoir connections per row",
                        limit: C as u32,
                        found: found as u32,
                    }
                    .into());
                };
                *c = column as u16;
                *v = w;
                found += 1;
            }
            *count = found as u16;
        }
        Ok(net)
    }

    /// The CRC-32 of the model file this net was built from.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// The parameters (spectral radius, leak rate, washout, …).
    pub fn params(&self) -> &EchoStateParams {
        &self.params
    }

    /// Non-zero reservoir weights kept.
    pub fn connections(&self) -> usize {
        self.connections.iter().map(|&c| usize::from(c)).sum()
    }

    /// The reservoir state `x(n)`.
    pub fn state(&self) -> &SVector<f32, N> {
        &self.state
    }

    /// Back to the zero state, washout to run again.
    pub fn reset(&mut self) {
        self.state = SVector::zeros();
        self.steps = 0;
    }

    /// Whether the washout has passed since the last reset.
    pub fn warmed_up(&self) -> bool {
        self.steps >= self.params.washout
    }

    /// One step with input `u(n)` and the default kernel; returns `y(n)`.
    #[inline]
    pub fn step(&mut self, u: &SVector<f32, I>) -> SVector<f32, O> {
        self.step_with::<DefaultKernel>(u)
    }

    /// One step with kernel `K`'s tanh.
    // `&W * x`: nalgebra's `W * x` takes a fixed-size `W` by value, which copies it to the
    // stack on every call on the Cortex-M4 (measured in firmware/qemu/README.md).
    #[allow(clippy::op_ref)]
    pub fn step_with<K: Kernel>(&mut self, u: &SVector<f32, I>) -> SVector<f32, O> {
        let mut pre = &self.w_in * self.input.normalise(u) + self.b_in;
        // Every row runs all C slots: unused ones hold weight 0 from column 0, so the loop
        // has a fixed length the compiler unrolls (adding 0·x changes nothing but the sign
        // of a zero sum).
        let state = self.state.as_slice();
        for (p, (columns, values)) in pre
            .iter_mut()
            .zip(self.columns.iter().zip(self.values.iter()))
        {
            let mut sum = 0.0;
            for (&c, &w) in columns.iter().zip(values) {
                sum += w * state.get(usize::from(c)).copied().unwrap_or(0.0);
            }
            *p += sum;
        }
        let a = self.params.leak_rate;
        for (x, p) in self.state.iter_mut().zip(pre.iter()) {
            *x = (1.0 - a) * *x + a * K::tanh(*p);
        }
        self.steps = self.steps.saturating_add(1);
        self.output.apply(&(&self.w_out * &self.state + self.b_out))
    }
}

/// Golden record of a sequence from the zero state: inputs `u (I)`, outputs `y (O)`, exact
/// kernel.
impl<const I: usize, const N: usize, const O: usize, const C: usize> Replay
    for EchoState<I, N, O, C>
{
    const INPUTS: usize = I;
    const OUTPUTS: usize = O;

    fn model_crc(&self) -> u32 {
        self.crc
    }

    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        let y = self.step_with::<super::Exact>(&vector::<I>(inputs));
        for (slot, value) in outputs.iter_mut().zip(y.iter()) {
            *slot = *value;
        }
    }
}
