//! The f64 reference of the firmware's two-layer MLP, and the one place that turns trained
//! f64 weights into a model file.
//!
//! [`ReferenceMlp`] computes exactly what `neurocan_firmware::nn::Mlp` computes, in f64. The
//! trainers work on it; [`ReferenceMlp::to_model_file`] rounds every number to f32 once and
//! nowhere else, so the model that is validated on the host is the model that runs.

use nalgebra::{DMatrix, DVector};
use neurocan_shared::model::{Activation, Affine, Interval, Layer, ModelFile, NetworkKind};
use thiserror::Error;

/// Why a model file cannot be read as a reference MLP.
#[derive(Debug, Error, PartialEq)]
pub enum ReferenceError {
    /// The file is of another network kind.
    #[error("model kind is {0}, expected mlp")]
    WrongKind(NetworkKind),
    /// The file does not have exactly two layers.
    #[error("an MLP has 2 layers, this model has {0}")]
    Layers(usize),
    /// The hidden activation is not tanh or sigmoid, or the output is not linear.
    #[error("layer {layer}: activation {found} is not supported by the MLP")]
    Activation {
        /// Layer index.
        layer: usize,
        /// Its activation.
        found: Activation,
    },
    /// The weight count does not match the layers.
    #[error("weights: expected {expected}, found {found}")]
    Weights {
        /// Count the layers need.
        expected: usize,
        /// Count in the file.
        found: usize,
    },
}

/// Input normalisation or output de-normalisation of one signal, in f64 (see
/// [`Affine`] for the convention).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scaling {
    /// Offset.
    pub offset: f64,
    /// Scale.
    pub scale: f64,
}

impl Scaling {
    /// The identity.
    pub const IDENTITY: Self = Self {
        offset: 0.0,
        scale: 1.0,
    };

    /// The model file's map: offset and scale rounded to f32 (the one rounding).
    pub fn to_affine(&self) -> Affine {
        Affine {
            offset: self.offset as f32,
            scale: self.scale as f32,
        }
    }

    /// Maps `[min, max]` onto `[-1, 1]` (identity for a degenerate range).
    pub fn to_unit_range(min: f64, max: f64) -> Self {
        let half = 0.5 * (max - min);
        if half > 0.0 && half.is_finite() {
            Self {
                offset: 0.5 * (max + min),
                scale: 1.0 / half,
            }
        } else {
            Self::IDENTITY
        }
    }
}

/// The model file's envelope entry for `(min, max)`, rounded to f32.
pub fn interval((min, max): (f64, f64)) -> Interval {
    Interval {
        min: min as f32,
        max: max as f32,
    }
}

/// A two-layer MLP in f64: `y = D(W2 φ(W1 N(x) + b1) + b2)`.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceMlp {
    /// Hidden weights, `H × I`.
    pub w1: DMatrix<f64>,
    /// Hidden biases, `H`.
    pub b1: DVector<f64>,
    /// Output weights, `O × H`.
    pub w2: DMatrix<f64>,
    /// Output biases, `O` (ignored when `output_bias` is false).
    pub b2: DVector<f64>,
    /// Whether the output layer has a bias (the thesis' nets do not).
    pub output_bias: bool,
    /// Hidden activation: [`Activation::Tanh`] or [`Activation::Sigmoid`].
    pub activation: Activation,
    /// Input normalisation, one per input.
    pub input_norm: Vec<Scaling>,
    /// Output de-normalisation, one per output.
    pub output_denorm: Vec<Scaling>,
    /// Training envelope `(min, max)` per raw input.
    pub envelope: Vec<(f64, f64)>,
}

