//! Any identifier and data bytes through the CAN message decoder (`shared::can`): nothing
//! panics, and a message that decodes encodes to a frame that decodes to a message that
//! encodes to the same frame (encode ∘ decode is idempotent: what the node and the host
//! write from what they read is stable).

use embedded_can::{Frame, Id, StandardId};
use neurocan_shared::can::{Message, RawFrame};

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    let Some((head, payload)) = data.split_first_chunk::<2>() else {
        return;
    };
    let raw = u16::from_le_bytes(*head);
    let id = if raw & 0x8000 != 0 {
        match embedded_can::ExtendedId::new(u32::from(raw) << 3) {
            Some(id) => Id::Extended(id),
            None => return,
        }
    } else {
        match StandardId::new(raw & 0x7FF) {
            Some(id) => Id::Standard(id),
            None => return,
        }
    };
    let payload = &payload[..payload.len().min(8)];
    let Ok((node, message)) = Message::decode(id, payload) else {
        return;
    };
    let first: RawFrame = message.encode(node).expect("a decoded message encodes");
    let (node2, message2) = Message::decode_frame(&first).expect("an encoded message decodes");
    assert_eq!(node2, node);
    let second: RawFrame = message2.encode(node2).expect("a decoded message encodes");
    assert_eq!(first.id(), second.id());
    assert_eq!(first.data(), second.data(), "encode∘decode not idempotent");
}
