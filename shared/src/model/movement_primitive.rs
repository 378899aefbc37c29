//! Model files of kind [`NetworkKind::MovementPrimitive`]: a dynamic movement primitive's
//! forcing term (RBF kernels and their weights per degree of freedom) and its dynamics.
//!
//! # Layout
//!
//! A movement primitive is stored like an RBF network whose input is the canonical
//! system's state `s` and whose outputs are the forcing terms of the `D` degrees of freedom:
//!
//! | field | discrete form | rhythmic form (periodic with its discrete start) |
//! |---|---|---|
//! | `layers[0]` | `1 → N`, `gaussian`, bias: centres `c_i` (N×1), widths `σ_i` | `2 → N`, `gaussian`, bias: centres (N×2) in the canonical plane, widths |
//! | `layers[1]` | `N → D`, `linear`, no bias: weights `w_{d,i}` (D×N, row-major) | the same |
//! | `input_norm` | identity (the phase is not normalised) | identity, identity |
//! | `output_denorm` | `offset` = start `y0`, `scale` = `g − y0` (goal minus start) | `offset` = anchor `g`, `scale` = amplitude `A` |
//! | `envelope` | the phase's range | the canonical plane's range |
//! | `params` | `[0, T, α_z, β_z, α_u]` | `[1, T, α_z, β_z, η, r0]` |
//!
//! Kernel `i` is `ψ_i(s) = exp(−‖s − c_i‖² / (2 σ_i²))` (the format's `gaussian`), and the
//! forcing term of degree of freedom `d` is `f_d(s) = Σ_i ψ_i w_{d,i} / Σ_i ψ_i`, times the
//! phase `u` in the discrete form. The dynamics (Ijspeert et al. 2013; the rhythmic form
//! with its transient after Ernesti et al. 2012), with `τ = T` (discrete: duration) or
//! `τ = T / 2π` (rhythmic: `T` is the period):
//!
//! ```text
//! τ ż = α_z (β_z (g − y) − z) + k f(s)       k = g − y0 (discrete), A (rhythmic)
//! τ ẏ = z
//! discrete:  τ u̇ = −α_u u,  u(0) = 1
//! rhythmic:  τ φ̇ = 1,  ṙ = η (1 − r²) r,  r(0) = r0,  s = (r cos φ, r sin φ)
//! ```
//!
//! The rhythmic canonical state spirals from radius `r0` out to the unit circle: kernels
//! near the spiral encode the transient from rest, kernels on the circle the cycle, so one
//! primitive holds a periodic movement and its discrete start.
//!
//! # Contract
//!
//! [`validate`] runs after [`super::decode`] (which checked the structure every kind
//! shares) and checks what is specific to this kind, naming the field at fault. If it
//! returns `Ok`, a consumer sized for the returned [`Spec`]'s kernels and degrees of
//! freedom can read every weight with [`super::ModelView::layer_weights`] and every
//! parameter is finite and in range (the dynamics are stable: `α_z, β_z > 0`).

use core::fmt;

use super::{Activation, DecodeError, Field, ModelView, NetworkKind};

/// Index of the form in the parameter list (0 = discrete, 1 = rhythmic).
pub const PARAM_FORM: usize = 0;
/// Index of `T`: the duration (discrete) or the period (rhythmic), in seconds.
pub const PARAM_PERIOD: usize = 1;
/// Index of `α_z`, the transformation system's damping gain.
pub const PARAM_ALPHA_Z: usize = 2;
/// Index of `β_z`, the spring gain over the damping gain (`β_z = α_z / 4` is critical).
pub const PARAM_BETA_Z: usize = 3;
/// Index of `α_u` (discrete: the phase's decay) or `η` (rhythmic: the radius' convergence).
pub const PARAM_CANONICAL_RATE: usize = 4;
/// Index of `r0`, the rhythmic canonical system's initial radius (rhythmic only).
pub const PARAM_START_RADIUS: usize = 5;

/// The two forms of a movement primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Form {
    /// A point-to-point movement: the phase `u` decays from 1 at rate `α_u`.
    Discrete {
        /// `α_u`: `u(T) = e^(−α_u)`.
        phase_decay: f32,
    },
    /// A periodic movement with its transient from rest.
    Rhythmic {
        /// `η`: how fast the canonical radius reaches the unit circle.
        radius_rate: f32,
        /// `r0`: the canonical radius at the start, in `(0, 1)`.
        start_radius: f32,
    },
}

