//! Golden lines both ways, every error, the line reader, and properties over any bytes.
use embedded_can::{ExtendedId, Frame, Id, StandardId};
use proptest::prelude::*;

use super::*;
use crate::can::RawFrame;

fn standard(id: u16, data: &[u8]) -> RawFrame {
    RawFrame::new(StandardId::new(id).unwrap(), data).unwrap()
}

fn extended(id: u32, data: &[u8]) -> RawFrame {
    RawFrame::new(ExtendedId::new(id).unwrap(), data).unwrap()
}

fn remote(id: Id, dlc: usize) -> RawFrame {
    RawFrame::new_remote(id, dlc).unwrap()
}

/// `line` (without `\r`) is `frame`: parse it, and encode the frame back to it.
fn golden(line: &[u8], frame: RawFrame) {
    assert_eq!(
        parse::<RawFrame>(line),
        Ok(Command::Transmit(frame)),
        "{line:?}"
    );
    let mut expected = line.to_vec();
    expected.push(CR);
    assert_eq!(
        encode_frame(&frame).unwrap().as_slice(),
        expected.as_slice()
    );
}

#[test]
fn frames_golden_both_ways() {
    golden(b"t1234DEADBEEF", standard(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]));
    golden(b"t0000", standard(0, &[]));
    golden(
        b"t7FF80102030405060708",
        standard(0x7FF, &[1, 2, 3, 4, 5, 6, 7, 8]),
    );
    golden(b"T12ABCDEF2AA55", extended(0x12AB_CDEF, &[0xAA, 0x55]));
    golden(b"T1FFFFFFF0", extended(0x1FFF_FFFF, &[]));
    golden(b"r1233", remote(StandardId::new(0x123).unwrap().into(), 3));
    golden(b"R000000018", remote(ExtendedId::new(1).unwrap().into(), 8));
    // A NeuroCAN sensor frame of node 1, as the kernel writes it.
    golden(
        b"t0218E803CE4F0618FC07",
        standard(0x021, &[0xE8, 0x03, 0xCE, 0x4F, 0x06, 0x18, 0xFC, 0x07]),
    );
}

#[test]
fn lower_case_hex_is_read() {
    assert_eq!(
        parse::<RawFrame>(b"t1ab2beef"),
        Ok(Command::Transmit(standard(0x1AB, &[0xBE, 0xEF])))
    );
    assert_eq!(
        parse::<RawFrame>(b"s03fe"),
        Ok(Command::BitTiming {
            btr0: 0x03,
            btr1: 0xFE
        })
    );
}

#[test]
fn commands_golden() {
    assert_eq!(parse::<RawFrame>(b"O"), Ok(Command::Open));
    assert_eq!(parse::<RawFrame>(b"C"), Ok(Command::Close));
    assert_eq!(parse::<RawFrame>(b"F"), Ok(Command::StatusFlags));
    assert_eq!(parse::<RawFrame>(b"V"), Ok(Command::Version));
    assert_eq!(parse::<RawFrame>(b"N"), Ok(Command::SerialNumber));
    for (code, rate) in Bitrate::ALL.into_iter().enumerate() {
        let line = [b'S', b'0' + code as u8];
        assert_eq!(parse::<RawFrame>(&line), Ok(Command::Bitrate(rate)));
        assert_eq!(usize::from(rate.code()), code);
    }
    assert_eq!(Bitrate::Kbit500.bits_per_second(), 500_000);
    assert_eq!(
        parse::<RawFrame>(b"s031C"),
        Ok(Command::BitTiming {
            btr0: 0x03,
            btr1: 0x1C
        })
    );
}

