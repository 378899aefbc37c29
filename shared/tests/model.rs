//! The model file format, tested from outside the crate: golden bytes both ways, round
//! trips, every bit flip and truncation, fuzzed input, semantic errors and JSON.

use neurocan_shared::model::{
    decode, encode, Activation, Affine, DecodeError, EncodeError, Field, Interval, Layer,
    ModelFile, ModelFileError, NetworkKind, Signal, SignalList, FILE_CRC, FORMAT_VERSION,
    MAX_FILE_LEN, MAX_SIGNAL_TEXT, PREFIX_LEN,
};

/// The fixture: a 2-3-1 tanh MLP with output bias, non-trivial normalisation and envelope,
/// and weights that are exact in binary so the golden bytes are easy to read.
fn small_model() -> ModelFile {
    ModelFile {
        format_version: FORMAT_VERSION,
        kind: NetworkKind::Mlp,
        name: "golden-2-3-1".to_owned(),
        provenance: "fixture".to_owned(),
        layers: vec![
            Layer {
                inputs: 2,
                outputs: 3,
                activation: Activation::Tanh,
                bias: true,
            },
            Layer {
                inputs: 3,
                outputs: 1,
                activation: Activation::Linear,
                bias: true,
            },
        ],
        input_norm: vec![
            Affine {
                offset: 1.0,
                scale: 0.5,
            },
            Affine {
                offset: -2.0,
                scale: 0.25,
            },
        ],
        output_denorm: vec![Affine {
            offset: 10.0,
            scale: 4.0,
        }],
        envelope: vec![
            Interval {
                min: -1.0,
                max: 3.0,
            },
            Interval {
                min: -6.0,
                max: 2.0,
            },
        ],
        params: vec![],
        // Input `a` in metres, `b` dimensionless; output `y` in volts.
        input_signals: "a:m,b".to_owned(),
        output_signals: "y:V".to_owned(),
        weights: vec![
            0.5, -0.25, 1.0, 0.75, -1.5, 0.125, // W1, 3 x 2 row-major
            0.0, 0.25, -0.5, // b1
            1.0, -2.0, 0.5,    // W2, 1 x 3
            0.0625, // b2
        ],
    }
}

/// `small_model()` as a file, field by field. Written out by hand from the layout in the
/// module doc of `neurocan_shared::model`; the CRC was checked with Python's `zlib.crc32`.
#[rustfmt::skip]
const GOLDEN: [u8; 152] = [
    b'N', b'C', b'A', b'N',             // magic
    0x02, 0x00,                         // format version 2, u16 LE
    152, 0, 0, 0,                       // total length, u32 LE
    // postcard(ModelHeader)
    0x00,                               // kind: Mlp (tag 0)
    12, b'g', b'o', b'l', b'd', b'e', b'n', b'-', b'2', b'-', b'3', b'-', b'1', // name
    7, b'f', b'i', b'x', b't', b'u', b'r', b'e', // provenance
    2,                                  // 2 layers
    2, 3, 1, 1,                         //   2 -> 3, Tanh (tag 1), bias
    3, 1, 0, 1,                         //   3 -> 1, Linear (tag 0), bias
    2,                                  // 2 input maps
    0x00, 0x00, 0x80, 0x3f,  0x00, 0x00, 0x00, 0x3f, //   offset 1.0, scale 0.5
    0x00, 0x00, 0x00, 0xc0,  0x00, 0x00, 0x80, 0x3e, //   offset -2.0, scale 0.25
    1,                                  // 1 output map
    0x00, 0x00, 0x20, 0x41,  0x00, 0x00, 0x80, 0x40, //   offset 10.0, scale 4.0
    2,                                  // 2 envelope intervals
    0x00, 0x00, 0x80, 0xbf,  0x00, 0x00, 0x40, 0x40, //   [-1, 3]
    0x00, 0x00, 0xc0, 0xc0,  0x00, 0x00, 0x00, 0x40, //   [-6, 2]
    0,                                  // no params
    5, b'a', b':', b'm', b',', b'b',    // input signals "a:m,b"
    3, b'y', b':', b'V',                // output signals "y:V"
    // postcard(seq<f32>) of the weights
    13,
    0x00, 0x00, 0x00, 0x3f,  0x00, 0x00, 0x80, 0xbe,  0x00, 0x00, 0x80, 0x3f, // W1
    0x00, 0x00, 0x40, 0x3f,  0x00, 0x00, 0xc0, 0xbf,  0x00, 0x00, 0x00, 0x3e,
    0x00, 0x00, 0x00, 0x00,  0x00, 0x00, 0x80, 0x3e,  0x00, 0x00, 0x00, 0xbf, // b1
    0x00, 0x00, 0x80, 0x3f,  0x00, 0x00, 0x00, 0xc0,  0x00, 0x00, 0x00, 0x3f, // W2
    0x00, 0x00, 0x80, 0x3d,                                                 // b2
    0x53, 0xbd, 0xde, 0x78,             // CRC-32/ISO-HDLC 0x78debd53, LE
];

