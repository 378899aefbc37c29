//! ISO-TP (ISO 15765-2) for classic CAN: segmentation, reassembly and flow control.
//!
//! Written here rather than taken from a crate: the maintained no_std crates own the CAN
//! driver (they take the transmit and receive halves and send frames themselves), while the
//! firmware node multiplexes one controller between the control loop and the transfer and
//! must decide when a transfer frame may go out. So this module is sans-IO: [`Receiver`] and
//! [`Sender`] take frame bytes and a time in microseconds and hand back the bytes to send.
//!
//! Frames are always eight bytes, padded with [`PADDING`]. Normal addressing: the CAN
//! identifiers say who talks (see [`super::MessageKind::IsoTpData`]). Messages longer than
//! 4095 bytes use the 32-bit first-frame length of ISO 15765-2:2016.
//!
//! Contract: no method panics on any bytes or any time; a receiver whose message does not
//! fit its buffer of `N` bytes answers with an overflow flow control and an error, never
//! writes past the buffer, and a failed or restarted reception never leaves a partial
//! message readable as complete.

use core::fmt;

/// Bytes of every ISO-TP frame on classic CAN.
pub const FRAME_LEN: usize = 8;
/// The byte unused frame bytes are filled with.
pub const PADDING: u8 = 0xCC;
/// Largest payload of a single frame.
pub const SINGLE_MAX: usize = 7;
/// Payload bytes of a first frame with a 12-bit length.
pub const FIRST_PAYLOAD: usize = 6;
/// Payload bytes of a consecutive frame.
pub const CONSECUTIVE_PAYLOAD: usize = 7;
/// Largest length a 12-bit first frame can declare.
pub const SHORT_LENGTH_MAX: usize = 4095;
/// How many wait flow controls a sender accepts in a row before it gives up (N_WFTmax).
pub const MAX_WAITS: u8 = 8;

/// One ISO-TP frame's bytes.
pub type FrameBytes = [u8; FRAME_LEN];

/// Receiver and sender settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Config {
    /// Consecutive frames per block before the receiver sends another flow control
    /// (0: no more flow control after the first).
    pub block_size: u8,
    /// The receiver's minimum separation time, as the STmin byte of the flow control.
    pub st_min: u8,
    /// N_Cr / N_Bs: how long a receiver waits for the next consecutive frame and a sender
    /// for a flow control, in microseconds.
    pub timeout_us: u64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            block_size: 0,
            st_min: 0,
            timeout_us: 1_000_000,
        }
    }
}

/// Why an ISO-TP frame or message was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum IsoTpError {
    /// An empty frame.
    Empty,
    /// The protocol control byte is not a frame type ISO-TP defines.
    BadPci {
        /// The first byte of the frame.
        byte: u8,
    },
    /// A length field is impossible (zero single frame, single frame longer than its
    /// frame, first frame short enough for a single frame).
    BadLength {
        /// The declared length.
        declared: u32,
    },
    /// The message is longer than the receiver's buffer (or than a sender can declare).
    TooLong {
        /// The declared length.
        declared: u32,
        /// The largest length accepted.
        limit: u32,
    },
    /// A consecutive frame carried the wrong sequence number.
    Sequence {
        /// The number expected.
        expected: u8,
        /// The number received.
        found: u8,
    },
    /// The next frame did not arrive in time.
    Timeout,
    /// A frame type that is not valid in the current state (a consecutive frame with no
    /// reception in progress, a flow control to a receiver).
    Unexpected,
    /// The receiver answered with an overflow flow control.
    Overflow,
    /// A flow control frame with an undefined flow status.
    BadFlowStatus {
        /// The flow status nibble.
        status: u8,
    },
    /// The receiver asked to wait more than [`MAX_WAITS`] times in a row.
    TooManyWaits,
}

