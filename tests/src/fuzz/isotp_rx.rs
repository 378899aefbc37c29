//! The ISO-TP receiver (`shared::can::isotp::Receiver`) fed arbitrary frames at arbitrary
//! times: nothing panics, it never holds more than its buffer, a complete event's length is
//! the message it offers, a first frame longer than the buffer is answered with an overflow
//! flow control; and a message cut from the input, sent by [`Sender`] over a clean link,
//! arrives exactly.

use neurocan_shared::can::isotp::{self, Config, Receiver, RxEvent, Sender, FRAME_LEN};

const N: usize = 300;

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    let Some((&split, rest)) = data.split_first() else {
        return;
    };
    // Part one: a clean round trip of up to N bytes.
    let (message, frames) = rest.split_at((usize::from(split) * 2).min(rest.len()).min(N));
    if !message.is_empty() {
        round_trip(message);
    }
    // Part two: frames of [dt, len, bytes...] at a moving clock.
    let mut rx = Receiver::<N>::new(Config {
        block_size: 4,
        st_min: 0,
        timeout_us: 10_000,
    });
    let mut now = 0u64;
    let mut chunks = frames;
    while let Some((&[dt, len], tail)) = chunks.split_first_chunk::<2>() {
        now += u64::from(dt) * 100;
        let len = usize::from(len % 9).min(tail.len());
        let (frame, next) = tail.split_at(len);
        chunks = next;
        let declared_too_long = matches!(
            isotp::parse(frame),
            Ok(isotp::Pdu::First { length, .. }) if length as usize > N
        );
        let out = rx.on_frame(frame, now);
        assert!(rx.received() <= N);
        if declared_too_long {
            assert!(matches!(out.event, RxEvent::Failed(_)));
            let flow = out.flow.expect("an overflow flow control");
            assert_eq!(flow[0] & 0x0F, 2, "flow status overflow");
        }
        if let RxEvent::Complete { len } = out.event {
            assert_eq!(rx.message().map(<[u8]>::len), Some(len));
        }
        if let Some(expected) = rx.expected() {
            assert!(expected <= N && rx.received() <= expected);
        }
        let _ = rx.poll(now);
    }
}

fn round_trip(message: &[u8]) {
    let config = Config {
        block_size: 3,
        st_min: 0,
        timeout_us: 1_000,
    };
    let mut rx = Receiver::<N>::new(config);
    let (mut tx, first) = Sender::new(message, config, 0).expect("a message of at most N bytes");
    let mut pending: Vec<[u8; FRAME_LEN]> = vec![first];
    let mut done = false;
    for _ in 0..4 * N {
        let Some(frame) = pending.pop() else {
            match tx.poll(0).expect("a clean link") {
                Some(f) => pending.push(f),
                None => break,
            }
            continue;
        };
        let out = rx.on_frame(&frame, 0);
        if let Some(flow) = out.flow {
            tx.on_frame(&flow, 0).expect("the receiver's flow control");
        }
        match out.event {
            RxEvent::Complete { .. } => {
                done = true;
                break;
            }
            RxEvent::Failed(e) => panic!("clean link failed: {e}"),
            RxEvent::Pending => {}
        }
    }
    assert!(done, "the message arrived");
    assert_eq!(rx.message(), Some(message));
}