#[test]
fn every_error_names_what_is_wrong() {
    let cases: &[(&[u8], SlcanError)] = &[
        (b"X", SlcanError::UnknownCommand { command: b'X' }),
        (b"\x07", SlcanError::UnknownCommand { command: 0x07 }),
        (
            b"O1",
            SlcanError::BadLength {
                command: b'O',
                expected: 1,
                found: 2,
            },
        ),
        (
            b"S",
            SlcanError::BadLength {
                command: b'S',
                expected: 2,
                found: 1,
            },
        ),
        (b"S9", SlcanError::BadBitrate { found: b'9' }),
        (b"s03G0", SlcanError::NotHex { at: 3, found: b'G' }),
        (
            b"t12",
            SlcanError::BadLength {
                command: b't',
                expected: 5,
                found: 3,
            },
        ),
        (b"t1239", SlcanError::BadDlc { found: b'9' }),
        (
            b"t1232AA",
            SlcanError::BadLength {
                command: b't',
                expected: 9,
                found: 7,
            },
        ),
        (b"t1G30", SlcanError::NotHex { at: 2, found: b'G' }),
        (b"t1231ZZ", SlcanError::NotHex { at: 5, found: b'Z' }),
        (b"t8000", SlcanError::IdOutOfRange { id: 0x800 }),
        (b"T200000000", SlcanError::IdOutOfRange { id: 0x2000_0000 }),
        (
            b"r1232AABB",
            SlcanError::BadLength {
                command: b'r',
                expected: 5,
                found: 9,
            },
        ),
        (b"T12345678123456789012345678", SlcanError::LineTooLong),
    ];
    for (line, error) in cases {
        assert_eq!(parse::<RawFrame>(line), Err(*error), "{line:?}");
        // Every error prints as a sentence that names something.
        assert!(!error.to_string().is_empty());
    }
}

#[test]
fn replies_golden() {
    assert_eq!(Reply::Ok.encode().as_slice(), b"\r");
    assert_eq!(Reply::Refused.encode().as_slice(), b"\x07");
    assert_eq!(
        Reply::Transmitted { extended: false }.encode().as_slice(),
        b"z\r"
    );
    assert_eq!(
        Reply::Transmitted { extended: true }.encode().as_slice(),
        b"Z\r"
    );
    assert_eq!(Reply::StatusFlags(0x0A).encode().as_slice(), b"F0A\r");
    assert_eq!(
        Reply::Version {
            hardware: 0x10,
            software: 0x13
        }
        .encode()
        .as_slice(),
        b"V1013\r"
    );
    assert_eq!(Reply::SerialNumber(0xC0DE).encode().as_slice(), b"NC0DE\r");
}

#[test]
fn encoding_refuses_too_much_data() {
    #[derive(Debug)]
    struct Long;
    impl Frame for Long {
        fn new(_: impl Into<Id>, _: &[u8]) -> Option<Self> {
            None
        }
        fn new_remote(_: impl Into<Id>, _: usize) -> Option<Self> {
            None
        }
        fn is_extended(&self) -> bool {
            false
        }
        fn is_remote_frame(&self) -> bool {
            false
        }
        fn id(&self) -> Id {
            StandardId::ZERO.into()
        }
        fn dlc(&self) -> usize {
            9
        }
        fn data(&self) -> &[u8] {
            &[0; 9]
        }
    }
    assert_eq!(
        encode_frame(&Long).unwrap_err(),
        SlcanError::TooMuchData { len: 9 }
    );
}

/// Every line `reader` yields for `bytes`, as owned results.
fn lines(reader: &mut LineReader, bytes: &[u8]) -> Vec<Result<Vec<u8>, SlcanError>> {
    bytes
        .iter()
        .filter_map(|b| reader.push(*b).map(|r| r.map(<[u8]>::to_vec)))
        .collect()
}

#[test]
fn reader_splits_lines_and_ignores_newlines_and_empty_lines() {
    let mut reader = LineReader::new();
    let got = lines(&mut reader, b"\r\nO\r\n\r\rt1230\rt12");
    assert_eq!(got, vec![Ok(b"O".to_vec()), Ok(b"t1230".to_vec())]);
    assert_eq!(reader.pending(), 3);
    let got = lines(&mut reader, b"31AA\r");
    assert_eq!(got, vec![Ok(b"t1231AA".to_vec())]);
    assert_eq!(reader.pending(), 0);
}

