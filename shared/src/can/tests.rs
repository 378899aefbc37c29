//! Golden bytes both ways, decoder robustness and id layout.
use embedded_can::{ExtendedId, Frame, Id, StandardId};
use proptest::prelude::*;

use super::*;

fn node1() -> NodeId {
    NodeId::new(1).unwrap()
}

/// Encode `message` for node 1, check id and bytes, decode the golden bytes back.
fn golden(message: Message, id: u16, bytes: &[u8]) {
    let frame: RawFrame = message.encode(node1()).unwrap();
    assert_eq!(frame.id(), Id::Standard(StandardId::new(id).unwrap()));
    assert_eq!(frame.data(), bytes, "{message:?}");
    let golden = RawFrame::new(StandardId::new(id).unwrap(), bytes).unwrap();
    let (node, decoded) = Message::decode_frame(&golden).unwrap();
    assert_eq!(node, node1());
    assert_eq!(decoded, message);
}

#[test]
fn sensor_state_golden() {
    golden(
        Message::Sensor(SensorState {
            alpha: 0.5,
            beta: -0.1,
            alpha_rate: 1.0,
            beta_rate: -2.5,
            seq: 7,
        }),
        0x021,
        &[0xE8, 0x03, 0xCE, 0x4F, 0x06, 0x18, 0xFC, 0x07],
    );
}

#[test]
fn sensor_not_available_is_nan() {
    let frame: RawFrame = Message::Sensor(SensorState {
        alpha: f32::NAN,
        beta: 0.0,
        alpha_rate: 0.0,
        beta_rate: 0.0,
        seq: 255,
    })
    .encode(node1())
    .unwrap();
    assert_eq!(frame.data(), [0x00, 0x20, 0, 0, 0, 0, 0, 0xFF]);
    let (_, Message::Sensor(s)) = Message::decode_frame(&frame).unwrap() else {
        panic!("not a sensor frame");
    };
    assert!(s.alpha.is_nan());
    assert_eq!(s.beta, 0.0);
}

#[test]
fn actuator_command_golden() {
    golden(
        Message::Actuator(ActuatorCommand {
            torque: -1.234,
            seq: 7,
            flags: ActuatorFlags {
                saturated: true,
                watchdog: true,
                ..Default::default()
            },
            controller: ControllerId::Nctc,
            mode: NodeMode::Running,
        }),
        0x031,
        // Torque: the IEEE-754 bits of -1.234f32 (0xBF9DF3B6), then seq, flags, law, mode.
        &[0xB6, 0xF3, 0x9D, 0xBF, 0x07, 0x11, 0x21, 0x00],
    );
}

#[test]
fn actuator_torque_travels_bit_for_bit() {
    for torque in [0.0f32, -0.0, 1e-30, 29.999_998, -30.0, f32::MIN_POSITIVE] {
        let message = Message::Actuator(ActuatorCommand {
            torque,
            ..ActuatorCommand::default()
        });
        let frame: RawFrame = message.encode(node1()).unwrap();
        let (_, Message::Actuator(a)) = Message::decode_frame(&frame).unwrap() else {
            panic!("not an actuator frame");
        };
        assert_eq!(a.torque.to_bits(), torque.to_bits());
    }
    let nan = Message::Actuator(ActuatorCommand {
        torque: f32::NAN,
        ..ActuatorCommand::default()
    });
    assert_eq!(
        nan.encode::<RawFrame>(node1()),
        Err(EncodeError::NonFinite { signal: "Torque" })
    );
}

