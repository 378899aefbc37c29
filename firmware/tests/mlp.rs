//! The firmware's `Mlp`: built from model files, refusing the wrong ones with both sides
//! named, computing the documented formula, its Jacobian and the envelope check.
//!
//! Every numeric check names the kernel (`forward_with::<Exact>`): `predict` follows
//! `DefaultKernel`, which a workspace build may switch to `Fast` through feature unification.

use nalgebra::{SMatrix, SVector};
use neurocan_firmware::nn::{Exact, HiddenActivation, Mlp, MlpError};
use neurocan_shared::model::{
    decode, Activation, Affine, DecodeError, Field, Interval, Layer, ModelFile, NetworkKind,
};
use proptest::prelude::*;

/// A 2-3-1 model: W1 (3×2) row-major, b1, W2 (1×3), b2, with non-trivial normalisation.
fn small(activation: Activation, hidden_bias: bool, output_bias: bool) -> ModelFile {
    let mut weights = vec![0.5, -0.25, 1.0, 0.75, -1.5, 0.125];
    if hidden_bias {
        weights.extend([0.0, 0.25, -0.5]);
    }
    weights.extend([1.0, -2.0, 0.5]);
    if output_bias {
        weights.push(0.0625);
    }
    let mut model = ModelFile::mlp("small", 2, 3, 1, activation, output_bias, weights);
    model.layers[0].bias = hidden_bias;
    model.input_norm = vec![
        Affine {
            offset: 1.0,
            scale: 0.5,
        },
        Affine {
            offset: -2.0,
            scale: 0.25,
        },
    ];
    model.output_denorm = vec![Affine {
        offset: 10.0,
        scale: 4.0,
    }];
    model.envelope = vec![
        Interval {
            min: -1.0,
            max: 3.0,
        },
        Interval {
            min: -6.0,
            max: 2.0,
        },
    ];
    model
}

/// Outputs with the exact kernel.
fn exact<const I: usize, const H: usize, const O: usize>(
    net: &Mlp<I, H, O>,
    x: &SVector<f32, I>,
) -> SVector<f32, O> {
    net.forward_with::<Exact>(x).output
}

fn build<const I: usize, const H: usize, const O: usize>(
    model: &ModelFile,
) -> Result<Mlp<I, H, O>, MlpError> {
    let bytes = model.to_bytes().expect("test model encodes");
    let view = decode(&bytes).expect("test model decodes");
    Mlp::from_model(&view)
}

/// The formula of the module doc, written out by hand in f64 for the 2-3-1 model.
fn by_hand(x: [f64; 2], activation: Activation, hidden_bias: bool, output_bias: bool) -> f64 {
    let xn = [(x[0] - 1.0) * 0.5, (x[1] + 2.0) * 0.25];
    let w1 = [[0.5, -0.25], [1.0, 0.75], [-1.5, 0.125]];
    let b1 = if hidden_bias {
        [0.0, 0.25, -0.5]
    } else {
        [0.0; 3]
    };
    let w2 = [1.0, -2.0, 0.5];
    let phi = |z: f64| match activation {
        Activation::Sigmoid => 1.0 / (1.0 + (-z).exp()),
        _ => z.tanh(),
    };
    let mut yn = if output_bias { 0.0625 } else { 0.0 };
    for j in 0..3 {
        let z = w1[j][0] * xn[0] + w1[j][1] * xn[1] + b1[j];
        yn += w2[j] * phi(z);
    }
    yn * 4.0 + 10.0
}

#[test]
fn predict_computes_the_documented_formula() {
    for activation in [Activation::Tanh, Activation::Sigmoid] {
        for (hidden_bias, output_bias) in [(true, true), (true, false), (false, true)] {
            let net = build::<2, 3, 1>(&small(activation, hidden_bias, output_bias)).unwrap();
            for x in [
                [0.0, 0.0],
                [1.0, -2.0],
                [3.0, 2.0],
                [-1.0, -6.0],
                [2.5, -0.75],
            ] {
                let got = exact(&net, &SVector::from([x[0] as f32, x[1] as f32]))[0];
                let expected = by_hand(x, activation, hidden_bias, output_bias);
                assert!(
                    (f64::from(got) - expected).abs() < 1e-5 * expected.abs().max(1.0),
                    "{activation} hidden bias {hidden_bias} output bias {output_bias} \
                     x {x:?}: {got} vs {expected}"
                );
            }
        }
    }
}