/// Bit patterns, so that `-0.0 != 0.0` and a changed NaN payload would show.
fn bits(values: &[f32]) -> Vec<u32> {
    values.iter().map(|v| v.to_bits()).collect()
}

/// Writes a model file the way the format says, WITHOUT the encoder's validation, so the
/// decoder's semantic checks can be fed files the encoder would refuse to write.
fn unchecked_file(model: &ModelFile) -> Vec<u8> {
    let header = model.header().expect("fixture lists fit the format");
    let mut body = postcard::to_allocvec(&header).expect("header serialises");
    body.extend(postcard::to_allocvec(&model.weights).expect("weights serialise"));
    with_prefix_and_crc(&body)
}

/// Frames `body` with magic, version, length and a correct CRC.
fn with_prefix_and_crc(body: &[u8]) -> Vec<u8> {
    let total = PREFIX_LEN + body.len() + 4;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"NCAN");
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(body);
    let crc = FILE_CRC.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Recomputes the CRC of a (mutated) file in place, if it is long enough to have one.
fn fix_crc(file: &mut [u8]) {
    if file.len() >= PREFIX_LEN + 4 {
        let at = file.len() - 4;
        let crc = FILE_CRC.checksum(&file[..at]);
        file[at..].copy_from_slice(&crc.to_le_bytes());
    }
}

// ---------------------------------------------------------------------------------------
// Golden bytes and round trips

#[test]
fn emit_matches_golden_bytes() {
    assert_eq!(small_model().to_bytes().unwrap(), GOLDEN);
}

#[test]
fn parse_of_golden_bytes_is_the_fixture() {
    assert_eq!(ModelFile::from_bytes(&GOLDEN).unwrap(), small_model());
    let view = decode(&GOLDEN).unwrap();
    assert_eq!(view.crc, 0x78de_bd53);
    let inputs: Vec<_> = view.header.input_signals.iter().collect();
    assert_eq!(
        inputs,
        [
            Signal {
                name: "a",
                unit: "m"
            },
            Signal {
                name: "b",
                unit: ""
            }
        ]
    );
    assert_eq!(view.header.output_signals.len(), 1);
    assert_eq!(view.header.inputs(), 2);
    assert_eq!(view.header.outputs(), 1);
    assert_eq!(view.header.parameter_count(), 13);
    let (w2, b2) = view.layer_weights(1).unwrap();
    assert_eq!(w2.iter().collect::<Vec<_>>(), [1.0, -2.0, 0.5]);
    assert_eq!(b2.iter().collect::<Vec<_>>(), [0.0625]);
    assert!(view.layer_weights(2).is_none());
}

#[test]
fn version_is_written_from_the_one_constant() {
    let bytes = small_model().to_bytes().unwrap();
    assert_eq!(bytes[4..6], FORMAT_VERSION.to_le_bytes());
}