impl Form {
    /// Inputs of the kernel layer: the canonical state's dimension.
    pub const fn canonical_dims(&self) -> usize {
        match self {
            Self::Discrete { .. } => 1,
            Self::Rhythmic { .. } => 2,
        }
    }

    /// Parameters a file of this form carries.
    pub const fn param_count(&self) -> usize {
        match self {
            Self::Discrete { .. } => 5,
            Self::Rhythmic { .. } => 6,
        }
    }

    /// `discrete` or `rhythmic`.
    pub const fn name(&self) -> &'static str {
        match self {
            Self::Discrete { .. } => "discrete",
            Self::Rhythmic { .. } => "rhythmic",
        }
    }
}

/// What a valid movement-primitive file describes, besides its weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spec {
    /// Discrete or rhythmic, with the canonical system's parameters.
    pub form: Form,
    /// Number of kernels `N`.
    pub kernels: usize,
    /// Degrees of freedom `D`.
    pub dofs: usize,
    /// Duration (discrete) or period (rhythmic) `T`, seconds.
    pub period: f32,
    /// `α_z`.
    pub alpha_z: f32,
    /// `β_z`.
    pub beta_z: f32,
}

impl Spec {
    /// The time constant `τ`: `T` for the discrete form, `T / 2π` for the rhythmic one.
    pub fn tau(&self) -> f32 {
        match self.form {
            Form::Discrete { .. } => self.period,
            Form::Rhythmic { .. } => self.period / core::f32::consts::TAU,
        }
    }
}

/// Why a model file is not a usable movement primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum MovementPrimitiveError {
    /// A check every consumer shares: kind, layer count, sizes or activations.
    Model(DecodeError),
    /// `params[0]` is neither 0 (discrete) nor 1 (rhythmic).
    UnknownForm {
        /// The value found.
        found: f32,
    },
    /// A parameter is out of its range.
    BadParam {
        /// Index in the parameter list.
        index: u8,
        /// Its name (`T`, `alpha_z`, …).
        name: &'static str,
        /// Its value.
        value: f32,
        /// What it must be.
        requirement: &'static str,
    },
    /// A kernel width is not positive.
    BadWidth {
        /// The kernel.
        kernel: u16,
        /// Its width.
        value: f32,
    },
    /// An input normalisation entry is not the identity (the canonical state is used raw).
    NormalisedInput {
        /// The input.
        index: u8,
    },
}

impl fmt::Display for MovementPrimitiveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Model(e) => write!(f, "movement primitive: {e}"),
            Self::UnknownForm { found } => write!(
                f,
                "movement primitive: params[0] (form) is {found}, expected 0 (discrete) or 1 \
                 (rhythmic)"
            ),
            Self::BadParam {
                index,
                name,
                value,
                requirement,
            } => write!(
                f,
                "movement primitive: params[{index}] ({name}) is {value}, must be {requirement}"
            ),
            Self::BadWidth { kernel, value } => write!(
                f,
                "movement primitive: kernel {kernel} has width {value}, must be positive"
            ),
            Self::NormalisedInput { index } => write!(
                f,
                "movement primitive: input_norm[{index}] must be the identity (offset 0, \
                 scale 1): the canonical state is not normalised"
            ),
        }
    }
}

impl core::error::Error for MovementPrimitiveError {}

impl From<DecodeError> for MovementPrimitiveError {
    fn from(e: DecodeError) -> Self {
        Self::Model(e)
    }
}

fn shape(field: Field, expected: usize, found: usize) -> MovementPrimitiveError {
    MovementPrimitiveError::Model(DecodeError::ShapeMismatch {
        field,
        expected: expected as u32,
        found: found as u32,
    })
}

