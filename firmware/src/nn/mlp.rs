//! The thesis' two-layer network: `y = D(W2 · φ(W1 · N(x) + b1) + b2)`.
//!
//! `N` is the input normalisation and `D` the output de-normalisation of the model file,
//! `φ` is tanh or the logistic sigmoid, the output layer is linear and its bias optional.
//! Sizes are const generics: `Mlp<5, 40, 2>` is the pendulum identifier. [`Mlp::from_model`]
//! is the only way in, and refuses a file of another kind or size, naming both; after that,
//! no method can fail or panic.
//!
//! # Same bits on every target
//!
//! With a given kernel, `forward_with` gives bit-identical results on x86-64 and the
//! Cortex-M4F (`tests/golden/` pins them). Each hidden pre-activation and each output is a
//! sum that starts from its bias and adds the products in index order,
//! `((b + w_0 x_0) + w_1 x_1) + …`, with a plain `*` and `+` (one chained `vmla` per
//! product on the M4, no separate bias add). The input normalisation is folded into the
//! hidden layer when the net is built, so the pass reads the raw inputs: unit `j` keeps
//! `w'_ji = w_ji · scale_i` (one `f32` rounding) and `b'_j = b_j − Σ_i w_ji · offset_i ·
//! scale_i` (summed in `f64` in index order, rounded once to `f32`); `N(W1 x + b1)` and
//! `W1' x + b1'` are the same function, rounded differently.
//! Rust never contracts `a * b + c` into a fused multiply-add, so LLVM emits separate or
//! chained (`vmla`, rounded in between) operations, never `vfma`; the kernels are plain
//! Rust. The summation order is therefore fixed by this code, not by the target. (Until
//! issue 13 the sums ran in nalgebra's `gemv` order, bias last, and the inputs were
//! normalised on every pass; the golden vectors and traces were regenerated for each change.)

use core::fmt;

use nalgebra::{SMatrix, SVector};
use neurocan_shared::model::{Activation, DecodeError, Field, ModelView, NetworkKind};

use super::activation::{DefaultKernel, Kernel};
use super::load::{self, rows_from, vector_from};

mod learn;
pub use learn::Trainable;

/// Hidden-layer activation an [`Mlp`] supports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HiddenActivation {
    /// Hyperbolic tangent (the thesis' choice).
    Tanh,
    /// Logistic sigmoid.
    Sigmoid,
}

/// Why a model file cannot become this `Mlp`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MlpError(pub DecodeError);

impl fmt::Display for MlpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl core::error::Error for MlpError {}

impl From<MlpError> for DecodeError {
    fn from(e: MlpError) -> Self {
        e.0
    }
}

/// A forward pass with its intermediate values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forward<const H: usize, const O: usize> {
    /// Hidden activations `φ(z)`.
    pub hidden: SVector<f32, H>,
    /// De-normalised outputs.
    pub output: SVector<f32, O>,
}

/// Hidden units evaluated side by side in [`Mlp`]'s forward pass: four (the f32 lanes of an
/// SSE register) where the activation vectorises across them, one on 32-bit Arm, whose FPU
/// is scalar. Measured (`cargo xtask qemu`, `cargo bench --bench inference`): on the host
/// four make `Mlp<5,40,2>` 99 ns against 150; on the Cortex-M4 one at a time gives the NCTC
/// step 2,051 instructions and linear parts of 2.36 (5-40-2) and 2.37 (5-20-1) per
/// multiply-add (with the normalisation folded into `W1`; before that, one at a time 2.41
/// and 2.56, two 2.48 and 2.59, four an NCTC step of 2,347 against 2,079: register
/// pressure). The sums, and so the bits, are the same for any block size (the goldens of
/// both targets pin them).
const LANES: usize = if cfg!(target_arch = "arm") { 1 } else { 4 };

/// One hidden unit's parameters: its bias, its row of `W1`, its column of `W2`, the first
/// two with the input normalisation folded in (`b'_j`, `w'_ji` of the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Unit<const I: usize, const O: usize> {
    b1: f32,
    w1: [f32; I],
    w2: [f32; O],
}

/// A two-layer perceptron with `I` inputs, `H` hidden units and `O` linear outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp<const I: usize, const H: usize, const O: usize> {
    /// `W1'`, `b1'` (normalisation folded in) and `W2` unit by unit: what the forward pass
    /// reads for hidden unit `j` is one contiguous block, walked with one pointer.
    units: [Unit<I, O>; H],
    /// Zero when the model has no output bias.
    b2: SVector<f32, O>,
    activation: HiddenActivation,
    /// `offset · scale` of the input normalisation, rounded once at load: the normalised
    /// inputs `x · scale − offset · scale` the learning step's gradient is taken in (the
    /// forward pass does not need them).
    in_shift: SVector<f32, I>,
    in_scale: SVector<f32, I>,
    out_offset: SVector<f32, O>,
    out_scale: SVector<f32, O>,
    envelope_min: SVector<f32, I>,
    envelope_max: SVector<f32, I>,
    crc: u32,
}