#[test]
fn reader_reports_a_long_line_once_and_recovers() {
    let mut reader = LineReader::new();
    let mut bytes = vec![b'T'; MAX_LINE + 1];
    assert!(
        lines(&mut reader, &bytes).is_empty(),
        "no line before its end"
    );
    bytes.extend_from_slice(b"123\rO\r");
    let mut again = LineReader::new();
    let got = lines(&mut again, &bytes);
    assert_eq!(got, vec![Err(SlcanError::LineTooLong), Ok(b"O".to_vec())]);
    // Exactly MAX_LINE characters still fit.
    let longest = encode_frame(&extended(0x1234_5678, &[0xFF; 8])).unwrap();
    assert_eq!(longest.len(), MAX_ENCODED);
    let got = lines(&mut again, &longest);
    assert_eq!(got, vec![Ok(longest[..MAX_LINE].to_vec())]);
}

fn any_frame() -> impl Strategy<Value = RawFrame> {
    let id = prop_oneof![
        (0u16..=0x7FF).prop_map(|id| Id::from(StandardId::new(id).unwrap())),
        (0u32..=0x1FFF_FFFF).prop_map(|id| Id::from(ExtendedId::new(id).unwrap())),
    ];
    (
        id,
        any::<bool>(),
        proptest::collection::vec(any::<u8>(), 0..=8),
    )
        .prop_map(|(id, is_remote, data)| {
            if is_remote {
                remote(id, data.len())
            } else {
                RawFrame::new(id, &data).unwrap()
            }
        })
}

proptest! {
    #[test]
    fn encoded_frames_parse_back(frame in any_frame()) {
        let line = encode_frame(&frame).unwrap();
        prop_assert_eq!(line.last(), Some(&CR));
        let mut reader = LineReader::new();
        let got = lines(&mut reader, &line);
        prop_assert_eq!(got.len(), 1);
        let text = got[0].clone().unwrap();
        prop_assert_eq!(parse::<RawFrame>(&text), Ok(Command::Transmit(frame)));
        let lower = text.to_ascii_lowercase();
        let lower: Vec<u8> = text[..1].iter().chain(&lower[1..]).copied().collect();
        prop_assert_eq!(parse::<RawFrame>(&lower), Ok(Command::Transmit(frame)));
    }

    /// The property the serial fault scenario relies on: a frame line that lost one byte is
    /// refused, never read as another frame; losing its `\r` merges it with the next line,
    /// which is refused too.
    #[test]
    fn a_frame_line_missing_one_byte_is_refused(
        frame in any_frame(),
        next in any_frame(),
        at in any::<prop::sample::Index>(),
    ) {
        let line = encode_frame(&frame).unwrap();
        let mut damaged = line.to_vec();
        let at = at.index(damaged.len());
        damaged.remove(at);
        if at == damaged.len() {
            damaged.extend_from_slice(&encode_frame(&next).unwrap());
        }
        let mut reader = LineReader::new();
        let got = lines(&mut reader, &damaged);
        prop_assert_eq!(got.len(), 1);
        if let Ok(text) = &got[0] {
            prop_assert!(parse::<RawFrame>(text).is_err(), "{:?} parsed", text);
        }
    }

    #[test]
    fn any_bytes_never_panic_and_lines_stay_short(
        bytes in proptest::collection::vec(any::<u8>(), 0..400),
    ) {
        let mut reader = LineReader::new();
        for byte in bytes {
            if let Some(Ok(line)) = reader.push(byte) {
                prop_assert!(!line.is_empty() && line.len() <= MAX_LINE);
                prop_assert!(!line.contains(&CR) && !line.contains(&b'\n'));
                let _ = parse::<RawFrame>(line);
            }
        }
    }

    #[test]
    fn lines_of_frame_alphabet_never_panic(
        line in proptest::collection::vec(
            prop::sample::select(b"tTrRsSOCFVN0123456789ABCDEFabcdefG ".to_vec()),
            0..30,
        ),
    ) {
        if let Ok(Command::Transmit(frame)) = parse::<RawFrame>(&line) {
            // What parses is exactly what the encoder writes, up to the case of the digits.
            let encoded = encode_frame(&frame).unwrap();
            prop_assert_eq!(encoded[0], line[0]);
            prop_assert!(encoded[..encoded.len() - 1].eq_ignore_ascii_case(&line));
        }
    }
}