#[test]
fn the_sensor_frame_carries_any_arm_angle_wrapped() {
    // 40 turns and a bit: the frame carries the angle modulo 2π, exactly as wrapped.
    let alpha = 40.0 * core::f64::consts::TAU + 0.3;
    let (s, clipped) = SensorState::from_plant_state(&[alpha, -7.0, 1.0, 90.0], 3);
    assert!(!clipped || s.beta_rate.is_nan());
    assert!((f64::from(s.alpha) - 0.3).abs() < 1e-6, "{}", s.alpha);
    assert!((f64::from(s.beta) - (-7.0 + core::f64::consts::TAU)).abs() < 1e-6);
    assert!(
        clipped && s.beta_rate.is_nan(),
        "90 rad/s is outside ±81.91"
    );
    let frame: RawFrame = Message::Sensor(s).encode(node1()).unwrap();
    let (_, Message::Sensor(d)) = Message::decode_frame(&frame).unwrap() else {
        panic!("not a sensor frame");
    };
    assert!((d.alpha - 0.3).abs() <= 0.00025 + 1e-6);
}

#[test]
fn scaled_signals_are_exact_in_f32() {
    // The codecs scale in f32: a raw value of a scaled signal must be exact in f32.
    for spec in &signal::MESSAGES {
        for s in spec.signals {
            if s.factor != 1.0 || s.offset != 0.0 {
                assert!(s.len <= 24 && !s.ieee, "{}.{}", spec.name, s.name);
            }
        }
    }
}

#[test]
fn reference_golden() {
    golden(
        Message::Reference(ReferenceSetpoint {
            beta: 0.25,
            beta_rate: -0.25,
            beta_accel: 1.5,
        }),
        0x041,
        &[0xF4, 0x01, 0xCE, 0xFF, 0x1E, 0x00],
    );
}

#[test]
fn mode_commands_golden() {
    golden(Message::Mode(ModeCommand::Idle), 0x011, &[0, 0]);
    golden(Message::Mode(ModeCommand::Arm), 0x011, &[1, 0]);
    golden(
        Message::Mode(ModeCommand::Run(ControllerId::Nctc)),
        0x011,
        &[2, 1],
    );
    golden(Message::Mode(ModeCommand::Stop), 0x011, &[3, 0]);
}

#[test]
fn transfer_golden() {
    golden(
        Message::TransferControl(TransferControl::Begin {
            role: ModelRole::ComputedReference,
            length: 700,
            file_crc: 0xDEAD_BEEF,
        }),
        0x051,
        &[0x01, 0x01, 0xBC, 0x02, 0xEF, 0xBE, 0xAD, 0xDE],
    );
    golden(
        Message::TransferControl(TransferControl::Commit),
        0x051,
        &[2, 0, 0, 0, 0, 0, 0, 0],
    );
    golden(
        Message::TransferStatus(TransferStatus {
            op: TransferOp::Data,
            role: 0,
            result: TransferResult::BadCrc,
            detail: 0,
            received: 700,
            staged_roles: 0,
            active_roles: 3,
        }),
        0x061,
        &[0x04, 0x00, 0x08, 0x00, 0xBC, 0x02, 0x00, 0x03],
    );
}

#[test]
fn telemetry_golden() {
    golden(
        Message::Status(Status {
            mode: NodeMode::Running,
            controller: ControllerId::Nctc,
            faults: FaultFlags(FaultFlags::WATCHDOG | FaultFlags::NON_FINITE),
            overruns: 300,
            envelope_violations: 2,
            watchdog_trips: 1,
            seq: 42,
        }),
        0x071,
        &[0x12, 0x09, 0x2C, 0x01, 0x02, 0x00, 0x01, 0x2A],
    );
    golden(
        Message::ModelInfo(ModelInfo {
            role: ModelRole::ComputedReference,
            active_crc: Some(0x1234_5678),
            staged: false,
            active_slot: 1,
            law: None,
        }),
        0x091,
        &[0x11, 0x78, 0x56, 0x34, 0x12, 0x01],
    );
    golden(
        Message::ModelInfo(ModelInfo {
            role: ModelRole::Controller,
            active_crc: Some(0x1234_5678),
            staged: false,
            active_slot: 0,
            law: Some(ControllerId::NctcArm),
        }),
        0x091,
        &[0x12, 0x78, 0x56, 0x34, 0x12, 0x42],
    );
    golden(
        Message::Counters(Counters {
            unknown_ids: 1,
            bad_frames: 0x0203,
            non_finite_inputs: 4,
            bus_errors: 0xFFFF,
        }),
        0x081,
        &[1, 0, 3, 2, 4, 0, 0xFF, 0xFF],
    );
    golden(
        Message::Heartbeat(Heartbeat {
            counter: 9,
            mode: NodeMode::Armed,
            uptime_s: 513,
        }),
        0x0A1,
        &[9, 1, 1, 2],
    );
}