#[test]
fn forward_returns_the_hidden_activations_and_the_model_identity() {
    let model = small(Activation::Tanh, true, true);
    let bytes = model.to_bytes().unwrap();
    let view = decode(&bytes).unwrap();
    let net = Mlp::<2, 3, 1>::from_model(&view).unwrap();
    assert_eq!(net.model_crc(), view.crc);
    assert_eq!(net.activation(), HiddenActivation::Tanh);
    // x = offsets: normalised input 0, so z = b1 and h = tanh(b1).
    let f = net.forward_with::<Exact>(&SVector::from([1.0, -2.0]));
    let expected = [0.0f32, 0.25f32.tanh(), (-0.5f32).tanh()];
    for (h, e) in f.hidden.iter().zip(expected) {
        assert!((h - e).abs() < 1e-6, "{h} vs {e}");
    }
    assert_eq!(f.output, exact(&net, &SVector::from([1.0, -2.0])));
    assert_eq!(
        net.forward(&SVector::from([1.0, -2.0])).output,
        net.predict(&SVector::from([1.0, -2.0])),
        "predict is forward's output"
    );
    assert_eq!(Mlp::<5, 40, 2>::MULTIPLY_ADDS, 5 * 40 + 40 * 2);
    assert_eq!(Mlp::<5, 20, 1>::MULTIPLY_ADDS, 120);
}

fn error_of<const I: usize, const H: usize, const O: usize>(model: &ModelFile) -> MlpError {
    build::<I, H, O>(model).expect_err("the net must refuse this model")
}

#[test]
fn another_kind_is_refused_naming_both() {
    // A valid RBF file of the same sizes: Gaussian units whose widths (the biases) are positive.
    let mut model = small(Activation::Tanh, true, true);
    model.kind = NetworkKind::Rbf;
    model.layers[0].activation = Activation::Gaussian;
    model.weights[6..9].copy_from_slice(&[0.5, 0.25, 1.0]);
    let err = error_of::<2, 3, 1>(&model);
    assert_eq!(
        err.0,
        DecodeError::WrongKind {
            expected: NetworkKind::Mlp,
            found: NetworkKind::Rbf
        }
    );
    assert_eq!(
        err.to_string(),
        "wrong network kind: expected mlp, found rbf"
    );
}

#[test]
fn other_sizes_are_refused_naming_both() {
    let model = small(Activation::Tanh, true, true);
    let cases = [
        (error_of::<3, 3, 1>(&model), Field::Inputs, 3, 2),
        (error_of::<2, 4, 1>(&model), Field::Hidden, 4, 3),
        (error_of::<2, 3, 2>(&model), Field::Outputs, 2, 1),
    ];
    for (err, field, expected, found) in cases {
        assert_eq!(
            err.0,
            DecodeError::ShapeMismatch {
                field,
                expected,
                found
            }
        );
        assert_eq!(
            err.to_string(),
            format!(
                "shape mismatch in {}: expected {expected}, found {found}",
                field.name()
            )
        );
    }
    let mut three_layers = model.clone();
    three_layers.layers.push(Layer {
        inputs: 1,
        outputs: 1,
        activation: Activation::Linear,
        bias: false,
    });
    three_layers.weights.push(1.0);
    assert_eq!(
        error_of::<2, 3, 1>(&three_layers).to_string(),
        "shape mismatch in layers: expected 2, found 3"
    );
}

#[test]
fn unsupported_activations_are_refused_naming_the_layer() {
    let mut model = small(Activation::Tanh, true, true);
    model.layers[0].activation = Activation::Gaussian;
    assert_eq!(
        error_of::<2, 3, 1>(&model).0,
        DecodeError::UnsupportedActivation {
            layer: 0,
            found: Activation::Gaussian
        }
    );
    let mut model = small(Activation::Tanh, true, true);
    model.layers[1].activation = Activation::Tanh;
    assert_eq!(
        error_of::<2, 3, 1>(&model).to_string(),
        "layer 1: activation tanh is not supported here"
    );
}

#[test]
fn a_view_edited_after_decoding_is_refused_not_panicked_on() {
    let bytes = small(Activation::Tanh, true, true).to_bytes().unwrap();
    let mut view = decode(&bytes).unwrap();
    view.header.layers[1].inputs = 2;
    assert_eq!(
        Mlp::<2, 3, 1>::from_model(&view).unwrap_err().0,
        DecodeError::ShapeMismatch {
            field: Field::Hidden,
            expected: 3,
            found: 2
        }
    );
    let mut view = decode(&bytes).unwrap();
    view.header.envelope.pop();
    assert_eq!(
        Mlp::<2, 3, 1>::from_model(&view).unwrap_err().0,
        DecodeError::ShapeMismatch {
            field: Field::Envelope,
            expected: 2,
            found: 1
        }
    );
    let mut view = decode(&bytes).unwrap();
    view.header.layers[1].bias = false;
    assert_eq!(
        Mlp::<2, 3, 1>::from_model(&view).unwrap_err().0,
        DecodeError::ShapeMismatch {
            field: Field::Weights,
            expected: 12,
            found: 13
        }
    );
}