/// The units of `W1`, `b1`, `W2` (column-major storage: `w1.data.0[i][j]` is `W1[j, i]`)
/// with the input normalisation `x · scale − offset · scale` folded into `W1` and `b1` as
/// the module doc says (`scale`, `offset` as the model file has them).
fn units<const I: usize, const H: usize, const O: usize>(
    w1: &SMatrix<f32, H, I>,
    b1: &SVector<f32, H>,
    w2: &SMatrix<f32, O, H>,
    (offset, scale): (&[f32; I], &[f32; I]),
) -> [Unit<I, O>; H] {
    let (w1, b1, w2) = (&w1.data.0, column(b1), &w2.data.0);
    core::array::from_fn(|j| Unit {
        b1: (0..I).fold(f64::from(b1[j]), |b, i| {
            b - f64::from(w1[i][j]) * (f64::from(offset[i]) * f64::from(scale[i]))
        }) as f32,
        w1: core::array::from_fn(|i| w1[i][j] * scale[i]),
        w2: w2[j],
    })
}

/// A fixed-size vector's entries as an array (no bounds checks left for the compiler).
#[inline(always)]
fn column<const N: usize>(v: &SVector<f32, N>) -> &[f32; N] {
    &v.data.0[0]
}

fn shape(field: Field, expected: usize, found: usize) -> MlpError {
    MlpError(load::shape(field, expected, found))
}

impl<const I: usize, const H: usize, const O: usize> Mlp<I, H, O> {
    /// Number of multiply-adds in one forward pass (both layers, normalisation excluded).
    pub const MULTIPLY_ADDS: usize = H * I + O * H;

    /// Build from a decoded model file, checking its kind and every size against `I, H, O`.
    ///
    /// The error names what this net expected and what the file has. The checks do not
    /// rely on the decoder's validation (a caller may have edited the public header), so
    /// no inconsistent view can make this panic.
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, MlpError> {
        let header = &model.header;
        if header.kind != NetworkKind::Mlp {
            return Err(MlpError(DecodeError::WrongKind {
                expected: NetworkKind::Mlp,
                found: header.kind,
            }));
        }
        let [hidden, output] = header.layers.as_slice() else {
            return Err(shape(Field::Layers, 2, header.layers.len()));
        };
        let sizes = [
            (Field::Inputs, I, hidden.inputs),
            (Field::Hidden, H, hidden.outputs),
            (Field::Hidden, H, output.inputs),
            (Field::Outputs, O, output.outputs),
        ];
        for (field, expected, found) in sizes {
            if found as usize != expected {
                return Err(shape(field, expected, found as usize));
            }
        }
        let activation = match hidden.activation {
            Activation::Tanh => HiddenActivation::Tanh,
            Activation::Sigmoid => HiddenActivation::Sigmoid,
            found => {
                return Err(MlpError(DecodeError::UnsupportedActivation {
                    layer: 0,
                    found,
                }))
            }
        };
        if output.activation != Activation::Linear {
            return Err(MlpError(DecodeError::UnsupportedActivation {
                layer: 1,
                found: output.activation,
            }));
        }
        let lists = [
            (Field::InputNorm, I, header.input_norm.len()),
            (Field::OutputDenorm, O, header.output_denorm.len()),
            (Field::Envelope, I, header.envelope.len()),
        ];
        for (field, expected, found) in lists {
            if found != expected {
                return Err(shape(field, expected, found));
            }
        }
        let weights_mismatch = shape(
            Field::Weights,
            header.parameter_count(),
            model.weights.len(),
        );
        if model.weights.len() != header.parameter_count() {
            return Err(weights_mismatch);
        }
        let (w1, b1) = model.layer_weights(0).ok_or(weights_mismatch)?;
        let (w2, b2) = model.layer_weights(1).ok_or(weights_mismatch)?;
        let b1 = if hidden.bias {
            vector_from::<H>(b1.iter())
        } else {
            Some(SVector::zeros())
        };
        let b2 = if output.bias {
            vector_from::<O>(b2.iter())
        } else {
            Some(SVector::zeros())
        };
        let norm = &header.input_norm;
        let denorm = &header.output_denorm;
        let envelope = &header.envelope;
        let built = (|| {
            let (w1, b1, w2) = (rows_from::<H, I>(w1)?, b1?, rows_from::<O, H>(w2)?);
            let offset = vector_from::<I>(norm.iter().map(|a| a.offset))?;
            let scale = vector_from::<I>(norm.iter().map(|a| a.scale))?;
            Some(Self {
                units: units(&w1, &b1, &w2, (column(&offset), column(&scale))),
                b2: b2?,
                activation,
                in_shift: offset.component_mul(&scale),
                in_scale: scale,
                out_offset: vector_from(denorm.iter().map(|a| a.offset))?,
                out_scale: vector_from(denorm.iter().map(|a| a.scale))?,
                envelope_min: vector_from(envelope.iter().map(|r| r.min))?,
                envelope_max: vector_from(envelope.iter().map(|r| r.max))?,
                crc: model.crc,
            })
        })();
        built.ok_or(weights_mismatch)
    }

