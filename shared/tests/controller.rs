//! Controller files, tested from outside the crate: golden bytes built by hand from the
//! postcard rules, round trips, every bit flip and truncation, the law rules, the kind
//! checks of both decoders, and JSON.

use neurocan_shared::control::{
    ConfigError, EnvelopePolicy, LawConfig, LqrConfig, NctcConfig, PdConfig, Predictor, SafeLaw,
};
use neurocan_shared::model::controller::{decode_controller, ControllerFile, NetCrcs};
use neurocan_shared::model::{
    decode, DecodeError, ModelFile, ModelFileError, NetworkKind, FILE_CRC, FORMAT_VERSION,
};

fn pd() -> ControllerFile {
    ControllerFile::new(
        "pd",
        "",
        LawConfig::Pd(PdConfig {
            kp: -2.0,
            kd: -0.5,
            period: 0.25,
            torque_limit: 4.0,
        }),
        NetCrcs::default(),
    )
}

fn nctc(law: fn(NctcConfig) -> LawConfig, ki: f32, arm: [f32; 2]) -> ControllerFile {
    ControllerFile::new(
        "nctc",
        "fixture",
        law(NctcConfig {
            l0: 25.0,
            l1: 10.0,
            ki,
            integral_limit: 0.5,
            arm_gains: arm,
            pendulum_accel_limit: 300.0,
            arm_accel_limit: 400.0,
            period: 0.01,
            torque_limit: 30.0,
            fallback: SafeLaw::Lqr(LqrConfig {
                gains: [-1.0, -40.0, -4.0, -7.0],
                period: 0.01,
                torque_limit: 30.0,
            }),
            envelope_policy: EnvelopePolicy::Fallback,
        }),
        NetCrcs {
            n_u: Some(0x1234_5678),
            n_cr: Some(0x9ABC_DEF0),
            model: None,
        },
    )
}

#[test]
fn golden_bytes_follow_the_postcard_rules() {
    // Body: kind (varint 5 = Controller), name "pd" (length 2), provenance "" (length 0),
    // law (variant 0 = Pd) with kp, kd, period, torque_limit as little-endian f32, then the
    // three net CRCs (n_u, n_cr, model) as None (0) and the predictor as None (0).
    let mut body = vec![5u8, 2, b'p', b'd', 0, 0];
    for v in [-2.0f32, -0.5, 0.25, 4.0] {
        body.extend(v.to_le_bytes());
    }
    body.extend([0, 0, 0, 0]);
    let total = 10 + body.len() + 4;
    let mut expected = b"NCAN".to_vec();
    expected.extend(FORMAT_VERSION.to_le_bytes());
    expected.extend((total as u32).to_le_bytes());
    expected.extend(&body);
    let crc = FILE_CRC.checksum(&expected);
    expected.extend(crc.to_le_bytes());
    let bytes = pd().to_bytes().unwrap();
    assert_eq!(bytes, expected);
    assert_eq!(ControllerFile::from_bytes(&expected).unwrap(), pd());
    assert_eq!(decode_controller(&expected).unwrap().crc, crc);
}

#[test]
fn every_law_round_trips() {
    let files = [
        pd(),
        ControllerFile::new(
            "lqr",
            "x",
            LawConfig::Lqr(LqrConfig {
                gains: [1.0, 2.0, 3.0, 4.0],
                period: 0.01,
                torque_limit: 1.0,
            }),
            NetCrcs::default(),
        ),
        nctc(LawConfig::Nctc, 0.0, [0.0; 2]),
        nctc(LawConfig::NctcIntegral, 12.0, [0.0; 2]),
        nctc(LawConfig::NctcArm, 0.0, [1.5, 2.5]),
        nctc(LawConfig::NctcArm, 0.0, [1.5, 2.5]).with_predictor(Predictor { delay: 2 }, 0xABCD),
    ];
    for file in files {
        let bytes = file.to_bytes().unwrap();
        assert_eq!(ControllerFile::from_bytes(&bytes).unwrap(), file);
        let json = file.to_json();
        assert_eq!(ControllerFile::from_json(&json).unwrap(), file, "{json}");
    }
}

#[test]
fn every_single_bit_flip_and_truncation_is_rejected() {
    let bytes = nctc(LawConfig::NctcArm, 0.0, [1.0, 2.0])
        .to_bytes()
        .unwrap();
    for byte in 0..bytes.len() {
        for bit in 0..8 {
            let mut flipped = bytes.clone();
            flipped[byte] ^= 1 << bit;
            let e = decode_controller(&flipped).unwrap_err();
            let expected_kind = match byte {
                0..=3 => matches!(e, DecodeError::BadMagic),
                4..=5 => matches!(e, DecodeError::UnsupportedVersion { .. }),
                6..=9 => matches!(
                    e,
                    DecodeError::BadLength { .. } | DecodeError::Truncated { .. }
                ),
                _ => matches!(e, DecodeError::BadCrc { .. }),
            };
            assert!(expected_kind, "byte {byte} bit {bit}: {e:?}");
        }
    }
    for len in 0..bytes.len() {
        let e = decode_controller(&bytes[..len]).unwrap_err();
        assert!(
            matches!(e, DecodeError::Truncated { .. }),
            "length {len}: {e:?}"
        );
    }
}

