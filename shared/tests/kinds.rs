//! The network family's kinds in the model format: a small valid file of each, every single
//! bit flip and every truncation rejected with the framing's error, fuzzed files that never
//! panic, each kind rule refused with an error that names it, and the named parameters in
//! JSON.

use neurocan_shared::model::kinds::{
    CompetitiveParams, Decay, EchoStateParams, GngParams, KindError, LinearNeuronParams,
    ParamRange, PerceptronParams, SomParams,
};
use neurocan_shared::model::{
    decode, Activation, Affine, DecodeError, EncodeError, Field, Interval, Layer, ModelFile,
    ModelFileError, NetworkKind, FILE_CRC, FORMAT_VERSION, PREFIX_LEN,
};

fn layer(inputs: u16, outputs: u16, activation: Activation, bias: bool) -> Layer {
    Layer {
        inputs,
        outputs,
        activation,
        bias,
    }
}

fn file(kind: NetworkKind, layers: Vec<Layer>, params: Vec<f32>, weights: Vec<f32>) -> ModelFile {
    let inputs = layers[0].inputs as usize;
    let outputs = layers.last().unwrap().outputs as usize;
    ModelFile {
        format_version: FORMAT_VERSION,
        kind,
        name: kind.name().to_owned(),
        provenance: "shared/tests/kinds.rs".to_owned(),
        layers,
        input_norm: vec![
            Affine {
                offset: 0.5,
                scale: 2.0
            };
            inputs
        ],
        output_denorm: vec![Affine::IDENTITY; outputs],
        envelope: vec![
            Interval {
                min: -1.0,
                max: 2.0
            };
            inputs
        ],
        params,
        input_signals: String::new(),
        output_signals: String::new(),
        weights,
    }
}

fn perceptron() -> ModelFile {
    let params = PerceptronParams { learning_rate: 0.1 }.to_params().to_vec();
    file(
        NetworkKind::Perceptron,
        vec![layer(2, 1, Activation::Sign, true)],
        params,
        vec![0.5, -0.25, 0.125],
    )
}

fn linear_neuron() -> ModelFile {
    let params = LinearNeuronParams {
        learning_rate: 0.5,
        normalised: true,
        regularisation: 1e-3,
        horizon: 3,
    };
    let mut m = file(
        NetworkKind::LinearNeuron,
        vec![layer(3, 1, Activation::Linear, true)],
        params.to_params().to_vec(),
        vec![0.0, 0.5, -0.5, 0.25],
    );
    m.output_denorm = vec![Affine {
        offset: 1.0,
        scale: 3.0,
    }];
    m
}

fn rbf() -> ModelFile {
    file(
        NetworkKind::Rbf,
        vec![
            layer(1, 2, Activation::Gaussian, true),
            layer(2, 1, Activation::Linear, true),
        ],
        vec![],
        vec![-0.5, 0.5, 0.25, 0.75, 1.0, -1.0, 0.5],
    )
}

fn esn() -> ModelFile {
    let params = EchoStateParams {
        spectral_radius: 0.5,
        leak_rate: 1.0,
        input_scaling: 1.0,
        connectivity: 2,
        washout: 10,
    };
    let mut weights = vec![0.5, -0.5, 0.25, 0.0, 0.1, 0.0];
    weights.extend([0.0, 0.4, 0.0, -0.3, 0.0, 0.2, 0.0, 0.0, 0.0]);
    weights.extend([1.0, 2.0, -1.0, 0.5]);
    file(
        NetworkKind::EchoState,
        vec![
            layer(1, 3, Activation::Linear, true),
            layer(3, 3, Activation::Tanh, false),
            layer(3, 1, Activation::Linear, true),
        ],
        params.to_params().to_vec(),
        weights,
    )
}

fn som() -> ModelFile {
    let params = SomParams {
        rows: 2,
        cols: 2,
        learning_rate: Decay {
            initial: 0.5,
            final_value: 0.1,
        },
        radius: Decay {
            initial: 1.0,
            final_value: 0.5,
        },
        steps: 100,
        step: 0,
    };
    let mut weights = vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
    weights.extend([0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0]);
    file(
        NetworkKind::Som,
        vec![
            layer(2, 4, Activation::Linear, false),
            layer(4, 2, Activation::Linear, false),
        ],
        params.to_params().to_vec(),
        weights,
    )
}