#[test]
fn the_excited_flag_is_bit_46_and_leaves_the_rest_of_the_frame_as_it_was() {
    // The golden frame of `actuator_command_golden` with Excited set: only bit 46 changes.
    golden(
        Message::Actuator(ActuatorCommand {
            torque: -1.234,
            seq: 7,
            flags: ActuatorFlags {
                saturated: true,
                watchdog: true,
                excited: true,
                ..Default::default()
            },
            controller: ControllerId::Nctc,
            mode: NodeMode::Running,
        }),
        0x031,
        &[0xB6, 0xF3, 0x9D, 0xBF, 0x07, 0x51, 0x21, 0x00],
    );
}

#[test]
fn excitation_golden() {
    let spec = ExcitationSpec {
        signal: ExcitationSignal::Aprbs {
            hold_min: 3,
            hold_max: 9,
        },
        amplitude: 0.5,
        seed: 0x123,
        periods: 1000,
    };
    // Kind 2 | seed 0x123 << 4, amplitude 1000 steps, band 3..9, 1000 periods.
    golden(
        Message::Excitation(ExcitationCommand::Start(spec)),
        0x0D1,
        &[0x32, 0x12, 0xE8, 0x03, 0x03, 0x09, 0xE8, 0x03],
    );
    golden(Message::Excitation(ExcitationCommand::Stop), 0x0D1, &[0; 8]);
    // A PRBS carries its one hold in both band bytes.
    golden(
        Message::Excitation(ExcitationCommand::Start(ExcitationSpec {
            signal: ExcitationSignal::Prbs { hold: 4 },
            amplitude: 0.001,
            seed: 1,
            periods: 0,
        })),
        0x0D1,
        &[0x11, 0x00, 0x02, 0x00, 0x04, 0x04, 0x00, 0x00],
    );
    golden(
        Message::ExcitationStatus(ExcitationStatus {
            state: ExcitationState::Running,
            kind: Some(ExcitationKind::Aprbs),
            seed: 0x123,
            samples: 70_000,
        }),
        0x0E1,
        &[0x21, 0x23, 0x01, 0x00, 0x70, 0x11, 0x01, 0x00],
    );
    golden(
        Message::ExcitationStatus(ExcitationStatus::default()),
        0x0E1,
        &[0; 8],
    );
}

#[test]
fn a_bad_excitation_command_is_refused_naming_its_signal() {
    let id = Id::Standard(StandardId::new(0x0D1).unwrap());
    let bad = |data: [u8; 8]| match Message::decode(id, &data) {
        Err(DecodeError::BadValue { signal, raw }) => Some((signal, raw)),
        _ => None,
    };
    // Kind 4 does not exist.
    assert_eq!(bad([0x04, 0, 0xE8, 0x03, 1, 1, 0, 0]), Some(("Kind", 4)));
    // Amplitude 0.
    assert_eq!(bad([0x01, 0, 0, 0, 1, 1, 0, 0]), Some(("Amplitude", 0)));
    // A hold of 0 samples, a multisine from harmonic 0 (DC).
    assert_eq!(bad([0x01, 0, 0xE8, 0x03, 0, 0, 0, 0]), Some(("BandLow", 0)));
    assert_eq!(bad([0x03, 0, 0xE8, 0x03, 0, 5, 0, 0]), Some(("BandLow", 0)));
    // A band upside down, and a PRBS with two different holds.
    assert_eq!(
        bad([0x02, 0, 0xE8, 0x03, 5, 4, 0, 0]),
        Some(("BandHigh", 4))
    );
    assert_eq!(
        bad([0x01, 0, 0xE8, 0x03, 2, 3, 0, 0]),
        Some(("BandHigh", 3))
    );
    // Status states above the last one.
    let status = Id::Standard(StandardId::new(0x0E1).unwrap());
    assert_eq!(
        Message::decode(status, &[0x0A, 0, 0, 0, 0, 0, 0, 0]),
        Err(DecodeError::BadValue {
            signal: "State",
            raw: 10
        })
    );
    // The encoder refuses what the decoder would.
    let zero = Message::Excitation(ExcitationCommand::Start(ExcitationSpec {
        signal: ExcitationSignal::Prbs { hold: 1 },
        amplitude: 0.0,
        seed: 0,
        periods: 0,
    }));
    assert_eq!(
        zero.encode::<RawFrame>(node1()),
        Err(EncodeError::OutOfRange {
            signal: "Amplitude"
        })
    );
}

