//! The DBC file, the Rust signal tables and the codecs agree signal by signal.
use embedded_can::Frame;
use neurocan_host::can::dbc::{default_path, Database};
use neurocan_shared::can::*;

fn database() -> Database {
    Database::load(default_path()).expect("shared/neurocan.dbc parses")
}

#[test]
fn dbc_layout_matches_the_signal_tables() {
    let problems = database().compare_with_protocol();
    assert!(
        problems.is_empty(),
        "DBC and Rust differ:\n{}",
        problems.join("\n")
    );
}

#[test]
fn a_changed_dbc_is_caught() {
    let text = std::fs::read_to_string(default_path()).unwrap();
    let changed = text.replace(
        "SG_ Torque : 0|32@1- (1,0)",
        "SG_ Torque : 0|32@1- (0.01,0)",
    );
    assert_ne!(changed, text);
    let problems = Database::parse(&changed, "changed")
        .unwrap()
        .compare_with_protocol();
    assert_eq!(problems.len(), 1, "{problems:?}");
    assert!(
        problems[0].contains("ActuatorCommand.Torque"),
        "{problems:?}"
    );
}

/// Encode with Rust, decode every signal with the DBC's own parameters.
fn check(message: Message, expected: &[(&str, f64)]) {
    let db = database();
    let node = NodeId::new(3).unwrap();
    let frame: RawFrame = message.encode(node).unwrap();
    let embedded_can::Id::Standard(id) = frame.id() else {
        panic!("extended id")
    };
    let m = db.message_for(id.as_raw()).expect("message in the DBC");
    assert_eq!(m.dlc as usize, frame.data().len(), "{}", m.name);
    assert_eq!(
        m.signals.len(),
        expected.len(),
        "{}: every signal checked",
        m.name
    );
    for (name, value) in expected {
        let s = m
            .signal(name)
            .unwrap_or_else(|| panic!("{}.{name} in the DBC", m.name));
        let got = s.physical(frame.data());
        assert!(
            (got - value).abs() <= if s.ieee { 0.0 } else { s.factor * 0.5 + 1e-9 },
            "{}.{name}: DBC reads {got}, Rust wrote {value}",
            m.name
        );
    }
}