impl fmt::Display for IsoTpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Empty => write!(f, "empty ISO-TP frame"),
            Self::BadPci { byte } => write!(f, "bad ISO-TP control byte {byte:#04x}"),
            Self::BadLength { declared } => write!(f, "impossible ISO-TP length {declared}"),
            Self::TooLong { declared, limit } => {
                write!(
                    f,
                    "ISO-TP message of {declared} bytes exceeds the limit of {limit}"
                )
            }
            Self::Sequence { expected, found } => write!(
                f,
                "ISO-TP consecutive frame {found} received, {expected} expected"
            ),
            Self::Timeout => write!(f, "ISO-TP timeout"),
            Self::Unexpected => write!(f, "unexpected ISO-TP frame"),
            Self::Overflow => write!(f, "ISO-TP receiver reported overflow"),
            Self::BadFlowStatus { status } => write!(f, "bad ISO-TP flow status {status}"),
            Self::TooManyWaits => write!(f, "ISO-TP receiver kept asking to wait"),
        }
    }
}

impl core::error::Error for IsoTpError {}

/// Flow status of a flow control frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlowStatus {
    /// Continue to send.
    ContinueToSend = 0,
    /// Wait for another flow control.
    Wait = 1,
    /// The message does not fit: abort.
    Overflow = 2,
}

/// A parsed ISO-TP frame. Payload slices borrow from the frame bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pdu<'a> {
    /// A whole message in one frame.
    Single {
        /// The message.
        payload: &'a [u8],
    },
    /// The first frame of a segmented message.
    First {
        /// The whole message's length.
        length: u32,
        /// The first bytes of the message.
        payload: &'a [u8],
    },
    /// A consecutive frame.
    Consecutive {
        /// Sequence number (0..=15).
        sn: u8,
        /// Up to seven bytes.
        payload: &'a [u8],
    },
    /// A flow control frame.
    FlowControl {
        /// Continue, wait or overflow.
        status: FlowStatus,
        /// Block size.
        block_size: u8,
        /// STmin byte.
        st_min: u8,
    },
}

/// Parse one frame's bytes. Never panics.
pub fn parse(data: &[u8]) -> Result<Pdu<'_>, IsoTpError> {
    let (&pci, rest) = data.split_first().ok_or(IsoTpError::Empty)?;
    let low = pci & 0x0F;
    match pci >> 4 {
        0 => {
            let len = usize::from(low);
            if len == 0 || len > SINGLE_MAX || len > rest.len() {
                return Err(IsoTpError::BadLength {
                    declared: u32::from(low),
                });
            }
            Ok(Pdu::Single {
                payload: rest.get(..len).unwrap_or(&[]),
            })
        }
        1 => {
            let &second = rest.first().ok_or(IsoTpError::BadLength { declared: 0 })?;
            let short = (u32::from(low) << 8) | u32::from(second);
            let (length, payload) = if short == 0 {
                let raw = rest
                    .get(1..5)
                    .ok_or(IsoTpError::BadLength { declared: 0 })?;
                let length = u32::from_be_bytes([raw[0], raw[1], raw[2], raw[3]]);
                if length as usize <= SHORT_LENGTH_MAX {
                    return Err(IsoTpError::BadLength { declared: length });
                }
                (length, rest.get(5..).unwrap_or(&[]))
            } else {
                (short, rest.get(1..).unwrap_or(&[]))
            };
            if (length as usize) <= SINGLE_MAX {
                return Err(IsoTpError::BadLength { declared: length });
            }
            Ok(Pdu::First { length, payload })
        }
        2 => Ok(Pdu::Consecutive {
            sn: low,
            payload: rest,
        }),
        3 => {
            let status = match low {
                0 => FlowStatus::ContinueToSend,
                1 => FlowStatus::Wait,
                2 => FlowStatus::Overflow,
                status => return Err(IsoTpError::BadFlowStatus { status }),
            };
            Ok(Pdu::FlowControl {
                status,
                block_size: rest.first().copied().unwrap_or(0),
                st_min: rest.get(1).copied().unwrap_or(0),
            })
        }
        _ => Err(IsoTpError::BadPci { byte: pci }),
    }
}

/// A flow control frame.
pub fn flow_control(status: FlowStatus, block_size: u8, st_min: u8) -> FrameBytes {
    let mut frame = [PADDING; FRAME_LEN];
    frame[0] = 0x30 | status as u8;
    frame[1] = block_size;
    frame[2] = st_min;
    frame
}

/// The separation time an STmin byte asks for, in microseconds (reserved values count as
/// the largest, 127 ms, as ISO 15765-2 prescribes).
pub fn st_min_us(st_min: u8) -> u64 {
    match st_min {
        0x00..=0x7F => u64::from(st_min) * 1000,
        0xF1..=0xF9 => u64::from(st_min - 0xF0) * 100,
        _ => 127_000,
    }
}

