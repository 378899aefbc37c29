//! Any bytes through the SLCAN line reader and parser (`shared::can::slcan`): nothing
//! panics, no line is longer than `MAX_LINE`, and every frame that parses is exactly what
//! the encoder writes for it (up to the case of its hex digits).

use neurocan_shared::can::slcan::{self, Command, LineReader};
use neurocan_shared::can::RawFrame;

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    let mut reader = LineReader::new();
    for &byte in data {
        if let Some(Ok(line)) = reader.push(byte) {
            assert!(!line.is_empty() && line.len() <= slcan::MAX_LINE);
            if let Ok(Command::Transmit(frame)) = slcan::parse::<RawFrame>(line) {
                let encoded = slcan::encode_frame(&frame).expect("a parsed frame encodes");
                assert_eq!(encoded.first(), line.first());
                assert!(encoded[..encoded.len() - 1].eq_ignore_ascii_case(line));
            }
        }
    }
}