#[test]
fn encode_reports_a_small_buffer_and_a_too_large_model() {
    let model = small_model();
    let header = model.header().unwrap();
    let mut out = [0u8; 151];
    assert_eq!(
        encode(&header, &model.weights, &mut out),
        Err(EncodeError::BufferTooSmall { needed: 152 })
    );
    // 16 inputs x 600 hidden units (with biases) and 1 output: 10,800 weights, over 32 KiB.
    let big = ModelFile::mlp(
        "big",
        16,
        600,
        1,
        Activation::Tanh,
        false,
        vec![0.0; 10_800],
    );
    match big.to_bytes() {
        Err(ModelFileError::Encode(EncodeError::TooLarge { needed })) => {
            assert!(needed as usize > MAX_FILE_LEN)
        }
        other => panic!("expected TooLarge, got {other:?}"),
    }
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    fn finite_f32() -> impl Strategy<Value = f32> {
        use proptest::num::f32::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
        POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
    }

    fn scale_f32() -> impl Strategy<Value = f32> {
        finite_f32().prop_filter("a scale is non-zero", |s| *s != 0.0)
    }

    prop_compose! {
        /// Any valid MLP model of small size.
        fn any_mlp()(
            (i, h, o) in (1u16..=6, 1u16..=12, 1u16..=3),
            tanh in any::<bool>(),
            hidden_bias in any::<bool>(),
            output_bias in any::<bool>(),
            name in "[a-z0-9-]{0,20}",
            provenance in "\\PC{0,60}",
        )(
            weights in proptest::collection::vec(
                finite_f32(),
                (i * h) as usize
                    + usize::from(hidden_bias) * h as usize
                    + (h * o) as usize
                    + usize::from(output_bias) * o as usize,
            ),
            input_norm in proptest::collection::vec((finite_f32(), scale_f32()), i as usize),
            output_denorm in proptest::collection::vec((finite_f32(), scale_f32()), o as usize),
            envelope in proptest::collection::vec((finite_f32(), finite_f32()), i as usize),
            i in Just(i), h in Just(h), o in Just(o), tanh in Just(tanh),
            hidden_bias in Just(hidden_bias), output_bias in Just(output_bias),
            name in Just(name), provenance in Just(provenance),
        ) -> ModelFile {
            let mut model = ModelFile::mlp(
                &name,
                i,
                h,
                o,
                if tanh { Activation::Tanh } else { Activation::Sigmoid },
                output_bias,
                weights,
            );
            model.layers[0].bias = hidden_bias;
            model.provenance = provenance;
            model.input_norm = input_norm
                .into_iter()
                .map(|(offset, scale)| Affine { offset, scale })
                .collect();
            model.output_denorm = output_denorm
                .into_iter()
                .map(|(offset, scale)| Affine { offset, scale })
                .collect();
            model.envelope = envelope
                .into_iter()
                .map(|(a, b)| Interval { min: a.min(b), max: a.max(b) })
                .collect();
            model
        }
    }

    proptest! {
        // The decoder is the product's outside boundary: more cases than the default 256.
        #![proptest_config(ProptestConfig::with_cases(2048))]

        #[test]
        fn encode_then_decode_is_the_identity(model in any_mlp()) {
            let bytes = model.to_bytes().unwrap();
            let back = ModelFile::from_bytes(&bytes).unwrap();
            prop_assert_eq!(bits(&back.weights), bits(&model.weights));
            prop_assert_eq!(&back, &model);
            prop_assert_eq!(back.to_bytes().unwrap(), bytes);
        }

        #[test]
        fn json_round_trip_is_bit_exact(model in any_mlp()) {
            let back = ModelFile::from_json(&model.to_json()).unwrap();
            prop_assert_eq!(bits(&back.weights), bits(&model.weights));
            prop_assert_eq!(back, model);
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let _ = decode(&bytes);
        }

        #[test]
        fn random_bytes_behind_a_valid_prefix_never_panic(
            body in proptest::collection::vec(any::<u8>(), 0..400),
        ) {
            // A valid prefix and CRC get the fuzz past the framing into postcard and the
            // semantic checks.
            let file = with_prefix_and_crc(&body);
            if let Ok(view) = decode(&file) {
                prop_assert!(view.header.validate().is_ok());
                prop_assert_eq!(view.weights.len(), view.header.parameter_count());
            }
        }

        #[test]
        fn mutated_valid_files_never_panic(
            edits in proptest::collection::vec((0usize..142, any::<u8>()), 1..8),
            keep in 0usize..=142,
            crc_fixed in any::<bool>(),
        ) {
            let mut file = GOLDEN.to_vec();
            for (at, value) in edits {
                file[at] = value;
            }
            file.truncate(keep);
            if crc_fixed {
                fix_crc(&mut file);
            }
            if let Ok(view) = decode(&file) {
                prop_assert!(view.header.validate().is_ok());
                prop_assert_eq!(view.weights.len(), view.header.parameter_count());
                for index in 0..view.header.layers.len() {
                    prop_assert!(view.layer_weights(index).is_some());
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Damage to the framing

/// The error a single flipped bit at `byte`, `bit` must give (see the module contract).
fn expected_for_flip(flipped: &[u8], byte: usize) -> Option<DecodeError> {
    let available = flipped.len() as u32;
    match byte {
        0..=3 => Some(DecodeError::BadMagic),
        4 | 5 => Some(DecodeError::UnsupportedVersion {
            found: u16::from_le_bytes([flipped[4], flipped[5]]),
        }),
        6..=9 => {
            let declared = u32::from_le_bytes(flipped[6..10].try_into().unwrap());
            let len = declared as usize;
            Some(
                if (14..=MAX_FILE_LEN).contains(&len) && len > flipped.len() {
                    DecodeError::Truncated {
                        needed: declared,
                        available,
                    }
                } else {
                    DecodeError::BadLength {
                        declared,
                        available,
                    }
                },
            )
        }
        _ => None, // BadCrc, with whatever values
    }
}

#[test]
fn every_single_bit_flip_is_rejected_with_the_right_error() {
    let mut counts = [0usize; 4];
    for byte in 0..GOLDEN.len() {
        for bit in 0..8 {
            let mut file = GOLDEN;
            file[byte] ^= 1 << bit;
            let got = decode(&file).expect_err("a flipped bit must be rejected");
            match expected_for_flip(&file, byte) {
                Some(expected) => assert_eq!(got, expected, "bit {bit} of byte {byte}"),
                None => match got {
                    DecodeError::BadCrc { stored, computed } => {
                        assert_ne!(stored, computed);
                        counts[3] += 1;
                    }
                    other => panic!("bit {bit} of byte {byte}: expected BadCrc, got {other:?}"),
                },
            }
            match got {
                DecodeError::BadMagic => counts[0] += 1,
                DecodeError::UnsupportedVersion { .. } => counts[1] += 1,
                DecodeError::BadLength { .. } | DecodeError::Truncated { .. } => counts[2] += 1,
                _ => {}
            }
        }
    }
    assert_eq!(counts, [32, 16, 32, (152 - 10) * 8]);
}

#[test]
fn every_truncation_is_rejected_as_truncated() {
    for len in 0..GOLDEN.len() {
        let needed = if len < PREFIX_LEN {
            PREFIX_LEN
        } else {
            GOLDEN.len()
        };
        assert_eq!(
            decode(&GOLDEN[..len]),
            Err(DecodeError::Truncated {
                needed: needed as u32,
                available: len as u32,
            }),
            "truncated to {len} bytes"
        );
    }
}

#[test]
fn trailing_bytes_and_foreign_files_are_rejected() {
    let mut long = GOLDEN.to_vec();
    long.push(0);
    assert_eq!(
        decode(&long),
        Err(DecodeError::BadLength {
            declared: 152,
            available: 153
        })
    );
    assert_eq!(decode(b"hello\n"), Err(DecodeError::BadMagic));
    assert_eq!(decode(b"{\"kind\": \"mlp\"}"), Err(DecodeError::BadMagic));
    // A later version, and the earlier one: a version-1 file has no signal lists, so this
    // build refuses it by its version (re-export it: `model export --json` of an old build,
    // `model import` here).
    for version in [3, 1] {
        let mut other = GOLDEN;
        other[4] = version;
        assert_eq!(
            decode(&other),
            Err(DecodeError::UnsupportedVersion {
                found: u16::from(version)
            })
        );
    }
}

#[test]
fn body_that_is_not_postcard_is_malformed() {
    // Trailing byte between the weights and the CRC.
    let mut body = GOLDEN[PREFIX_LEN..GOLDEN.len() - 4].to_vec();
    body.push(0);
    assert_eq!(
        decode(&with_prefix_and_crc(&body)),
        Err(DecodeError::Malformed)
    );
    // Unknown network kind tag.
    let mut body = GOLDEN[PREFIX_LEN..GOLDEN.len() - 4].to_vec();
    body[0] = 99;
    assert_eq!(
        decode(&with_prefix_and_crc(&body)),
        Err(DecodeError::Malformed)
    );
    // A name that is not UTF-8.
    let mut body = GOLDEN[PREFIX_LEN..GOLDEN.len() - 4].to_vec();
    body[2] = 0xff;
    assert_eq!(
        decode(&with_prefix_and_crc(&body)),
        Err(DecodeError::Malformed)
    );
    // A weight count that is one too many for the bytes.
    let mut body = GOLDEN[PREFIX_LEN..GOLDEN.len() - 4].to_vec();
    let count_at = body.len() - 13 * 4 - 1;
    body[count_at] = 14;
    assert_eq!(
        decode(&with_prefix_and_crc(&body)),
        Err(DecodeError::Malformed)
    );
    // Five layers: more than MAX_LAYERS.
    let mut body = GOLDEN[PREFIX_LEN..GOLDEN.len() - 4].to_vec();
    body[1 + 13 + 8] = 5;
    assert_eq!(
        decode(&with_prefix_and_crc(&body)),
        Err(DecodeError::Malformed)
    );
}

// ---------------------------------------------------------------------------------------
// Semantic errors: the decoder rejects them, and the encoder refuses to write them.

/// Checks that the decoder rejects `model` (written without validation) with `expected`,
/// and that the encoder refuses to write it with the same error.
fn assert_rejected(model: ModelFile, expected: DecodeError) {
    assert_eq!(decode(&unchecked_file(&model)), Err(expected), "decode");
    assert_eq!(
        model.to_bytes(),
        Err(ModelFileError::Encode(EncodeError::Invalid(expected))),
        "encode"
    );
}

#[test]
fn list_lengths_must_match_the_layers() {
    let mut m = small_model();
    m.input_norm.pop();
    assert_rejected(
        m,
        DecodeError::ShapeMismatch {
            field: Field::InputNorm,
            expected: 2,
            found: 1,
        },
    );
    let mut m = small_model();
    m.output_denorm.push(Affine::IDENTITY);
    assert_rejected(
        m,
        DecodeError::ShapeMismatch {
            field: Field::OutputDenorm,
            expected: 1,
            found: 2,
        },
    );
    let mut m = small_model();
    m.envelope.push(Interval { min: 0.0, max: 1.0 });
    assert_rejected(
        m,
        DecodeError::ShapeMismatch {
            field: Field::Envelope,
            expected: 2,
            found: 3,
        },
    );
    let mut m = small_model();
    m.weights.pop();
    assert_rejected(
        m,
        DecodeError::ShapeMismatch {
            field: Field::Weights,
            expected: 13,
            found: 12,
        },
    );
    let mut m = small_model();
    m.layers.clear();
    assert_rejected(
        m,
        DecodeError::ShapeMismatch {
            field: Field::Layers,
            expected: 1,
            found: 0,
        },
    );
}

#[test]
fn layers_must_chain_and_be_non_empty() {
    let mut m = small_model();
    m.layers[1].inputs = 4;
    assert_rejected(
        m,
        DecodeError::LayerChain {
            layer: 1,
            expected: 3,
            found: 4,
        },
    );
    let mut m = small_model();
    m.layers[0].outputs = 0;
    m.layers[1].inputs = 0;
    assert_rejected(m, DecodeError::EmptyLayer { layer: 0 });
}

#[test]
fn every_number_must_be_finite_and_every_scale_non_zero() {
    for (index, bad) in [(5, f32::NAN), (12, f32::INFINITY), (0, f32::NEG_INFINITY)] {
        let mut m = small_model();
        m.weights[index] = bad;
        assert_rejected(
            m,
            DecodeError::NonFiniteWeight {
                index: index as u32,
            },
        );
    }
    let mut m = small_model();
    m.input_norm[1].scale = 0.0;
    assert_rejected(
        m,
        DecodeError::BadNormalisation {
            field: Field::InputNorm,
            index: 1,
        },
    );
    let mut m = small_model();
    m.output_denorm[0].offset = f32::INFINITY;
    assert_rejected(
        m,
        DecodeError::BadNormalisation {
            field: Field::OutputDenorm,
            index: 0,
        },
    );
    let mut m = small_model();
    m.input_norm[0].offset = f32::NAN;
    assert_rejected(
        m,
        DecodeError::BadNormalisation {
            field: Field::InputNorm,
            index: 0,
        },
    );
    let mut m = small_model();
    m.envelope[1] = Interval { min: 3.0, max: 2.0 };
    assert_rejected(m, DecodeError::BadEnvelope { index: 1 });
    let mut m = small_model();
    m.envelope[0].min = f32::NAN;
    assert_rejected(m, DecodeError::BadEnvelope { index: 0 });
    let mut m = small_model();
    m.params = vec![1.0, f32::NAN];
    assert_rejected(m, DecodeError::NonFiniteParam { index: 1 });
}

#[test]
fn semantic_errors_name_what_they_are_about() {
    let cases = [
        (
            DecodeError::ShapeMismatch {
                field: Field::Hidden,
                expected: 40,
                found: 20,
            },
            "shape mismatch in hidden units: expected 40, found 20",
        ),
        (
            DecodeError::WrongKind {
                expected: NetworkKind::Mlp,
                found: NetworkKind::Rbf,
            },
            "wrong network kind: expected mlp, found rbf",
        ),
        (
            DecodeError::NonFiniteWeight { index: 7 },
            "weight 7 is not finite",
        ),
        (
            DecodeError::BadNormalisation {
                field: Field::OutputDenorm,
                index: 0,
            },
            "output de-normalisation entry 0 is not finite or has zero scale",
        ),
        (
            DecodeError::BadCrc {
                stored: 1,
                computed: 0x4d68_867f,
            },
            "bad CRC: file says 0x00000001, contents give 0x4d68867f",
        ),
    ];
    for (error, text) in cases {
        assert_eq!(error.to_string(), text);
    }
}

// ---------------------------------------------------------------------------------------
// JSON

#[test]
fn json_round_trip_of_the_fixture_gives_the_golden_bytes() {
    let json = small_model().to_json();
    assert!(json.contains("\"kind\": \"mlp\""), "{json}");
    assert!(json.contains("\"activation\": \"tanh\""), "{json}");
    let back = ModelFile::from_json(&json).unwrap();
    assert_eq!(back.to_bytes().unwrap(), GOLDEN);
}

/// The fixture's JSON with `from` replaced by `to` (which must occur exactly once).
fn json_with(from: &str, to: &str) -> String {
    let json = small_model().to_json();
    assert_eq!(json.matches(from).count(), 1, "{from:?} in {json}");
    json.replace(from, to)
}

fn json_error(text: &str) -> String {
    ModelFile::from_json(text)
        .expect_err("bad JSON must be refused")
        .to_string()
}

#[test]
fn json_errors_name_the_field() {
    let wrong_type = json_error(&json_with("0.0625", "\"x\""));
    assert!(
        wrong_type.starts_with("field weights[12]: invalid type"),
        "{wrong_type}"
    );
    let bad_variant = json_error(&json_with("\"tanh\"", "\"relu\""));
    assert!(
        bad_variant.starts_with("field layers[0].activation: unknown variant `relu`"),
        "{bad_variant}"
    );
    let unknown = json_error(&json_with("\"provenance\"", "\"provenanse\""));
    assert!(unknown.contains("unknown field `provenanse`"), "{unknown}");
    let missing = json_error(&json_with("\"weights\"", "\"_weights\""));
    assert!(missing.contains("unknown field `_weights`"), "{missing}");
    let text = small_model().to_json();
    let without_weights = text[..text.find(",\n  \"weights\"").unwrap()].to_owned() + "}";
    let missing = json_error(&without_weights);
    assert!(missing.contains("missing field `weights`"), "{missing}");
    let trailing = json_error(&(text.clone() + "]"));
    assert!(trailing.contains("trailing characters"), "{trailing}");
    let negative_size = json_error(&json_with("\"inputs\": 3", "\"inputs\": -3"));
    assert!(
        negative_size.starts_with("field layers[1].inputs: invalid value"),
        "{negative_size}"
    );
}

#[test]
fn json_that_makes_an_invalid_model_is_refused_with_the_decoder_error() {
    let json = json_with("\"scale\": 0.25", "\"scale\": 0.0");
    let model = ModelFile::from_json(&json).unwrap();
    assert_eq!(
        model.to_bytes().unwrap_err().to_string(),
        "invalid model: input normalisation entry 1 is not finite or has zero scale"
    );
    let json = json_with("\"format_version\": 2", "\"format_version\": 7");
    let model = ModelFile::from_json(&json).unwrap();
    assert_eq!(model.to_bytes(), Err(ModelFileError::UnsupportedVersion(7)));
}

#[test]
fn header_lists_longer_than_the_format_allows_are_refused() {
    let mut m = small_model();
    m.params = vec![0.0; 9];
    assert_eq!(
        m.to_bytes(),
        Err(ModelFileError::TooMany {
            what: "params",
            found: 9,
            limit: 8
        })
    );
    let mut m = small_model();
    m.layers = vec![m.layers[0]; 5];
    assert_eq!(
        m.to_bytes(),
        Err(ModelFileError::TooMany {
            what: "layers",
            found: 5,
            limit: 4
        })
    );
}

#[test]
fn overlong_varints_are_refused_so_one_model_has_one_encoding() {
    let body = &GOLDEN[PREFIX_LEN..GOLDEN.len() - 4];
    // Every field of the body in turn would parse with a padded varint; the decoder reads
    // postcard, so pad the first one (the kind, varint 0 = mlp) and the weight count.
    let mut padded_kind = vec![0x80, 0x00];
    padded_kind.extend_from_slice(&body[1..]);
    assert_eq!(
        decode(&with_prefix_and_crc(&padded_kind)),
        Err(DecodeError::NonCanonical)
    );
    let header_len = {
        let (_, rest) =
            postcard::take_from_bytes::<neurocan_shared::model::ModelHeader<'_>>(body).unwrap();
        body.len() - rest.len()
    };
    let count = body[header_len];
    assert!(
        count < 0x80,
        "the fixture's weight count is one varint byte"
    );
    let mut padded_count = body[..header_len].to_vec();
    padded_count.extend([count | 0x80, 0x00]);
    padded_count.extend_from_slice(&body[header_len + 1..]);
    assert_eq!(
        decode(&with_prefix_and_crc(&padded_count)),
        Err(DecodeError::NonCanonical)
    );
    // The unpadded body is the golden file itself.
    assert_eq!(with_prefix_and_crc(body), GOLDEN);
    assert!(decode(&GOLDEN).is_ok());
}

#[test]
fn unknown_fields_inside_nested_objects_are_refused() {
    for (from, to, field) in [
        (
            "\"bias\": true",
            "\"bias\": true, \"dropout\": 0.5",
            "dropout",
        ),
        ("\"scale\": 0.25", "\"scale\": 0.25, \"shift\": 1", "shift"),
    ] {
        let text = small_model().to_json();
        let at = text
            .find(from)
            .unwrap_or_else(|| panic!("{from:?} in {text}"));
        let json = format!("{}{to}{}", &text[..at], &text[at + from.len()..]);
        let error = json_error(&json);
        assert!(
            error.contains(&format!("unknown field `{field}`")),
            "{error}"
        );
    }
}

// ---------------------------------------------------------------------------------------
// Signal names and units

#[test]
fn signal_lists_name_every_signal_or_none_and_keep_their_rules() {
    let model = |inputs: &str, outputs: &str| ModelFile {
        input_signals: inputs.to_owned(),
        output_signals: outputs.to_owned(),
        ..small_model()
    };
    // None named is valid, and so is every one.
    assert!(model("", "").to_bytes().is_ok());
    assert!(model("a:m,b", "").to_bytes().is_ok());
    // Three names for two inputs: refused by the encoder, and by the decoder too.
    let three = model("a,b,c", "y");
    let refused = |m: &ModelFile| match m.to_bytes() {
        Err(ModelFileError::Encode(EncodeError::Invalid(e))) => e,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        refused(&three),
        DecodeError::ShapeMismatch {
            field: Field::InputSignals,
            expected: 2,
            found: 3
        }
    );
    assert_eq!(
        decode(&unchecked_file(&three)).unwrap_err(),
        refused(&three)
    );
    // An empty name, a unit with a colon, a control character, an overlong name.
    let long = "x".repeat(MAX_SIGNAL_TEXT + 1);
    for (inputs, index) in [
        (",b".to_owned(), 0),
        ("a,b:m:s".to_owned(), 1),
        ("a,b\n".to_owned(), 1),
        (format!("a,{long}"), 1),
    ] {
        let bad = model(&inputs, "");
        assert_eq!(
            decode(&unchecked_file(&bad)).unwrap_err(),
            DecodeError::BadSignal {
                field: Field::InputSignals,
                index
            },
            "{inputs:?}"
        );
    }
    assert!(SignalList("").is_empty() && SignalList("").iter().next().is_none());
}

#[test]
fn a_version_1_json_export_imports_as_version_2() {
    // Version 1's JSON is version 2's without signals.
    let mut json: serde_json::Value = serde_json::from_str(&small_model().to_json()).unwrap();
    let object = json.as_object_mut().unwrap();
    object.remove("input_signals");
    object.remove("output_signals");
    object.insert("format_version".into(), 1.into());
    let imported = ModelFile::from_json(&json.to_string()).unwrap();
    let bytes = imported.to_bytes().unwrap();
    assert_eq!(u16::from_le_bytes([bytes[4], bytes[5]]), FORMAT_VERSION);
    assert!(decode(&bytes).unwrap().header.input_signals.is_empty());
    // A version this build does not know is refused, naming it.
    object_version(&mut json, 7);
    let err = ModelFile::from_json(&json.to_string())
        .unwrap()
        .to_bytes()
        .unwrap_err();
    assert_eq!(err, ModelFileError::UnsupportedVersion(7));
}

fn object_version(json: &mut serde_json::Value, version: u16) {
    json.as_object_mut()
        .unwrap()
        .insert("format_version".into(), version.into());
}