fn competitive() -> ModelFile {
    let params = CompetitiveParams {
        learning_rate: Decay {
            initial: 0.5,
            final_value: 0.05,
        },
        steps: 10,
        step: 3,
    };
    file(
        NetworkKind::Competitive,
        vec![layer(2, 3, Activation::Linear, false)],
        params.to_params().to_vec(),
        vec![0.0, 0.0, 1.0, 1.0, 0.0, 1.0],
    )
}

fn gng() -> ModelFile {
    let params = GngParams {
        nodes: 3,
        phase: 7,
        ..GngParams::FRITZKE
    };
    let mut weights = vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]; // 4 prototypes
    weights.extend([0.5, 0.25, 0.0, 0.0]); // errors
    #[rustfmt::skip]
    weights.extend([
        -1.0, 3.0, 0.0, -1.0,
        3.0, -1.0, -1.0, -1.0,
        0.0, -1.0, -1.0, -1.0,
        -1.0, -1.0, -1.0, -1.0,
    ]);
    file(
        NetworkKind::GrowingNeuralGas,
        vec![
            layer(2, 4, Activation::Linear, true),
            layer(4, 4, Activation::Linear, false),
        ],
        params.to_params().to_vec(),
        weights,
    )
}

fn fixtures() -> Vec<ModelFile> {
    vec![
        perceptron(),
        linear_neuron(),
        rbf(),
        esn(),
        som(),
        competitive(),
        gng(),
    ]
}

// ---------------------------------------------------------------------------------------
// Round trips and damage

#[test]
fn every_kind_round_trips_through_bytes_and_json() {
    for model in fixtures() {
        let bytes = model
            .to_bytes()
            .unwrap_or_else(|e| panic!("{}: {e}", model.kind));
        assert_eq!(ModelFile::from_bytes(&bytes).unwrap(), model);
        let json = model.to_json();
        assert_eq!(ModelFile::from_json(&json).unwrap(), model, "{json}");
    }
}