/// Frames a message of `len` bytes takes from sender to receiver (no flow control counted).
pub fn data_frames(len: usize) -> usize {
    if len <= SINGLE_MAX {
        1
    } else {
        let first = if len > SHORT_LENGTH_MAX {
            2
        } else {
            FIRST_PAYLOAD
        };
        1 + len.saturating_sub(first).div_ceil(CONSECUTIVE_PAYLOAD)
    }
}

/// Flow control frames the receiver sends for a message of `len` bytes with `block_size`.
pub fn flow_frames(len: usize, block_size: u8) -> usize {
    let data = data_frames(len);
    if data == 1 {
        0
    } else if block_size == 0 {
        1
    } else {
        1 + (data - 2) / usize::from(block_size)
    }
}

/// What a frame did to a [`Receiver`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RxEvent {
    /// Nothing to report (a reception is in progress, or the frame was ignored).
    Pending,
    /// A whole message is in [`Receiver::message`].
    Complete {
        /// Its length.
        len: usize,
    },
    /// The reception failed; the receiver is idle again.
    Failed(IsoTpError),
}

/// The result of one frame: an event and maybe a flow control to send back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RxOutput {
    /// What happened.
    pub event: RxEvent,
    /// A flow control frame to send to the sender now.
    pub flow: Option<FrameBytes>,
}