#[test]
fn iso_tp_frames_carry_their_bytes() {
    let bytes = IsoTpBytes {
        len: 8,
        data: [0x10, 20, 1, 2, 3, 4, 5, 6],
    };
    golden(Message::IsoTpData(bytes), 0x0B1, &bytes.data);
    golden(Message::IsoTpFlow(bytes), 0x0C1, &bytes.data);
}

#[test]
fn node_id_goes_in_the_low_nibble() {
    let node = NodeId::new(15).unwrap();
    let frame: RawFrame = Message::Mode(ModeCommand::Arm).encode(node).unwrap();
    assert_eq!(frame.id(), Id::Standard(StandardId::new(0x01F).unwrap()));
    assert_eq!(Message::decode_frame(&frame).unwrap().0, node);
    assert_eq!(NodeId::new(16), None);
    for kind in MessageKind::ALL {
        let id = kind.id(node);
        assert_eq!(split_id(id).unwrap(), (kind, node));
    }
}

#[test]
fn encoder_refuses_bad_values() {
    let sensor = |alpha: f32| {
        Message::Sensor(SensorState {
            alpha,
            ..Default::default()
        })
        .encode::<RawFrame>(node1())
    };
    assert_eq!(
        sensor(4.1),
        Err(EncodeError::OutOfRange { signal: "Alpha" })
    );
    assert_eq!(
        sensor(f32::INFINITY),
        Err(EncodeError::NonFinite { signal: "Alpha" })
    );
    // The "not available" raw value is not used for a number.
    assert_eq!(
        sensor(-4.096),
        Err(EncodeError::OutOfRange { signal: "Alpha" })
    );
    assert!(sensor(-4.0955).is_ok());
    let torque = |torque: f32| {
        Message::Actuator(ActuatorCommand {
            torque,
            ..Default::default()
        })
        .encode::<RawFrame>(node1())
    };
    assert_eq!(
        torque(f32::NAN),
        Err(EncodeError::NonFinite { signal: "Torque" })
    );
    assert!(
        torque(40.0).is_ok(),
        "an IEEE signal has no range of its own"
    );
}

#[test]
fn decoder_errors() {
    let id = |raw| StandardId::new(raw).unwrap();
    let decode = |raw: u16, data: &[u8]| Message::decode(Id::Standard(id(raw)), data);
    assert_eq!(
        decode(0x7F1, &[]),
        Err(DecodeError::UnknownId { id: 0x7F1 })
    );
    assert_eq!(
        decode(0x001, &[]),
        Err(DecodeError::UnknownId { id: 0x001 })
    );
    assert_eq!(
        decode(0x021, &[0; 7]),
        Err(DecodeError::WrongDlc {
            kind: MessageKind::SensorState,
            expected: 8,
            found: 7
        })
    );
    assert_eq!(
        decode(0x011, &[9, 0]),
        Err(DecodeError::BadValue {
            signal: "Command",
            raw: 9
        })
    );
    assert_eq!(
        decode(0x011, &[2, 7]),
        Err(DecodeError::BadValue {
            signal: "Controller",
            raw: 7
        })
    );
    assert_eq!(
        decode(0x0B1, &[]),
        Err(DecodeError::WrongDlc {
            kind: MessageKind::IsoTpData,
            expected: 8,
            found: 0
        })
    );
    let ext = Id::Extended(ExtendedId::new(0x021).unwrap());
    assert_eq!(Message::decode(ext, &[0; 8]), Err(DecodeError::ExtendedId));
    let remote = RawFrame::new_remote(id(0x021), 8).unwrap();
    assert_eq!(
        Message::decode_frame(&remote),
        Err(DecodeError::RemoteFrame)
    );
}