    /// The CRC-32 of the model file this net was built from: its identity.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// The hidden activation.
    pub fn activation(&self) -> HiddenActivation {
        self.activation
    }

    /// Predict the outputs for raw (un-normalised) inputs `x`, with the default kernel.
    #[inline]
    pub fn predict(&self, x: &SVector<f32, I>) -> SVector<f32, O> {
        self.predict_with::<DefaultKernel>(x)
    }

    /// Forward pass with the default kernel, returning the hidden activations too.
    #[inline]
    pub fn forward(&self, x: &SVector<f32, I>) -> Forward<H, O> {
        self.forward_with::<DefaultKernel>(x)
    }

    /// The outputs with kernel `K`: the bits of [`Self::forward_with`]'s, without storing the
    /// hidden activations.
    pub fn predict_with<K: Kernel>(&self, x: &SVector<f32, I>) -> SVector<f32, O> {
        match self.activation {
            HiddenActivation::Tanh => self.pass(x, K::tanh, |_, _| {}),
            HiddenActivation::Sigmoid => self.pass(x, K::sigmoid, |_, _| {}),
        }
    }

    /// Forward pass with kernel `K`.
    ///
    /// One pass over the hidden units: unit `j`'s bias plus its row of `W1` against the
    /// raw inputs (held in registers; the normalisation is folded into both), its
    /// activation, then its column of `W2` into
    /// the `O` output sums, which start from `b2` (see the module doc for the order). The
    /// accumulators stay in registers; nalgebra's column-wise product reloaded `H` of them
    /// for every input.
    pub fn forward_with<K: Kernel>(&self, x: &SVector<f32, I>) -> Forward<H, O> {
        let mut hidden = SVector::<f32, H>::zeros();
        let store = |j: usize, h: f32| {
            if let Some(slot) = hidden.get_mut(j) {
                *slot = h;
            }
        };
        let output = match self.activation {
            HiddenActivation::Tanh => self.pass(x, K::tanh, store),
            HiddenActivation::Sigmoid => self.pass(x, K::sigmoid, store),
        };
        Forward { hidden, output }
    }

    /// The pass of [`Self::forward_with`]; `hidden(j, h)` sees every hidden activation.
    #[inline(always)]
    fn pass(
        &self,
        x: &SVector<f32, I>,
        phi: impl Fn(f32) -> f32,
        mut hidden: impl FnMut(usize, f32),
    ) -> SVector<f32, O> {
        let x = column(x);
        let mut sums = *column(&self.b2);
        let pre_activation =
            |unit: &Unit<I, O>| unit.w1.iter().zip(x).fold(unit.b1, |z, (w, x)| z + w * x);
        let mut output = |j: usize, unit: &Unit<I, O>, h: f32| {
            hidden(j, h);
            for (sum, w) in sums.iter_mut().zip(&unit.w2) {
                *sum += w * h;
            }
        };
        // `LANES` units at a time: their pre-activations and activations side by side (the
        // host vectorises the activation across them), then their outputs in unit order, so
        // every sum is the same sum whatever `LANES` is.
        let blocks = self.units.chunks_exact(LANES);
        let rest = blocks.remainder();
        let done = self.units.len() - rest.len();
        for (b, chunk) in blocks.enumerate() {
            // `chunks_exact` yields exactly `LANES` units, so the conversion always succeeds
            // (`slice::as_chunks` would say so in the type, but is newer than the MSRV).
            let Ok(block) = <&[Unit<I, O>; LANES]>::try_from(chunk) else {
                continue;
            };
            let h = block.each_ref().map(pre_activation).map(&phi);
            for (l, (unit, h)) in block.iter().zip(h).enumerate() {
                output(b * LANES + l, unit, h);
            }
        }
        for (r, unit) in rest.iter().enumerate() {
            output(done + r, unit, phi(pre_activation(unit)));
        }
        let (out_scale, out_offset) = (column(&self.out_scale), column(&self.out_offset));
        SVector::from(core::array::from_fn::<f32, O, _>(|o| {
            sums[o] * out_scale[o] + out_offset[o]
        }))
    }