/// Check a decoded file against this kind's layout (see the module doc).
pub fn validate(view: &ModelView<'_>) -> Result<Spec, MovementPrimitiveError> {
    let header = &view.header;
    if header.kind != NetworkKind::MovementPrimitive {
        return Err(DecodeError::WrongKind {
            expected: NetworkKind::MovementPrimitive,
            found: header.kind,
        }
        .into());
    }
    let params = header.params.as_slice();
    let param = |index: usize| params.get(index).copied();
    let form_code = param(PARAM_FORM).ok_or(shape(Field::Params, 5, params.len()))?;
    let rate = param(PARAM_CANONICAL_RATE).unwrap_or(f32::NAN);
    let form = if form_code == 0.0 {
        Form::Discrete { phase_decay: rate }
    } else if form_code == 1.0 {
        Form::Rhythmic {
            radius_rate: rate,
            start_radius: param(PARAM_START_RADIUS).unwrap_or(f32::NAN),
        }
    } else {
        return Err(MovementPrimitiveError::UnknownForm { found: form_code });
    };
    if params.len() != form.param_count() {
        return Err(shape(Field::Params, form.param_count(), params.len()));
    }
    let [kernel_layer, weight_layer] = header.layers.as_slice() else {
        return Err(shape(Field::Layers, 2, header.layers.len()));
    };
    if kernel_layer.inputs as usize != form.canonical_dims() {
        return Err(shape(
            Field::Inputs,
            form.canonical_dims(),
            kernel_layer.inputs as usize,
        ));
    }
    if kernel_layer.activation != Activation::Gaussian || !kernel_layer.bias {
        return Err(DecodeError::UnsupportedActivation {
            layer: 0,
            found: kernel_layer.activation,
        }
        .into());
    }
    if weight_layer.activation != Activation::Linear || weight_layer.bias {
        return Err(DecodeError::UnsupportedActivation {
            layer: 1,
            found: weight_layer.activation,
        }
        .into());
    }
    if weight_layer.inputs != kernel_layer.outputs {
        return Err(DecodeError::LayerChain {
            layer: 1,
            expected: kernel_layer.outputs,
            found: weight_layer.inputs,
        }
        .into());
    }
    if let Some(index) = header
        .input_norm
        .iter()
        .position(|a| a.offset != 0.0 || a.scale != 1.0)
    {
        return Err(MovementPrimitiveError::NormalisedInput { index: index as u8 });
    }
    let spec = Spec {
        form,
        kernels: kernel_layer.outputs as usize,
        dofs: weight_layer.outputs as usize,
        period: params[PARAM_PERIOD],
        alpha_z: params[PARAM_ALPHA_Z],
        beta_z: params[PARAM_BETA_Z],
    };
    let positive = [
        (PARAM_PERIOD, "T", spec.period),
        (PARAM_ALPHA_Z, "alpha_z", spec.alpha_z),
        (PARAM_BETA_Z, "beta_z", spec.beta_z),
        (
            PARAM_CANONICAL_RATE,
            match form {
                Form::Discrete { .. } => "alpha_u",
                Form::Rhythmic { .. } => "eta",
            },
            rate,
        ),
    ];
    for (index, name, value) in positive {
        if !(value > 0.0 && value.is_finite()) {
            return Err(MovementPrimitiveError::BadParam {
                index: index as u8,
                name,
                value,
                requirement: "positive",
            });
        }
    }
    if let Form::Rhythmic { start_radius, .. } = form {
        if !(start_radius > 0.0 && start_radius < 1.0) {
            return Err(MovementPrimitiveError::BadParam {
                index: PARAM_START_RADIUS as u8,
                name: "r0",
                value: start_radius,
                requirement: "in (0, 1)",
            });
        }
    }
    let mismatch = shape(Field::Weights, header.parameter_count(), view.weights.len());
    let (_, widths) = view.layer_weights(0).ok_or(mismatch)?;
    if widths.len() != spec.kernels {
        return Err(mismatch);
    }
    if let Some((kernel, value)) = widths
        .iter()
        .enumerate()
        .find(|(_, w)| w.is_nan() || *w <= 0.0)
    {
        return Err(MovementPrimitiveError::BadWidth {
            kernel: kernel as u16,
            value,
        });
    }
    Ok(spec)
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use crate::model::{Affine, Interval, Layer, ModelFile};

    fn discrete() -> ModelFile {
        let (n, d) = (4usize, 2usize);
        let mut weights: Vec<f32> = (0..n).map(|i| 1.0 - i as f32 / 3.0).collect();
        weights.extend([0.2f32; 4]);
        weights.extend((0..n * d).map(|i| i as f32 * 0.5 - 1.0));
        ModelFile {
            format_version: crate::model::FORMAT_VERSION,
            kind: NetworkKind::MovementPrimitive,
            name: "t".into(),
            provenance: "unit test".into(),
            layers: vec![
                Layer {
                    inputs: 1,
                    outputs: n as u16,
                    activation: Activation::Gaussian,
                    bias: true,
                },
                Layer {
                    inputs: n as u16,
                    outputs: d as u16,
                    activation: Activation::Linear,
                    bias: false,
                },
            ],
            input_norm: vec![Affine::IDENTITY],
            output_denorm: vec![
                Affine {
                    offset: 0.1,
                    scale: 0.2,
                };
                d
            ],
            envelope: vec![Interval { min: 0.0, max: 1.0 }],
            params: vec![0.0, 2.0, 25.0, 6.25, 6.9],
            input_signals: String::new(),
            output_signals: String::new(),
            weights,
        }
    }

    fn rhythmic() -> ModelFile {
        let mut file = discrete();
        file.layers[0].inputs = 2;
        file.input_norm = vec![Affine::IDENTITY; 2];
        file.envelope = vec![
            Interval {
                min: -1.0,
                max: 1.0
            };
            2
        ];
        file.params = vec![1.0, 1.5, 25.0, 6.25, 2.0, 0.1];
        let mut weights: Vec<f32> = (0..8).map(|i| i as f32 * 0.1).collect();
        weights.extend_from_slice(&file.weights[4..]);
        file.weights = weights;
        file
    }

    fn check(file: &ModelFile) -> Result<Spec, MovementPrimitiveError> {
        let bytes = file.to_bytes().expect("structurally valid");
        let view = crate::model::decode(&bytes).expect("decodes");
        validate(&view)
    }

    #[test]
    fn both_forms_validate_with_their_sizes() {
        let spec = check(&discrete()).unwrap();
        assert_eq!((spec.kernels, spec.dofs), (4, 2));
        assert_eq!(spec.form, Form::Discrete { phase_decay: 6.9 });
        assert_eq!(spec.tau(), 2.0);
        let spec = check(&rhythmic()).unwrap();
        assert_eq!(
            spec.form,
            Form::Rhythmic {
                radius_rate: 2.0,
                start_radius: 0.1
            }
        );
        assert!((spec.tau() - 1.5 / core::f32::consts::TAU).abs() < 1e-7);
    }

    #[test]
    fn each_defect_is_named() {
        type Damage = fn(&mut ModelFile);
        let cases: [(Damage, &str); 9] = [
            (
                |f| f.kind = NetworkKind::Mlp,
                "wrong network kind: expected movement-primitive, found mlp",
            ),
            (|f| f.params[0] = 2.0, "params[0] (form) is 2"),
            (
                |f| f.params[1] = 0.0,
                "params[1] (T) is 0, must be positive",
            ),
            (
                |f| f.params[3] = -1.0,
                "params[3] (beta_z) is -1, must be positive",
            ),
            (
                |f| f.params.push(1.0),
                "shape mismatch in params: expected 5, found 6",
            ),
            (
                |f| f.weights[4] = 0.0,
                "kernel 0 has width 0, must be positive",
            ),
            (
                |f| f.input_norm[0].scale = 2.0,
                "input_norm[0] must be the identity",
            ),
            (
                |f| f.layers[1].activation = Activation::Tanh,
                "layer 1: activation tanh",
            ),
            (
                |f| {
                    f.layers[0].inputs = 2;
                    f.input_norm.push(Affine::IDENTITY);
                    f.envelope.push(Interval { min: 0.0, max: 1.0 });
                    f.weights.splice(0..0, [0.0; 4]);
                },
                "shape mismatch in inputs: expected 1, found 2",
            ),
        ];
        for (damage, message) in cases {
            let mut file = discrete();
            damage(&mut file);
            let e = check(&file).unwrap_err().to_string();
            assert!(e.contains(message), "{e:?} lacks {message:?}");
        }
        let mut file = rhythmic();
        file.params[5] = 1.0;
        let e = check(&file).unwrap_err().to_string();
        assert!(e.contains("params[5] (r0) is 1, must be in (0, 1)"), "{e}");
    }
}