#[test]
fn every_bit_flip_and_truncation_is_rejected_for_every_kind() {
    for model in fixtures() {
        let good = model.to_bytes().unwrap();
        for byte in 0..good.len() {
            for bit in 0..8 {
                let mut bad = good.clone();
                bad[byte] ^= 1 << bit;
                let err = decode(&bad).expect_err("a flipped bit must be rejected");
                let ok = match byte {
                    0..=3 => err == DecodeError::BadMagic,
                    4 | 5 => matches!(err, DecodeError::UnsupportedVersion { .. }),
                    6..=9 => matches!(
                        err,
                        DecodeError::BadLength { .. } | DecodeError::Truncated { .. }
                    ),
                    _ => matches!(err, DecodeError::BadCrc { .. }),
                };
                assert!(ok, "{}: bit {bit} of byte {byte}: {err:?}", model.kind);
            }
        }
        for len in 0..good.len() {
            let needed = if len < PREFIX_LEN {
                PREFIX_LEN
            } else {
                good.len()
            };
            assert_eq!(
                decode(&good[..len]),
                Err(DecodeError::Truncated {
                    needed: needed as u32,
                    available: len as u32
                }),
                "{} truncated to {len}",
                model.kind
            );
        }
    }
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1024))]

        /// Bytes past the framing (the CRC fixed up) reach the kind checks: whatever they
        /// hold, decoding never panics, and what decodes passes the kind checks again.
        #[test]
        fn mutated_family_files_never_panic(
            which in 0usize..7,
            edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        ) {
            let mut bytes = fixtures()[which].to_bytes().unwrap();
            let body = bytes.len() - PREFIX_LEN - 4;
            for (at, value) in edits {
                bytes[PREFIX_LEN + at % body] = value;
            }
            let at = bytes.len() - 4;
            let crc = FILE_CRC.checksum(&bytes[..at]);
            bytes[at..].copy_from_slice(&crc.to_le_bytes());
            if let Ok(view) = decode(&bytes) {
                let owned = ModelFile::from_bytes(&bytes).unwrap();
                prop_assert!(owned.to_bytes().is_ok(), "the encoder takes what the decoder took");
                prop_assert_eq!(view.weights.len(), view.header.parameter_count());
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Kind rules

/// The decoder (on a file written without validation) and the encoder refuse `model` with
/// `expected`.
fn refused(model: ModelFile, expected: DecodeError) {
    assert_eq!(
        model.to_bytes(),
        Err(ModelFileError::Encode(EncodeError::Invalid(expected))),
        "encode {}",
        model.kind
    );
    let header = model.header().unwrap();
    let mut body = postcard::to_allocvec(&header).unwrap();
    body.extend(postcard::to_allocvec(&model.weights).unwrap());
    let total = PREFIX_LEN + body.len() + 4;
    let mut bytes = b"NCAN".to_vec();
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bytes.extend_from_slice(&(total as u32).to_le_bytes());
    bytes.extend(body);
    let crc = FILE_CRC.checksum(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    assert_eq!(
        decode(&bytes).err(),
        Some(expected),
        "decode {}",
        model.kind
    );
}

fn kind(e: KindError) -> DecodeError {
    DecodeError::Kind(e)
}

#[test]
fn layouts_are_the_kinds() {
    let mut m = perceptron();
    m.layers[0].activation = Activation::Tanh;
    refused(
        m,
        DecodeError::UnsupportedActivation {
            layer: 0,
            found: Activation::Tanh,
        },
    );
    let mut m = perceptron();
    m.layers[0].bias = false;
    m.weights.pop();
    refused(
        m,
        kind(KindError::Bias {
            kind: NetworkKind::Perceptron,
            layer: 0,
            expected: true,
        }),
    );
    let mut m = rbf();
    m.layers.pop();
    m.layers[0].outputs = 1;
    m.output_denorm.truncate(1);
    m.weights.truncate(2);
    refused(
        m,
        DecodeError::ShapeMismatch {
            field: Field::Layers,
            expected: 2,
            found: 1,
        },
    );
    let mut m = perceptron();
    m.output_denorm[0].scale = 2.0;
    refused(
        m,
        kind(KindError::OutputMap {
            kind: NetworkKind::Perceptron,
            index: 0,
        }),
    );
}

#[test]
fn parameters_are_counted_and_checked_against_their_ranges() {
    let mut m = perceptron();
    m.params.push(1.0);
    refused(
        m,
        DecodeError::ShapeMismatch {
            field: Field::Params,
            expected: 1,
            found: 2,
        },
    );
    let mut m = esn();
    m.params[0] = 1.2;
    let err = DecodeError::Kind(KindError::Param {
        kind: NetworkKind::EchoState,
        name: "spectral_radius",
        value: 1.2f32.into(),
        range: ParamRange::OpenUnit,
    });
    assert_eq!(
        err.to_string(),
        "echo-state param spectral_radius = 1.2 must be in (0, 1)"
    );
    refused(m, err);
    let mut m = som();
    m.params[6] = 2.5;
    refused(
        m,
        kind(KindError::Param {
            kind: NetworkKind::Som,
            name: "steps",
            value: 2.5f32.into(),
            range: ParamRange::Integer {
                min: 1,
                max: 1 << 24,
            },
        }),
    );
    let mut m = som();
    m.params[3] = 0.9;
    refused(
        m,
        kind(KindError::ParamAbove {
            kind: NetworkKind::Som,
            name: "learning_rate_final",
            limit: "its initial value",
        }),
    );
    let mut m = linear_neuron();
    m.params[0] = 2.0;
    refused(
        m,
        kind(KindError::ParamAbove {
            kind: NetworkKind::LinearNeuron,
            name: "learning_rate",
            limit: "2 (the NLMS stability limit)",
        }),
    );
    let mut m = gng();
    m.params[7] = 100.0;
    refused(
        m,
        kind(KindError::ParamAbove {
            kind: NetworkKind::GrowingNeuralGas,
            name: "phase",
            limit: "insertion_interval - 1",
        }),
    );
}

#[test]
fn weights_obey_their_kinds_rules() {
    let mut m = rbf();
    m.weights[3] = -0.75;
    refused(m, kind(KindError::Width { unit: 1 }));
    let mut m = rbf();
    m.weights[2] = 1e-30;
    refused(m, kind(KindError::Width { unit: 0 }));
    let mut m = esn();
    m.weights[6] = 0.3;
    m.weights[8] = 0.3;
    refused(
        m,
        kind(KindError::Connectivity {
            row: 0,
            limit: 2,
            found: 3,
        }),
    );
    let mut m = som();
    m.params[1] = 3.0;
    refused(
        m,
        kind(KindError::LatticeSize {
            rows: 2,
            cols: 3,
            units: 4,
        }),
    );
    let mut m = som();
    m.weights[15] = 2.0;
    refused(m, kind(KindError::Lattice { unit: 3 }));
    let mut m = gng();
    m.weights[12 + 1] = 4.0; // 0-1 one way only
    refused(m, kind(KindError::Edge { from: 0, to: 1 }));
    let mut m = gng();
    m.weights[12 + 5] = 0.0; // a self edge on node 1
    refused(m, kind(KindError::Edge { from: 1, to: 1 }));
    let mut m = gng();
    m.weights[12 + 1] = 51.0;
    m.weights[12 + 4] = 51.0; // older than max_age
    refused(m, kind(KindError::Edge { from: 0, to: 1 }));
    let mut m = gng();
    m.weights[8 + 3] = 0.5; // an inactive node with an error
    refused(m, kind(KindError::Node { node: 3 }));
    let mut m = gng();
    m.weights[8] = -0.5;
    refused(m, kind(KindError::Node { node: 0 }));
}

#[test]
fn the_limits_hold_the_family_sizes() {
    // A 75-unit ESN with 5 inputs and 6 outputs (the reservoir stored densely) fits.
    let mut lecture = esn();
    lecture.layers = vec![
        layer(5, 75, Activation::Linear, true),
        layer(75, 75, Activation::Tanh, false),
        layer(75, 6, Activation::Linear, true),
    ];
    lecture.input_norm = vec![Affine::IDENTITY; 5];
    lecture.envelope = vec![Interval { min: 0.0, max: 1.0 }; 5];
    lecture.output_denorm = vec![Affine::IDENTITY; 6];
    lecture.weights = vec![0.0; 5 * 75 + 75 + 75 * 75 + 75 * 6 + 6];
    let bytes = lecture.to_bytes().unwrap();
    assert_eq!(ModelFile::from_bytes(&bytes).unwrap(), lecture);
    // And a 64-node growing neural gas.
    let mut big = gng();
    big.layers = vec![
        layer(2, 64, Activation::Linear, true),
        layer(64, 64, Activation::Linear, false),
    ];
    big.output_denorm = vec![Affine::IDENTITY; 64];
    big.weights = vec![0.0; 64 * 2 + 64 + 64 * 64];
    for a in 0..64 {
        for b in 0..64 {
            big.weights[64 * 3 + a * 64 + b] = if a < 3 && b < 3 && a != b { 1.0 } else { -1.0 };
        }
    }
    assert!(big.to_bytes().is_ok());
}

// ---------------------------------------------------------------------------------------
// Named parameters in JSON

#[test]
fn json_names_the_parameters_in_file_order() {
    let json = esn().to_json();
    let at = |s: &str| json.find(s).unwrap_or_else(|| panic!("{s} in {json}"));
    assert!(at("\"spectral_radius\": 0.5") < at("\"leak_rate\": 1.0"));
    assert!(at("\"leak_rate\"") < at("\"washout\": 10.0"));
    // A list is accepted too, and so is another order of the names.
    let listed = json.replace(
        &json[at("\"params\": {")..at("\"weights\"")],
        "\"params\": [0.5, 1.0, 1.0, 2.0, 10.0],\n  ",
    );
    assert_eq!(ModelFile::from_json(&listed).unwrap(), esn());
    let reordered = json.replace(
        "\"spectral_radius\": 0.5,\n    \"leak_rate\": 1.0,",
        "\"leak_rate\": 1.0,\n    \"spectral_radius\": 0.5,",
    );
    assert_ne!(reordered, json);
    assert_eq!(ModelFile::from_json(&reordered).unwrap(), esn());
}

#[test]
fn wrong_parameter_names_are_refused_by_name() {
    let json = esn().to_json();
    let error = |text: &str| ModelFile::from_json(text).unwrap_err().to_string();
    assert_eq!(
        error(&json.replace("\"leak_rate\"", "\"leakage\"")),
        "field params: unknown parameter `leakage` for echo-state (its parameters: \
         spectral_radius, leak_rate, input_scaling, connectivity, washout)"
    );
    assert_eq!(
        error(&json.replace("    \"leak_rate\": 1.0,\n", "")),
        "field params: missing parameter `leak_rate`"
    );
    assert_eq!(
        error(&json.replace(
            "\"leak_rate\": 1.0,",
            "\"leak_rate\": 1.0, \"leak_rate\": 0.5,"
        )),
        "field params: parameter `leak_rate` given twice"
    );
    let mlp = ModelFile::mlp("m", 1, 1, 1, Activation::Tanh, false, vec![0.0; 3]).to_json();
    assert!(mlp.contains("\"params\": []"), "{mlp}");
    assert_eq!(
        error(&mlp.replace("\"params\": []", "\"params\": {\"gain\": 1.0}")),
        "field params: mlp has no named parameters; give them as a list"
    );
}