#[test]
fn the_two_decoders_refuse_each_others_files() {
    let controller = pd().to_bytes().unwrap();
    assert_eq!(decode(&controller), Err(DecodeError::NotANetwork));
    let net = ModelFile::mlp(
        "n_u",
        5,
        20,
        1,
        neurocan_shared::model::Activation::Tanh,
        false,
        vec![0.0; 5 * 20 + 20 + 20],
    )
    .to_bytes()
    .unwrap();
    assert_eq!(
        decode_controller(&net),
        Err(DecodeError::NotAController {
            found: NetworkKind::Mlp
        })
    );
}

fn refused(file: ControllerFile) -> DecodeError {
    match file.to_bytes() {
        Err(ModelFileError::Encode(neurocan_shared::model::EncodeError::Invalid(e))) => e,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn the_law_rules_are_enforced_with_their_reason() {
    let mut missing = nctc(LawConfig::Nctc, 0.0, [0.0; 2]);
    missing.nets.n_cr = None;
    assert!(matches!(
        refused(missing),
        DecodeError::BadController(ConfigError::Law(_))
    ));
    let mut pd_with_nets = pd();
    pd_with_nets.nets.n_u = Some(1);
    assert!(matches!(
        refused(pd_with_nets),
        DecodeError::BadController(ConfigError::Law(_))
    ));
    assert!(matches!(
        refused(nctc(LawConfig::NctcIntegral, 0.0, [0.0; 2])),
        DecodeError::BadController(ConfigError::Law(_))
    ));
    let mut nan = pd();
    if let LawConfig::Pd(c) = &mut nan.law {
        c.kd = f32::NAN;
    }
    assert_eq!(
        refused(nan),
        DecodeError::BadController(ConfigError::Gain("kd"))
    );
}

#[test]
fn json_shows_crcs_in_hex_and_names_the_bad_field() {
    let json = nctc(LawConfig::Nctc, 0.0, [0.0; 2]).to_json();
    assert!(json.contains("\"n_u\": \"0x12345678\""), "{json}");
    let bad = json.replace("\"0x12345678\"", "\"12345678\"");
    let e = ControllerFile::from_json(&bad).unwrap_err().to_string();
    assert!(e.contains("nets.n_u"), "{e}");
    let unknown = json.replace("\"l0\"", "\"l_zero\"");
    let e = ControllerFile::from_json(&unknown).unwrap_err().to_string();
    assert!(e.contains("l_zero"), "{e}");
}

#[test]
fn a_predictor_names_its_model_and_a_delay_it_can_undo() {
    let ok = pd().with_predictor(Predictor { delay: 1 }, 7);
    assert!(ok.to_bytes().is_ok());
    let mut no_model = ok.clone();
    no_model.nets.model = None;
    assert!(matches!(
        refused(no_model),
        DecodeError::BadController(ConfigError::Law(_))
    ));
    let mut stray = pd();
    stray.nets.model = Some(7);
    assert!(matches!(
        refused(stray),
        DecodeError::BadController(ConfigError::Law(_))
    ));
    assert_eq!(
        refused(pd().with_predictor(Predictor { delay: 0 }, 7)),
        DecodeError::BadController(ConfigError::Limit("predictor.delay"))
    );
    assert_eq!(
        refused(pd().with_predictor(Predictor { delay: 5 }, 7)),
        DecodeError::BadController(ConfigError::Limit("predictor.delay"))
    );
}

#[test]
fn an_overlong_varint_in_a_controller_file_is_refused() {
    let bytes = pd().to_bytes().unwrap();
    let body = &bytes[10..bytes.len() - 4];
    assert_eq!(body[0], 5, "kind controller");
    // Kind 5 as two varint bytes: the same value, a second encoding.
    let mut padded = vec![0x85, 0x00];
    padded.extend_from_slice(&body[1..]);
    let total = 10 + padded.len() + 4;
    let mut file = b"NCAN".to_vec();
    file.extend(FORMAT_VERSION.to_le_bytes());
    file.extend((total as u32).to_le_bytes());
    file.extend(&padded);
    let crc = FILE_CRC.checksum(&file);
    file.extend(crc.to_le_bytes());
    assert_eq!(decode_controller(&file), Err(DecodeError::NonCanonical));
}
