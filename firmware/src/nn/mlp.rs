//! The thesis' two-layer network: `y = D(W2 · φ(W1 · N(x) + b1) + b2)`.
//!
//! `N` is the input normalisation and `D` the output de-normalisation of the model file,
//! `φ` is tanh or the logistic sigmoid, the output layer is linear and its bias optional.
//! Sizes are const generics: `Mlp<5, 40, 2>` is the pendulum identifier. [`Mlp::from_model`]
//! is the only way in, and refuses a file of another kind or size, naming both; after that,
//! no method can fail or panic.

use core::fmt;

use nalgebra::{SMatrix, SVector};
use neurocan_shared::model::{Activation, DecodeError, Field, ModelView, NetworkKind};

use super::activation::{DefaultKernel, Kernel};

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

/// A two-layer perceptron with `I` inputs, `H` hidden units and `O` linear outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp<const I: usize, const H: usize, const O: usize> {
    w1: SMatrix<f32, H, I>,
    b1: SVector<f32, H>,
    w2: SMatrix<f32, O, H>,
    /// Zero when the model has no output bias.
    b2: SVector<f32, O>,
    activation: HiddenActivation,
    in_offset: SVector<f32, I>,
    in_scale: SVector<f32, I>,
    out_offset: SVector<f32, O>,
    out_scale: SVector<f32, O>,
    envelope_min: SVector<f32, I>,
    envelope_max: SVector<f32, I>,
    crc: u32,
}

fn shape(field: Field, expected: usize, found: usize) -> MlpError {
    MlpError(DecodeError::ShapeMismatch {
        field,
        expected: expected as u32,
        found: found as u32,
    })
}

impl<const I: usize, const H: usize, const O: usize> Mlp<I, H, O> {
    /// Number of multiply-adds in one forward pass (both layers, normalisation excluded).
    pub const MULTIPLY_ADDS: usize = H * I + O * H;

    /// Build from a decoded model file, checking its kind and every size against `I, H, O`.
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
        if hidden.inputs as usize != I {
            return Err(shape(Field::Inputs, I, hidden.inputs as usize));
        }
        if hidden.outputs as usize != H {
            return Err(shape(Field::Hidden, H, hidden.outputs as usize));
        }
        if output.outputs as usize != O {
            return Err(shape(Field::Outputs, O, output.outputs as usize));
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
        let malformed = MlpError(DecodeError::Malformed);
        let (w1, b1) = model.layer_weights(0).ok_or(malformed)?;
        let (w2, b2) = model.layer_weights(1).ok_or(malformed)?;
        // File order is row-major (one row per unit); nalgebra stores column-major.
        let mut w1_iter = w1.iter();
        let w1 = SMatrix::<f32, H, I>::from_row_iterator(&mut w1_iter);
        let b1 = if hidden.bias {
            SVector::<f32, H>::from_iterator(b1.iter())
        } else {
            SVector::<f32, H>::zeros()
        };
        let mut w2_iter = w2.iter();
        let w2 = SMatrix::<f32, O, H>::from_row_iterator(&mut w2_iter);
        let b2 = if output.bias {
            SVector::<f32, O>::from_iterator(b2.iter())
        } else {
            SVector::<f32, O>::zeros()
        };
        let h = &model.header;
        Ok(Self {
            w1,
            b1,
            w2,
            b2,
            activation,
            in_offset: SVector::from_iterator(h.input_norm.iter().map(|a| a.offset)),
            in_scale: SVector::from_iterator(h.input_norm.iter().map(|a| a.scale)),
            out_offset: SVector::from_iterator(h.output_denorm.iter().map(|a| a.offset)),
            out_scale: SVector::from_iterator(h.output_denorm.iter().map(|a| a.scale)),
            envelope_min: SVector::from_iterator(h.envelope.iter().map(|r| r.min)),
            envelope_max: SVector::from_iterator(h.envelope.iter().map(|r| r.max)),
            crc: model.crc,
        })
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
        self.forward_with::<DefaultKernel>(x).output
    }

    /// Forward pass with the default kernel, returning the hidden activations too.
    #[inline]
    pub fn forward(&self, x: &SVector<f32, I>) -> Forward<H, O> {
        self.forward_with::<DefaultKernel>(x)
    }

    /// Forward pass with kernel `K`.
    pub fn forward_with<K: Kernel>(&self, x: &SVector<f32, I>) -> Forward<H, O> {
        let xn = (x - self.in_offset).component_mul(&self.in_scale);
        let mut hidden = self.w1 * xn + self.b1;
        match self.activation {
            HiddenActivation::Tanh => hidden.apply(|z| *z = K::tanh(*z)),
            HiddenActivation::Sigmoid => hidden.apply(|z| *z = K::sigmoid(*z)),
        }
        let yn = self.w2 * hidden + self.b2;
        let output = yn.component_mul(&self.out_scale) + self.out_offset;
        Forward { hidden, output }
    }

    /// The Jacobian `∂y/∂x` (`O × I`) at raw inputs `x`, in raw units, with the default
    /// kernel. The controllers use it to linearise a net.
    pub fn jacobian(&self, x: &SVector<f32, I>) -> SMatrix<f32, O, I> {
        self.jacobian_with::<DefaultKernel>(x)
    }

    /// The Jacobian with kernel `K`: `diag(s_out) · W2 · diag(φ'(z)) · W1 · diag(s_in)`.
    pub fn jacobian_with<K: Kernel>(&self, x: &SVector<f32, I>) -> SMatrix<f32, O, I> {
        let hidden = self.forward_with::<K>(x).hidden;
        let slope = match self.activation {
            HiddenActivation::Tanh => hidden.map(|h| 1.0 - h * h),
            HiddenActivation::Sigmoid => hidden.map(|h| h * (1.0 - h)),
        };
        let mut inner = self.w1;
        for (mut row, s) in inner.row_iter_mut().zip(slope.iter()) {
            row *= *s;
        }
        for (mut column, s) in inner.column_iter_mut().zip(self.in_scale.iter()) {
            column *= *s;
        }
        let mut jac = self.w2 * inner;
        for (mut row, s) in jac.row_iter_mut().zip(self.out_scale.iter()) {
            row *= *s;
        }
        jac
    }

    /// The first input outside the training envelope, if any (NaN counts as outside).
    pub fn envelope_violation(&self, x: &SVector<f32, I>) -> Option<usize> {
        x.iter()
            .zip(self.envelope_min.iter().zip(self.envelope_max.iter()))
            .position(|(v, (lo, hi))| !(*v >= *lo && *v <= *hi))
    }
}