#[test]
fn specs_fit_their_frames() {
    for (spec, kind) in signal::MESSAGES.iter().zip(MessageKind::ALL) {
        assert_eq!(spec.kind, kind);
        let mut used = 0u64;
        for s in spec.signals {
            assert!(
                s.len >= 1 && u32::from(s.start) + u32::from(s.len) <= u32::from(spec.dlc) * 8,
                "{}.{}",
                spec.name,
                s.name
            );
            let mask = if s.len == 64 {
                u64::MAX
            } else {
                ((1u64 << s.len) - 1) << s.start
            };
            assert_eq!(used & mask, 0, "{}.{} overlaps", spec.name, s.name);
            used |= mask;
        }
    }
}

proptest! {
    #[test]
    fn decoder_never_panics(raw in 0u16..0x800, data in proptest::collection::vec(any::<u8>(), 0..9)) {
        let id = StandardId::new(raw).unwrap();
        if let Ok((node, message)) = Message::decode(Id::Standard(id), &data) {
            // Whatever decodes re-encodes to a frame with the same id.
            if let Ok(frame) = message.encode::<RawFrame>(node) {
                prop_assert_eq!(frame.id(), Id::Standard(id));
            }
        }
    }

    #[test]
    fn sensor_round_trips_on_the_grid(a in -8191i32..8192, b in -8191i32..8192, c in -8191i32..8192, d in -8191i32..8192, seq in any::<u8>()) {
        let state = SensorState {
            alpha: a as f32 * 0.0005,
            beta: b as f32 * 0.0005,
            alpha_rate: c as f32 * 0.01,
            beta_rate: d as f32 * 0.01,
            seq,
        };
        let frame: RawFrame = Message::Sensor(state).encode(node1()).unwrap();
        let (_, decoded) = Message::decode_frame(&frame).unwrap();
        let Message::Sensor(s) = decoded else { panic!("kind changed") };
        prop_assert!((s.alpha - state.alpha).abs() < 1e-6);
        prop_assert!((s.beta - state.beta).abs() < 1e-6);
        prop_assert!((s.alpha_rate - state.alpha_rate).abs() < 1e-4);
        prop_assert!((s.beta_rate - state.beta_rate).abs() < 1e-4);
        prop_assert_eq!(s.seq, seq);
    }
}

#[test]
fn a_non_finite_torque_frame_is_refused_as_the_encoder_would() {
    // The fuzzer's frame (fuzz/regressions/frame_decode): id 0x031, torque bits 0xffb70300,
    // a NaN, which the encoder refuses to write.
    let id = StandardId::new(0x031).unwrap();
    let data = [0x00, 0x03, 0xb7, 0xff, 0x3e, 0x00, 0x7e, 0x00];
    match Message::decode(Id::Standard(id), &data) {
        Err(DecodeError::BadValue { signal, raw }) => {
            assert_eq!(signal, "Torque");
            assert!(f32::from_bits(raw).is_nan());
        }
        other => panic!("a NaN torque decoded: {other:?}"),
    }
    for bits in [f32::INFINITY.to_bits(), f32::NEG_INFINITY.to_bits()] {
        let mut d = [0u8; 8];
        d[..4].copy_from_slice(&bits.to_le_bytes());
        assert!(Message::decode(Id::Standard(id), &d).is_err());
    }
}