#[test]
fn every_signal_decodes_the_same_through_the_dbc() {
    check(
        Message::Sensor(SensorState {
            alpha: -3.21,
            beta: 0.1234,
            alpha_rate: 12.5,
            beta_rate: -40.0,
            seq: 200,
        }),
        &[
            ("Alpha", -3.21),
            ("Beta", 0.1234),
            ("AlphaRate", 12.5),
            ("BetaRate", -40.0),
            ("Seq", 200.0),
        ],
    );
    check(
        Message::Actuator(ActuatorCommand {
            torque: 4.321,
            seq: 9,
            flags: ActuatorFlags {
                saturated: false,
                envelope_violation: true,
                fallback: true,
                non_finite_input: false,
                watchdog: true,
                fault: false,
                excited: true,
            },
            controller: ControllerId::Lqr,
            mode: NodeMode::Fault,
        }),
        &[
            ("Torque", f64::from(4.321f32)),
            ("Seq", 9.0),
            ("Saturated", 0.0),
            ("EnvelopeViolation", 1.0),
            ("Fallback", 1.0),
            ("NonFiniteInput", 0.0),
            ("WatchdogTripped", 1.0),
            ("Fault", 0.0),
            ("Excited", 1.0),
            ("Controller", 2.0),
            ("Mode", 4.0),
        ],
    );
    check(
        Message::Excitation(ExcitationCommand::Start(ExcitationSpec {
            signal: ExcitationSignal::Multisine {
                lowest: 2,
                highest: 40,
            },
            amplitude: 1.25,
            seed: 4000,
            periods: 6000,
        })),
        &[
            ("Kind", 3.0),
            ("Seed", 4000.0),
            ("Amplitude", 1.25),
            ("BandLow", 2.0),
            ("BandHigh", 40.0),
            ("Periods", 6000.0),
        ],
    );
    check(
        Message::ExcitationStatus(ExcitationStatus {
            state: ExcitationState::Guard,
            kind: Some(ExcitationKind::Prbs),
            seed: 17,
            samples: 123_456,
        }),
        &[
            ("State", 6.0),
            ("Kind", 1.0),
            ("Seed", 17.0),
            ("Samples", 123_456.0),
        ],
    );
    check(
        Message::Mode(ModeCommand::Run(ControllerId::Nctc)),
        &[("Command", 2.0), ("Controller", 1.0)],
    );
    check(
        Message::Reference(ReferenceSetpoint {
            beta: -0.4,
            beta_rate: 1.25,
            beta_accel: -20.0,
        }),
        &[
            ("BetaRef", -0.4),
            ("BetaRateRef", 1.25),
            ("BetaAccelRef", -20.0),
        ],
    );
    check(
        Message::TransferControl(TransferControl::Begin {
            role: ModelRole::InverseDynamics,
            length: 733,
            file_crc: 0x89AB_CDEF,
        }),
        &[
            ("Op", 1.0),
            ("Role", 0.0),
            ("Length", 733.0),
            ("FileCrc", f64::from(0x89AB_CDEFu32)),
        ],
    );
    check(
        Message::TransferStatus(TransferStatus {
            op: TransferOp::Data,
            role: 1,
            result: TransferResult::WrongShape,
            detail: 5,
            received: 733,
            staged_roles: 2,
            active_roles: 1,
        }),
        &[
            ("Op", 4.0),
            ("Role", 1.0),
            ("Result", 11.0),
            ("Detail", 5.0),
            ("Received", 733.0),
            ("StagedRoles", 2.0),
            ("ActiveRoles", 1.0),
        ],
    );
    check(
        Message::Status(Status {
            mode: NodeMode::Stopped,
            controller: ControllerId::Pd,
            faults: FaultFlags(0x41),
            overruns: 7,
            envelope_violations: 65535,
            watchdog_trips: 3,
            seq: 250,
        }),
        &[
            ("Mode", 3.0),
            ("Controller", 0.0),
            ("Faults", 65.0),
            ("Overruns", 7.0),
            ("EnvelopeViolations", 65535.0),
            ("WatchdogTrips", 3.0),
            ("Seq", 250.0),
        ],
    );
    check(
        Message::Counters(Counters {
            unknown_ids: 1,
            bad_frames: 2,
            non_finite_inputs: 3,
            bus_errors: 40000,
        }),
        &[
            ("UnknownIds", 1.0),
            ("BadFrames", 2.0),
            ("NonFiniteInputs", 3.0),
            ("BusErrors", 40000.0),
        ],
    );
    check(
        Message::ModelInfo(ModelInfo {
            role: ModelRole::Controller,
            active_crc: Some(0xFFFF_0001),
            staged: true,
            active_slot: 1,
            law: Some(ControllerId::NctcIntegral),
        }),
        &[
            ("Role", 2.0),
            ("ActivePresent", 1.0),
            ("StagedPresent", 1.0),
            ("ActiveCrc", f64::from(0xFFFF_0001u32)),
            ("ActiveSlot", 1.0),
            ("LawPresent", 1.0),
            ("Law", 3.0),
        ],
    );
    check(
        Message::Heartbeat(Heartbeat {
            counter: 77,
            mode: NodeMode::Armed,
            uptime_s: 3600,
        }),
        &[("Counter", 77.0), ("Mode", 1.0), ("UptimeS", 3600.0)],
    );
    let bytes = IsoTpBytes {
        len: 8,
        data: [0x21, 1, 2, 3, 4, 5, 6, 7],
    };
    let payload = u64::from_le_bytes([1, 2, 3, 4, 5, 6, 7, 0]) as f64;
    check(
        Message::IsoTpData(bytes),
        &[("PciInfo", 1.0), ("PciType", 2.0), ("Payload", payload)],
    );
    check(
        Message::IsoTpFlow(bytes),
        &[("PciInfo", 1.0), ("PciType", 2.0), ("Payload", payload)],
    );
}

#[test]
fn the_dbc_built_into_neurocan_is_the_tree_s_file() {
    let file = std::fs::read_to_string(default_path()).unwrap();
    assert_eq!(neurocan_host::can::dbc::EMBEDDED, file);
    let embedded = neurocan_host::can::dbc::embedded().unwrap();
    assert_eq!(embedded.messages.len(), database().messages.len());
    assert!(!embedded.messages.is_empty());
}