impl ReferenceMlp {
    /// A zero-weight net of the given sizes with identity scaling and an unbounded envelope.
    pub fn zeros(
        inputs: usize,
        hidden: usize,
        outputs: usize,
        activation: Activation,
        output_bias: bool,
    ) -> Self {
        Self {
            w1: DMatrix::zeros(hidden, inputs),
            b1: DVector::zeros(hidden),
            w2: DMatrix::zeros(outputs, hidden),
            b2: DVector::zeros(outputs),
            output_bias,
            activation,
            input_norm: vec![Scaling::IDENTITY; inputs],
            output_denorm: vec![Scaling::IDENTITY; outputs],
            envelope: vec![(f64::from(f32::MIN), f64::from(f32::MAX)); inputs],
        }
    }

    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.w1.ncols()
    }
    /// Number of hidden units.
    pub fn hidden(&self) -> usize {
        self.w1.nrows()
    }
    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.w2.nrows()
    }

    /// The hidden activation `φ(z)`.
    pub fn phi(&self, z: f64) -> f64 {
        match self.activation {
            Activation::Sigmoid => 1.0 / (1.0 + (-z).exp()),
            _ => z.tanh(),
        }
    }

    /// `φ'(z)` expressed through `h = φ(z)`.
    pub fn phi_slope(&self, h: f64) -> f64 {
        match self.activation {
            Activation::Sigmoid => h * (1.0 - h),
            _ => 1.0 - h * h,
        }
    }

    /// Normalised inputs `N(x)`.
    pub fn normalise(&self, x: &[f64]) -> DVector<f64> {
        DVector::from_iterator(
            self.inputs(),
            x.iter()
                .zip(&self.input_norm)
                .map(|(v, s)| (v - s.offset) * s.scale),
        )
    }

    /// Hidden activations for normalised inputs.
    pub fn hidden_of_normalised(&self, xn: &DVector<f64>) -> DVector<f64> {
        (&self.w1 * xn + &self.b1).map(|z| self.phi(z))
    }

    /// Normalised outputs for hidden activations.
    pub fn output_of_hidden(&self, h: &DVector<f64>) -> DVector<f64> {
        let y = &self.w2 * h;
        if self.output_bias {
            y + &self.b2
        } else {
            y
        }
    }

    /// Raw outputs for raw inputs `x` (`x.len()` must equal [`Self::inputs`]).
    pub fn predict(&self, x: &[f64]) -> Vec<f64> {
        let h = self.hidden_of_normalised(&self.normalise(x));
        let yn = self.output_of_hidden(&h);
        yn.iter()
            .zip(&self.output_denorm)
            .map(|(y, s)| y * s.scale + s.offset)
            .collect()
    }

    /// Number of trainable parameters in file order (`W1, b1, W2`, and `b2` if present).
    pub fn parameter_count(&self) -> usize {
        let (i, h, o) = (self.inputs(), self.hidden(), self.outputs());
        h * i + h + o * h + if self.output_bias { o } else { 0 }
    }

    /// The trainable parameters in file order (row-major weights, then biases, per layer).
    pub fn parameters(&self) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.parameter_count());
        p.extend(
            self.w1
                .row_iter()
                .flat_map(|r| r.iter().copied().collect::<Vec<_>>()),
        );
        p.extend(self.b1.iter());
        p.extend(
            self.w2
                .row_iter()
                .flat_map(|r| r.iter().copied().collect::<Vec<_>>()),
        );
        if self.output_bias {
            p.extend(self.b2.iter());
        }
        p
    }

    /// Set the trainable parameters from file order; `p.len()` must equal
    /// [`Self::parameter_count`].
    pub fn set_parameters(&mut self, p: &[f64]) {
        let (i, h, o) = (self.inputs(), self.hidden(), self.outputs());
        assert_eq!(p.len(), self.parameter_count(), "parameter vector length");
        let (w1, rest) = p.split_at(h * i);
        let (b1, rest) = rest.split_at(h);
        let (w2, b2) = rest.split_at(o * h);
        self.w1 = DMatrix::from_row_slice(h, i, w1);
        self.b1 = DVector::from_column_slice(b1);
        self.w2 = DMatrix::from_row_slice(o, h, w2);
        if self.output_bias {
            self.b2 = DVector::from_column_slice(b2);
        }
    }

    /// The model file for this net: every value rounded to f32 here, once.
    pub fn to_model_file(&self, name: &str, provenance: &str) -> ModelFile {
        ModelFile {
            format_version: neurocan_shared::model::FORMAT_VERSION,
            kind: NetworkKind::Mlp,
            name: name.to_owned(),
            provenance: provenance.to_owned(),
            layers: vec![
                Layer {
                    inputs: self.inputs() as u16,
                    outputs: self.hidden() as u16,
                    activation: self.activation,
                    bias: true,
                },
                Layer {
                    inputs: self.hidden() as u16,
                    outputs: self.outputs() as u16,
                    activation: Activation::Linear,
                    bias: self.output_bias,
                },
            ],
            input_norm: self.input_norm.iter().map(Scaling::to_affine).collect(),
            output_denorm: self.output_denorm.iter().map(Scaling::to_affine).collect(),
            envelope: self.envelope.iter().copied().map(interval).collect(),
            params: Vec::new(),
            input_signals: String::new(),
            output_signals: String::new(),
            weights: self.parameters().iter().map(|&w| w as f32).collect(),
        }
    }

    /// Read a model file (already validated by the decoder) as an f64 net.
    pub fn from_model_file(file: &ModelFile) -> Result<Self, ReferenceError> {
        if file.kind != NetworkKind::Mlp {
            return Err(ReferenceError::WrongKind(file.kind));
        }
        let [hidden, output] = file.layers.as_slice() else {
            return Err(ReferenceError::Layers(file.layers.len()));
        };
        if !matches!(hidden.activation, Activation::Tanh | Activation::Sigmoid) {
            return Err(ReferenceError::Activation {
                layer: 0,
                found: hidden.activation,
            });
        }
        if output.activation != Activation::Linear {
            return Err(ReferenceError::Activation {
                layer: 1,
                found: output.activation,
            });
        }
        let (i, h, o) = (
            hidden.inputs as usize,
            hidden.outputs as usize,
            output.outputs as usize,
        );
        let mut net = Self::zeros(i, h, o, hidden.activation, output.bias);
        let w: Vec<f64> = file.weights.iter().map(|&v| f64::from(v)).collect();
        let expected = hidden.parameter_count() + output.parameter_count();
        if w.len() != expected {
            return Err(ReferenceError::Weights {
                expected,
                found: w.len(),
            });
        }
        if hidden.bias {
            net.set_parameters(&w);
        } else {
            // No hidden bias in the file: insert zeros where file order would have them.
            let mut full = w[..h * i].to_vec();
            full.extend(std::iter::repeat_n(0.0, h));
            full.extend_from_slice(&w[h * i..]);
            net.set_parameters(&full);
        }
        net.input_norm = file
            .input_norm
            .iter()
            .map(|a| Scaling {
                offset: a.offset.into(),
                scale: a.scale.into(),
            })
            .collect();
        net.output_denorm = file
            .output_denorm
            .iter()
            .map(|a| Scaling {
                offset: a.offset.into(),
                scale: a.scale.into(),
            })
            .collect();
        net.envelope = file
            .envelope
            .iter()
            .map(|r| (f64::from(r.min), f64::from(r.max)))
            .collect();
        Ok(net)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net() -> ReferenceMlp {
        let mut net = ReferenceMlp::zeros(2, 3, 2, Activation::Tanh, false);
        let p: Vec<f64> = (0..net.parameter_count())
            .map(|i| 0.1 * i as f64 - 0.7)
            .collect();
        net.set_parameters(&p);
        net.input_norm[0] = Scaling::to_unit_range(-2.0, 4.0);
        net.output_denorm[1] = Scaling {
            offset: 3.0,
            scale: 0.5,
        };
        net.envelope = vec![(-2.0, 4.0), (-1.0, 1.0)];
        net
    }

    #[test]
    fn parameters_are_in_file_order_and_round_trip() {
        let mut n = net();
        let p = n.parameters();
        assert_eq!(p.len(), 2 * 3 + 3 + 3 * 2);
        // W1 row-major: row 0 is (w[0], w[1]).
        assert_eq!(
            (n.w1[(0, 0)], n.w1[(0, 1)], n.w1[(1, 0)]),
            (p[0], p[1], p[2])
        );
        assert_eq!(n.b1[0], p[6]);
        assert_eq!(n.w2[(0, 1)], p[10]);
        n.set_parameters(&p);
        assert_eq!(n.parameters(), p);
    }

    #[test]
    fn predict_is_the_documented_formula() {
        let n = net();
        let x = [1.0, 0.5];
        let xn = [(x[0] - 1.0) / 3.0, x[1]];
        let h: Vec<f64> = (0..3)
            .map(|j| (n.w1[(j, 0)] * xn[0] + n.w1[(j, 1)] * xn[1] + n.b1[j]).tanh())
            .collect();
        let y1: f64 = (0..3).map(|j| n.w2[(1, j)] * h[j]).sum::<f64>() * 0.5 + 3.0;
        assert!((n.predict(&x)[1] - y1).abs() < 1e-12);
    }

    #[test]
    fn model_file_rounds_once_and_reads_back() {
        let n = net();
        let file = n.to_model_file("t", "unit test");
        assert_eq!(file.weights.len(), n.parameter_count());
        assert!(!file.layers[1].bias);
        let bytes = file.to_bytes().unwrap();
        let back = ReferenceMlp::from_model_file(&ModelFile::from_bytes(&bytes).unwrap()).unwrap();
        for (a, b) in back.parameters().iter().zip(n.parameters()) {
            assert_eq!(*a, f64::from(b as f32));
        }
        assert_eq!(back.envelope, n.envelope);
        assert_eq!(back.input_norm[0].scale, f64::from((1.0f64 / 3.0) as f32));
    }

    #[test]
    fn a_model_without_hidden_bias_reads_with_zero_biases() {
        let mut file = net().to_model_file("t", "");
        file.layers[0].bias = false;
        file.weights.drain(6..9);
        let back = ReferenceMlp::from_model_file(&file).unwrap();
        assert!(back.b1.iter().all(|b| *b == 0.0));
        assert_eq!(back.w2[(0, 0)], f64::from(file.weights[6]));
    }

    #[test]
    fn other_models_are_refused() {
        let mut file = net().to_model_file("t", "");
        file.kind = NetworkKind::Som;
        assert_eq!(
            ReferenceMlp::from_model_file(&file)
                .unwrap_err()
                .to_string(),
            "model kind is som, expected mlp"
        );
        let mut file = net().to_model_file("t", "");
        file.layers[1].activation = Activation::Sigmoid;
        assert_eq!(
            ReferenceMlp::from_model_file(&file).unwrap_err(),
            ReferenceError::Activation {
                layer: 1,
                found: Activation::Sigmoid
            }
        );
        let mut file = net().to_model_file("t", "");
        file.weights.pop();
        assert_eq!(
            ReferenceMlp::from_model_file(&file)
                .unwrap_err()
                .to_string(),
            "weights: expected 15, found 14"
        );
    }
}