impl RxOutput {
    fn event(event: RxEvent) -> Self {
        Self { event, flow: None }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RxState {
    Idle,
    Receiving {
        expected: usize,
        next_sn: u8,
        in_block: u8,
        deadline: u64,
    },
    Complete,
}

/// Reassembles one message at a time into a buffer of `N` bytes.
#[derive(Clone, Debug)]
pub struct Receiver<const N: usize> {
    config: Config,
    buf: [u8; N],
    len: usize,
    state: RxState,
}

impl<const N: usize> Receiver<N> {
    /// An idle receiver.
    pub const fn new(config: Config) -> Self {
        Self {
            config,
            buf: [0; N],
            len: 0,
            state: RxState::Idle,
        }
    }

    /// Forget any reception in progress.
    pub fn reset(&mut self) {
        self.state = RxState::Idle;
        self.len = 0;
    }

    /// Whether a segmented reception is in progress.
    pub fn is_receiving(&self) -> bool {
        matches!(self.state, RxState::Receiving { .. })
    }

    /// Bytes received so far (or the length of the complete message).
    pub fn received(&self) -> usize {
        self.len
    }

    /// The length the sender declared, while receiving.
    pub fn expected(&self) -> Option<usize> {
        match self.state {
            RxState::Receiving { expected, .. } => Some(expected),
            _ => None,
        }
    }

    /// The complete message, if the last event was [`RxEvent::Complete`].
    pub fn message(&self) -> Option<&[u8]> {
        match self.state {
            RxState::Complete => self.buf.get(..self.len),
            _ => None,
        }
    }

    fn append(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if let Some(slot) = self.buf.get_mut(self.len) {
                *slot = b;
                self.len += 1;
            }
        }
    }

    fn fail(&mut self, error: IsoTpError) -> RxOutput {
        self.reset();
        RxOutput::event(RxEvent::Failed(error))
    }

    /// Take one frame received at `now_us`.
    pub fn on_frame(&mut self, data: &[u8], now_us: u64) -> RxOutput {
        let pdu = match parse(data) {
            Ok(pdu) => pdu,
            Err(e) => return self.fail(e),
        };
        match pdu {
            Pdu::Single { payload } => {
                // A new message replaces any reception in progress (ISO 15765-2 9.8.3).
                self.reset();
                self.append(payload);
                self.state = RxState::Complete;
                RxOutput::event(RxEvent::Complete { len: self.len })
            }
            Pdu::First { length, payload } => {
                self.reset();
                if length as usize > N {
                    return RxOutput {
                        event: RxEvent::Failed(IsoTpError::TooLong {
                            declared: length,
                            limit: N.min(u32::MAX as usize) as u32,
                        }),
                        flow: Some(flow_control(FlowStatus::Overflow, 0, 0)),
                    };
                }
                let expected = length as usize;
                let take = payload.len().min(expected);
                self.append(payload.get(..take).unwrap_or(&[]));
                self.state = RxState::Receiving {
                    expected,
                    next_sn: 1,
                    in_block: 0,
                    deadline: now_us.saturating_add(self.config.timeout_us),
                };
                RxOutput {
                    event: RxEvent::Pending,
                    flow: Some(flow_control(
                        FlowStatus::ContinueToSend,
                        self.config.block_size,
                        self.config.st_min,
                    )),
                }
            }
            Pdu::Consecutive { sn, payload } => {
                let RxState::Receiving {
                    expected,
                    next_sn,
                    in_block,
                    ..
                } = self.state
                else {
                    // ISO 15765-2: a consecutive frame outside a reception is ignored.
                    return RxOutput::event(RxEvent::Pending);
                };
                if sn != next_sn {
                    return self.fail(IsoTpError::Sequence {
                        expected: next_sn,
                        found: sn,
                    });
                }
                let remaining = expected.saturating_sub(self.len);
                let take = payload.len().min(remaining).min(CONSECUTIVE_PAYLOAD);
                if take == 0 || (take < remaining && payload.len() < CONSECUTIVE_PAYLOAD) {
                    return self.fail(IsoTpError::BadLength {
                        declared: payload.len() as u32,
                    });
                }
                self.append(payload.get(..take).unwrap_or(&[]));
                if self.len >= expected {
                    self.state = RxState::Complete;
                    return RxOutput::event(RxEvent::Complete { len: self.len });
                }
                let in_block = in_block.saturating_add(1);
                let block_done = self.config.block_size != 0 && in_block >= self.config.block_size;
                self.state = RxState::Receiving {
                    expected,
                    next_sn: (next_sn + 1) & 0x0F,
                    in_block: if block_done { 0 } else { in_block },
                    deadline: now_us.saturating_add(self.config.timeout_us),
                };
                RxOutput {
                    event: RxEvent::Pending,
                    flow: block_done.then(|| {
                        flow_control(
                            FlowStatus::ContinueToSend,
                            self.config.block_size,
                            self.config.st_min,
                        )
                    }),
                }
            }
            Pdu::FlowControl { .. } => RxOutput::event(RxEvent::Pending),
        }
    }

    /// Check the consecutive-frame timeout at `now_us`.
    pub fn poll(&mut self, now_us: u64) -> Option<IsoTpError> {
        match self.state {
            RxState::Receiving { deadline, .. } if now_us > deadline => {
                self.reset();
                Some(IsoTpError::Timeout)
            }
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TxState {
    WaitFlow {
        deadline: u64,
    },
    Sending {
        block_left: Option<u8>,
        next_at: u64,
    },
    Done,
}

/// Segments one message and follows the receiver's flow control.
#[derive(Clone, Debug)]
pub struct Sender<'a> {
    data: &'a [u8],
    offset: usize,
    sn: u8,
    timeout_us: u64,
    separation_us: u64,
    waits: u8,
    state: TxState,
}

impl<'a> Sender<'a> {
    /// Start sending `data` at `now_us`: returns the sender and the first frame (a single
    /// frame for up to seven bytes, then the sender is already done).
    pub fn new(
        data: &'a [u8],
        config: Config,
        now_us: u64,
    ) -> Result<(Self, FrameBytes), IsoTpError> {
        let len = data.len();
        if len == 0 {
            return Err(IsoTpError::BadLength { declared: 0 });
        }
        if len > u32::MAX as usize {
            return Err(IsoTpError::TooLong {
                declared: u32::MAX,
                limit: u32::MAX,
            });
        }
        let mut frame = [PADDING; FRAME_LEN];
        let mut sender = Self {
            data,
            offset: 0,
            sn: 1,
            timeout_us: config.timeout_us,
            separation_us: 0,
            waits: 0,
            state: TxState::Done,
        };
        if len <= SINGLE_MAX {
            frame[0] = len as u8;
            for (dst, src) in frame[1..].iter_mut().zip(data) {
                *dst = *src;
            }
            sender.offset = len;
            return Ok((sender, frame));
        }
        let payload_at = if len <= SHORT_LENGTH_MAX {
            frame[0] = 0x10 | ((len >> 8) as u8 & 0x0F);
            frame[1] = len as u8;
            2
        } else {
            frame[0] = 0x10;
            frame[1] = 0;
            frame[2..6].copy_from_slice(&(len as u32).to_be_bytes());
            6
        };
        let take = FRAME_LEN - payload_at;
        for (dst, src) in frame[payload_at..].iter_mut().zip(data) {
            *dst = *src;
        }
        sender.offset = take;
        sender.state = TxState::WaitFlow {
            deadline: now_us.saturating_add(config.timeout_us),
        };
        Ok((sender, frame))
    }

    /// Whether every byte has been handed out.
    pub fn is_done(&self) -> bool {
        self.state == TxState::Done
    }

    /// Bytes handed out so far.
    pub fn sent(&self) -> usize {
        self.offset
    }

    /// The message length.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the message is empty (never: [`Sender::new`] refuses that).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Whether the sender waits for a flow control.
    pub fn awaiting_flow_control(&self) -> bool {
        matches!(self.state, TxState::WaitFlow { .. })
    }

    /// Take a frame from the receiver (flow control) at `now_us`.
    pub fn on_frame(&mut self, data: &[u8], now_us: u64) -> Result<(), IsoTpError> {
        let Pdu::FlowControl {
            status,
            block_size,
            st_min,
        } = parse(data)?
        else {
            return Err(IsoTpError::Unexpected);
        };
        if !self.awaiting_flow_control() {
            // A flow control nobody asked for is ignored (ISO 15765-2 9.8.3).
            return Ok(());
        }
        match status {
            FlowStatus::ContinueToSend => {
                self.waits = 0;
                self.separation_us = st_min_us(st_min);
                self.state = TxState::Sending {
                    block_left: (block_size != 0).then_some(block_size),
                    next_at: now_us,
                };
                Ok(())
            }
            FlowStatus::Wait => {
                self.waits = self.waits.saturating_add(1);
                if self.waits > MAX_WAITS {
                    self.state = TxState::Done;
                    return Err(IsoTpError::TooManyWaits);
                }
                self.state = TxState::WaitFlow {
                    deadline: now_us.saturating_add(self.timeout_us),
                };
                Ok(())
            }
            FlowStatus::Overflow => {
                self.state = TxState::Done;
                Err(IsoTpError::Overflow)
            }
        }
    }

    /// The next consecutive frame, if the flow control allows one at `now_us`; an error when
    /// the flow control did not come in time.
    pub fn poll(&mut self, now_us: u64) -> Result<Option<FrameBytes>, IsoTpError> {
        match self.state {
            TxState::Done => Ok(None),
            TxState::WaitFlow { deadline } => {
                if now_us > deadline {
                    self.state = TxState::Done;
                    Err(IsoTpError::Timeout)
                } else {
                    Ok(None)
                }
            }
            TxState::Sending {
                block_left,
                next_at,
            } => {
                if now_us < next_at {
                    return Ok(None);
                }
                let mut frame = [PADDING; FRAME_LEN];
                frame[0] = 0x20 | self.sn;
                let rest = self.data.get(self.offset..).unwrap_or(&[]);
                let take = rest.len().min(CONSECUTIVE_PAYLOAD);
                for (dst, src) in frame[1..].iter_mut().zip(rest.iter().take(take)) {
                    *dst = *src;
                }
                self.offset += take;
                self.sn = (self.sn + 1) & 0x0F;
                self.state = if self.offset >= self.data.len() {
                    TxState::Done
                } else {
                    match block_left {
                        Some(1) => TxState::WaitFlow {
                            deadline: now_us.saturating_add(self.timeout_us),
                        },
                        Some(n) => TxState::Sending {
                            block_left: Some(n - 1),
                            next_at: now_us.saturating_add(self.separation_us),
                        },
                        None => TxState::Sending {
                            block_left: None,
                            next_at: now_us.saturating_add(self.separation_us),
                        },
                    }
                };
                Ok(Some(frame))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const CONFIG: Config = Config {
        block_size: 0,
        st_min: 0,
        timeout_us: 1000,
    };

    fn message(len: usize) -> std::vec::Vec<u8> {
        (0..len).map(|i| (i * 7 + 3) as u8).collect()
    }

    /// Run a whole transfer; returns data frames, flow frames and the receiver's last event.
    fn transfer<const N: usize>(data: &[u8], rx: &mut Receiver<N>) -> (usize, usize, RxEvent) {
        let mut now = 0u64;
        let (mut tx, first) = Sender::new(data, CONFIG, now).unwrap();
        let mut data_frames = 1;
        let mut flows = 0;
        let mut out = rx.on_frame(&first, now);
        loop {
            if let Some(fc) = out.flow {
                flows += 1;
                if tx.on_frame(&fc, now).is_err() {
                    return (data_frames, flows, out.event);
                }
            }
            if let RxEvent::Complete { .. } | RxEvent::Failed(_) = out.event {
                return (data_frames, flows, out.event);
            }
            now += 1;
            match tx.poll(now).unwrap() {
                Some(frame) => {
                    data_frames += 1;
                    out = rx.on_frame(&frame, now);
                }
                None => out = RxOutput::event(RxEvent::Pending),
            }
        }
    }

    #[test]
    fn golden_frames() {
        let data = message(19);
        let (mut tx, first) = Sender::new(&data, CONFIG, 0).unwrap();
        assert_eq!(first, [0x10, 19, 3, 10, 17, 24, 31, 38]);
        assert_eq!(
            tx.poll(0).unwrap(),
            None,
            "no consecutive frame before flow control"
        );
        tx.on_frame(&[0x30, 0, 0, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC], 0)
            .unwrap();
        assert_eq!(
            tx.poll(0).unwrap(),
            Some([0x21, 45, 52, 59, 66, 73, 80, 87])
        );
        assert_eq!(
            tx.poll(0).unwrap(),
            Some([0x22, 94, 101, 108, 115, 122, 129, 0xCC])
        );
        assert!(tx.is_done());
        let (_, single) = Sender::new(&[1, 2, 3], CONFIG, 0).unwrap();
        assert_eq!(single, [0x03, 1, 2, 3, 0xCC, 0xCC, 0xCC, 0xCC]);
        assert_eq!(
            flow_control(FlowStatus::ContinueToSend, 8, 0xF5),
            [0x30, 8, 0xF5, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC]
        );
    }

    #[test]
    fn long_messages_use_the_32_bit_length() {
        let data = message(5000);
        let (_, first) = Sender::new(&data, CONFIG, 0).unwrap();
        assert_eq!(first[..6], [0x10, 0x00, 0x00, 0x00, 0x13, 0x88]);
        let mut rx = Receiver::<6000>::new(CONFIG);
        let (frames, flows, event) = transfer(&data, &mut rx);
        assert_eq!(event, RxEvent::Complete { len: 5000 });
        assert_eq!(rx.message(), Some(&data[..]));
        assert_eq!(frames, data_frames(5000));
        assert_eq!(flows, 1);
    }

    #[test]
    fn every_length_round_trips_and_frame_counts_match() {
        for len in (1..=300).chain([4094, 4095, 4096]) {
            let data = message(len);
            let mut rx = Receiver::<4096>::new(CONFIG);
            let (frames, flows, event) = transfer(&data, &mut rx);
            assert_eq!(event, RxEvent::Complete { len }, "length {len}");
            assert_eq!(rx.message(), Some(&data[..]), "length {len}");
            assert_eq!(frames, data_frames(len), "length {len}");
            assert_eq!(flows, flow_frames(len, 0), "length {len}");
        }
    }

    #[test]
    fn block_size_sends_a_flow_control_per_block() {
        let config = Config {
            block_size: 4,
            ..CONFIG
        };
        for len in [8, 13, 34, 35, 36, 100, 701] {
            let data = message(len);
            let mut rx = Receiver::<1024>::new(config);
            let (frames, flows, event) = transfer(&data, &mut rx);
            assert_eq!(event, RxEvent::Complete { len });
            assert_eq!(rx.message(), Some(&data[..]));
            assert_eq!(frames, data_frames(len));
            assert_eq!(flows, flow_frames(len, 4), "length {len}");
        }
    }

    #[test]
    fn sender_waits_between_blocks_and_honours_st_min() {
        let data = message(40);
        let (mut tx, _) = Sender::new(&data, CONFIG, 0).unwrap();
        tx.on_frame(&flow_control(FlowStatus::ContinueToSend, 2, 5), 100)
            .unwrap();
        assert!(tx.poll(100).unwrap().is_some());
        assert_eq!(tx.poll(5099).unwrap(), None, "STmin 5 ms not yet over");
        assert!(tx.poll(5100).unwrap().is_some());
        assert!(tx.awaiting_flow_control(), "block of two done");
        assert_eq!(tx.poll(5101).unwrap(), None);
        assert_eq!(tx.poll(6101), Err(IsoTpError::Timeout), "N_Bs expired");
    }

    #[test]
    fn sender_wait_and_overflow() {
        let data = message(40);
        let (mut tx, _) = Sender::new(&data, CONFIG, 0).unwrap();
        for i in 0..MAX_WAITS {
            tx.on_frame(&flow_control(FlowStatus::Wait, 0, 0), u64::from(i))
                .unwrap();
        }
        assert_eq!(
            tx.on_frame(&flow_control(FlowStatus::Wait, 0, 0), 99),
            Err(IsoTpError::TooManyWaits)
        );
        let (mut tx, _) = Sender::new(&data, CONFIG, 0).unwrap();
        assert_eq!(
            tx.on_frame(&flow_control(FlowStatus::Overflow, 0, 0), 0),
            Err(IsoTpError::Overflow)
        );
        assert!(tx.is_done());
        assert_eq!(tx.on_frame(&[0x21, 0], 0), Err(IsoTpError::Unexpected));
        assert_eq!(
            tx.on_frame(&[0x35, 0, 0], 0),
            Err(IsoTpError::BadFlowStatus { status: 5 })
        );
    }

    #[test]
    fn sequence_error_fails_and_nothing_is_complete() {
        let data = message(30);
        let mut rx = Receiver::<64>::new(CONFIG);
        let (mut tx, first) = Sender::new(&data, CONFIG, 0).unwrap();
        let out = rx.on_frame(&first, 0);
        tx.on_frame(&out.flow.unwrap(), 0).unwrap();
        let cf1 = tx.poll(0).unwrap().unwrap();
        let cf2 = tx.poll(0).unwrap().unwrap();
        rx.on_frame(&cf1, 0);
        // cf1 again (duplicate) is out of sequence.
        let out = rx.on_frame(&cf1, 0);
        assert_eq!(
            out.event,
            RxEvent::Failed(IsoTpError::Sequence {
                expected: 2,
                found: 1
            })
        );
        assert_eq!(rx.message(), None);
        assert!(!rx.is_receiving());
        // The rest of the old message is ignored, not taken as a new message.
        assert_eq!(rx.on_frame(&cf2, 0).event, RxEvent::Pending);
        assert_eq!(rx.message(), None);
    }

    #[test]
    fn sequence_numbers_wrap_after_fifteen() {
        let data = message(6 + 7 * 20);
        let mut rx = Receiver::<256>::new(CONFIG);
        let (_, _, event) = transfer(&data, &mut rx);
        assert_eq!(event, RxEvent::Complete { len: data.len() });
        let (mut tx, _) = Sender::new(&data, CONFIG, 0).unwrap();
        tx.on_frame(&flow_control(FlowStatus::ContinueToSend, 0, 0), 0)
            .unwrap();
        let sns: std::vec::Vec<u8> = (0..17)
            .map(|_| tx.poll(0).unwrap().unwrap()[0] & 0x0F)
            .collect();
        assert_eq!(sns[..3], [1, 2, 3]);
        assert_eq!(sns[14..17], [15, 0, 1]);
    }

    #[test]
    fn receiver_times_out() {
        let data = message(30);
        let mut rx = Receiver::<64>::new(CONFIG);
        let (_, first) = Sender::new(&data, CONFIG, 0).unwrap();
        rx.on_frame(&first, 10);
        assert_eq!(rx.poll(1010), None);
        assert_eq!(rx.poll(1011), Some(IsoTpError::Timeout));
        assert!(!rx.is_receiving());
        assert_eq!(rx.poll(5000), None);
    }

    #[test]
    fn over_length_gets_overflow_flow_control() {
        let data = message(100);
        let mut rx = Receiver::<64>::new(CONFIG);
        let (mut tx, first) = Sender::new(&data, CONFIG, 0).unwrap();
        let out = rx.on_frame(&first, 0);
        assert_eq!(
            out.event,
            RxEvent::Failed(IsoTpError::TooLong {
                declared: 100,
                limit: 64
            })
        );
        let fc = out.flow.unwrap();
        assert_eq!(fc[0], 0x32);
        assert_eq!(tx.on_frame(&fc, 0), Err(IsoTpError::Overflow));
    }

    #[test]
    fn new_first_frame_restarts_and_single_frame_replaces() {
        let mut rx = Receiver::<64>::new(CONFIG);
        let a = message(30);
        let (_, first) = Sender::new(&a, CONFIG, 0).unwrap();
        rx.on_frame(&first, 0);
        let out = rx.on_frame(&[0x02, 9, 8, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC], 0);
        assert_eq!(out.event, RxEvent::Complete { len: 2 });
        assert_eq!(rx.message(), Some(&[9u8, 8][..]));
    }

    #[test]
    fn malformed_frames_are_refused() {
        let mut rx = Receiver::<64>::new(CONFIG);
        for (bytes, error) in [
            (&[][..], IsoTpError::Empty),
            (&[0x00, 1][..], IsoTpError::BadLength { declared: 0 }),
            (
                &[0x08, 1, 2, 3, 4, 5, 6, 7][..],
                IsoTpError::BadLength { declared: 8 },
            ),
            (&[0x03, 1][..], IsoTpError::BadLength { declared: 3 }),
            (
                &[0x10, 0x05, 1, 2, 3, 4, 5, 6][..],
                IsoTpError::BadLength { declared: 5 },
            ),
            (
                &[0x10, 0, 0, 0, 0x0F, 0xFF, 1, 2][..],
                IsoTpError::BadLength { declared: 4095 },
            ),
            (&[0x40, 0][..], IsoTpError::BadPci { byte: 0x40 }),
        ] {
            assert_eq!(
                rx.on_frame(bytes, 0).event,
                RxEvent::Failed(error),
                "{bytes:02x?}"
            );
        }
        // A short consecutive frame that cannot finish the message.
        let data = message(30);
        let (_, first) = Sender::new(&data, CONFIG, 0).unwrap();
        rx.on_frame(&first, 0);
        assert_eq!(
            rx.on_frame(&[0x21, 1, 2], 0).event,
            RxEvent::Failed(IsoTpError::BadLength { declared: 2 })
        );
        // A flow control to a receiver is ignored.
        assert_eq!(rx.on_frame(&[0x30, 0, 0], 0).event, RxEvent::Pending);
        assert_eq!(
            Sender::new(&[], CONFIG, 0).err(),
            Some(IsoTpError::BadLength { declared: 0 })
        );
    }

    #[test]
    fn st_min_values() {
        assert_eq!(st_min_us(0), 0);
        assert_eq!(st_min_us(0x7F), 127_000);
        assert_eq!(st_min_us(0xF1), 100);
        assert_eq!(st_min_us(0xF9), 900);
        assert_eq!(st_min_us(0x80), 127_000);
        assert_eq!(st_min_us(0xFA), 127_000);
    }

    proptest! {
        #[test]
        fn receiver_never_panics(frames in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..9), 0..40)) {
            let mut rx = Receiver::<32>::new(CONFIG);
            for (i, f) in frames.iter().enumerate() {
                let out = rx.on_frame(f, i as u64);
                if let RxEvent::Complete { len } = out.event {
                    prop_assert!(len <= 32);
                    prop_assert_eq!(rx.message().map(<[u8]>::len), Some(len));
                }
                rx.poll(i as u64 * 300);
            }
        }

        #[test]
        fn any_message_round_trips(len in 1usize..600, block_size in 0u8..6) {
            let data = message(len);
            let config = Config { block_size, ..CONFIG };
            let mut rx = Receiver::<600>::new(config);
            let (frames, flows, event) = transfer(&data, &mut rx);
            prop_assert_eq!(event, RxEvent::Complete { len });
            prop_assert_eq!(rx.message(), Some(&data[..]));
            prop_assert_eq!(frames, data_frames(len));
            prop_assert_eq!(flows, flow_frames(len, block_size));
        }
    }
}