    /// The normalised inputs `x · scale − offset · scale` (see `in_shift`).
    pub(crate) fn normalise(&self, x: &SVector<f32, I>) -> SVector<f32, I> {
        let (x, scale, shift) = (column(x), column(&self.in_scale), column(&self.in_shift));
        SVector::from(core::array::from_fn::<f32, I, _>(|i| {
            x[i] * scale[i] - shift[i]
        }))
    }

    /// `scale` and `offset · scale` of the input normalisation.
    pub(crate) fn input_normalisation(&self) -> (&SVector<f32, I>, &SVector<f32, I>) {
        (&self.in_scale, &self.in_shift)
    }

    /// `W1'` (`H × I`): `W1` with the input scales folded in, the matrix the pass applies
    /// to raw inputs.
    pub(crate) fn w1(&self) -> SMatrix<f32, H, I> {
        SMatrix::from_fn(|j, i| self.unit(j).and_then(|u| u.w1.get(i)).map_or(0.0, |w| *w))
    }

    /// `W2` (`O × H`).
    pub(crate) fn w2(&self) -> SMatrix<f32, O, H> {
        SMatrix::from_fn(|o, j| self.unit(j).and_then(|u| u.w2.get(o)).map_or(0.0, |w| *w))
    }

    fn unit(&self, j: usize) -> Option<&Unit<I, O>> {
        self.units.get(j)
    }

    /// Subtract `w2_step` from `W2` and, if given, `(w1_step, b1_step)` from `W1'` and
    /// `b1'` (steps of the folded weights), unit by unit in place (no copy of the weights).
    pub(crate) fn step_weights(
        &mut self,
        w2_step: &SMatrix<f32, O, H>,
        hidden: Option<&(SMatrix<f32, H, I>, SVector<f32, H>)>,
    ) {
        // Column-major storage: `w2_step.data.0[j]` is unit `j`'s output column,
        // `w1_step.data.0[i][j]` is `W1[j, i]`.
        for (j, (unit, w2_j)) in self.units.iter_mut().zip(&w2_step.data.0).enumerate() {
            for (w, s) in unit.w2.iter_mut().zip(w2_j) {
                *w -= *s;
            }
            if let Some((w1_step, b1_step)) = hidden {
                for (w, column) in unit.w1.iter_mut().zip(&w1_step.data.0) {
                    if let Some(s) = column.get(j) {
                        *w -= *s;
                    }
                }
                if let Some(s) = b1_step.get(j) {
                    unit.b1 -= *s;
                }
            }
        }
    }

    /// The Jacobian `∂y/∂x` (`O × I`) at raw inputs `x`, in raw units, with the default
    /// kernel. The controllers use it to linearise a net.
    pub fn jacobian(&self, x: &SVector<f32, I>) -> SMatrix<f32, O, I> {
        self.jacobian_with::<DefaultKernel>(x)
    }

    /// The Jacobian with kernel `K`: `diag(s_out) · W2 · diag(φ'(z)) · W1'` (`W1'` is
    /// `W1 · diag(s_in)`, folded at load).
    pub fn jacobian_with<K: Kernel>(&self, x: &SVector<f32, I>) -> SMatrix<f32, O, I> {
        let hidden = self.forward_with::<K>(x).hidden;
        let slope = match self.activation {
            HiddenActivation::Tanh => hidden.map(|h| 1.0 - h * h),
            HiddenActivation::Sigmoid => hidden.map(|h| h * (1.0 - h)),
        };
        let mut inner = self.w1();
        for (mut row, s) in inner.row_iter_mut().zip(slope.iter()) {
            row *= *s;
        }
        let mut jac = self.w2() * inner;
        for (mut row, s) in jac.row_iter_mut().zip(self.out_scale.iter()) {
            row *= *s;
        }
        jac
    }

    /// The training envelope `(min, max)` of input `index` (raw units), `None` past the inputs.
    pub fn envelope(&self, index: usize) -> Option<(f32, f32)> {
        Some((
            *self.envelope_min.get(index)?,
            *self.envelope_max.get(index)?,
        ))
    }

    /// The first input outside the training envelope, if any (NaN counts as outside).
    pub fn envelope_violation(&self, x: &SVector<f32, I>) -> Option<usize> {
        x.iter()
            .zip(self.envelope_min.iter().zip(self.envelope_max.iter()))
            .position(|(v, (lo, hi))| !(*v >= *lo && *v <= *hi))
    }
}