#[test]
fn envelope_violation_names_the_first_input_outside() {
    let net = build::<2, 3, 1>(&small(Activation::Tanh, true, true)).unwrap();
    let check = |x: [f32; 2]| net.envelope_violation(&SVector::from(x));
    assert_eq!(check([-1.0, -6.0]), None, "the limits are inside");
    assert_eq!(check([3.0, 2.0]), None);
    assert_eq!(check([0.5, 0.0]), None);
    assert_eq!(check([3.0001, 0.0]), Some(0));
    assert_eq!(check([0.0, -6.0001]), Some(1));
    assert_eq!(check([9.0, 9.0]), Some(0), "the first one");
    assert_eq!(check([0.0, f32::NAN]), Some(1), "NaN is outside");
    assert_eq!(check([f32::NEG_INFINITY, 0.0]), Some(0));
}

/// A random net of `3 → 6 → 2` with normalisation and weights of trained scale.
fn random_net(weights: Vec<f32>, activation: Activation, scales: [f32; 5]) -> ModelFile {
    let mut model = ModelFile::mlp("random", 3, 6, 2, activation, true, weights);
    model.input_norm = scales[..3]
        .iter()
        .map(|&scale| Affine { offset: 0.5, scale })
        .collect();
    model.output_denorm = scales[3..]
        .iter()
        .map(|&scale| Affine {
            offset: -1.0,
            scale,
        })
        .collect();
    model
}

const RANDOM_WEIGHTS: usize = 3 * 6 + 6 + 6 * 2 + 2;

proptest! {
    /// The analytic Jacobian against central differences of the f32 net. With step `h` the
    /// difference quotient has a truncation error `h²/6 · |y'''|` and a rounding error of
    /// about `ε·|y|/h`; at h = 1e-2 (in normalised units, |scale| ≤ 2) both are ~1e-4 of the
    /// output scale, so 2e-3 of (1 + the largest entry) is a safe margin.
    #[test]
    fn jacobian_matches_central_differences(
        weights in proptest::collection::vec(-2.0f32..2.0, RANDOM_WEIGHTS),
        tanh in any::<bool>(),
        scales in proptest::array::uniform5(0.5f32..2.0),
        x in proptest::array::uniform3(-1.0f32..2.0),
    ) {
        let activation = if tanh { Activation::Tanh } else { Activation::Sigmoid };
        let net = build::<3, 6, 2>(&random_net(weights, activation, scales)).unwrap();
        let x = SVector::from(x);
        let jac = net.jacobian_with::<Exact>(&x);
        let h = 1e-2f32;
        let mut fd = SMatrix::<f32, 2, 3>::zeros();
        for i in 0..3 {
            let mut step = SVector::<f32, 3>::zeros();
            step[i] = h;
            let diff = (exact(&net, &(x + step)) - exact(&net, &(x - step))) / (2.0 * h);
            fd.set_column(i, &diff);
        }
        let tolerance = 2e-3 * (1.0 + jac.amax());
        prop_assert!(
            (jac - fd).amax() < tolerance,
            "analytic {jac} vs central differences {fd}"
        );
    }

    /// Whatever a (CRC-correct) file says, building a net from it never panics: it either
    /// fits this net exactly or is refused.
    #[test]
    fn building_from_mutated_files_never_panics(
        edits in proptest::collection::vec((10usize..120, any::<u8>()), 1..6),
    ) {
        let mut bytes = small(Activation::Tanh, true, true).to_bytes().unwrap();
        for (at, value) in edits {
            let at = at.min(bytes.len() - 5);
            bytes[at] = value;
        }
        let crc_at = bytes.len() - 4;
        let crc = neurocan_shared::model::FILE_CRC.checksum(&bytes[..crc_at]);
        bytes[crc_at..].copy_from_slice(&crc.to_le_bytes());
        if let Ok(view) = decode(&bytes) {
            if let Ok(net) = Mlp::<2, 3, 1>::from_model(&view) {
                let _ = exact(&net, &SVector::from([0.5, -0.5]));
            }
        }
    }

    /// No input, however wild, makes inference panic; finite inputs give finite outputs.
    #[test]
    fn inference_never_panics(
        x in proptest::array::uniform3(any::<f32>()),
        weights in proptest::collection::vec(-2.0f32..2.0, RANDOM_WEIGHTS),
        tanh in any::<bool>(),
    ) {
        let activation = if tanh { Activation::Tanh } else { Activation::Sigmoid };
        let net = build::<3, 6, 2>(&random_net(weights, activation, [1.0; 5])).unwrap();
        let x = SVector::from(x);
        let y = net.predict(&x);
        let _ = net.jacobian(&x);
        let _ = net.envelope_violation(&x);
        if x.iter().all(|v| v.is_finite()) && x.amax() < 1e30 {
            prop_assert!(y.iter().all(|v| v.is_finite()), "{x} gave {y}");
        }
    }
}
