//! The node's CAN driver over a serial line: the adapter side of SLCAN
//! ([`neurocan_shared::can::slcan`]), so a board without a CAN controller (or with a UART to
//! spare) becomes a node on a Linux host's CAN bus through `slcand`.
//!
//! [`SlcanAdapter`] wraps any `embedded-hal-nb` serial port and implements
//! `embedded_can::nb::Can`, which is all [`crate::node::Node`] asks of a driver: the node's
//! code does not change.
//!
//! # Rules a caller relies on
//!
//! - **Nothing blocks.** [`receive`](embedded_can::nb::Can::receive) reads what the port has,
//!   at most [`RX_BUDGET`] bytes per call, answers every command line on the way and returns
//!   the first frame line as a frame; it returns `WouldBlock` when no frame is complete.
//!   Everything the adapter sends (frames, answers) goes into a queue of `TX` bytes that
//!   every call drains as far as the port accepts.
//! - **The channel.** `O` opens it, `C` closes it (`C` on a closed channel is answered `\r`
//!   too: `slcand` and the kernel send it before every set-up). While closed, frames from the
//!   host are refused and the node's frames are not sent (`transmit` says `WouldBlock`, as a
//!   controller whose mailboxes stay full does; the node flags `TX_FAILED`). `O`, `S` and `s`
//!   on an open channel are refused: the bit rate changes only while closed.
//! - **Answers.** `\r` for a command done, `z\r`/`Z\r` for a frame taken, `Fxx\r`, `Vhhss\r`,
//!   `Nxxxx\r` for the queries, BEL for every refused line. An answer that does not fit the
//!   queue is dropped and counted ([`LinkStats::answers_dropped`]).
//! - **Errors.** A malformed line, a refused command and a serial error each make one
//!   `receive` return an [`AdapterError`] naming it (the node counts it as a bus error; none
//!   of them is a bus state), and the line is answered with BEL. The next call goes on with
//!   the next byte: one bad line never costs more than that line.
use core::fmt;

use embedded_can::{nb::Can, Frame};
use embedded_hal_nb::serial::{self, ErrorKind};
use heapless::Deque;
use neurocan_shared::can::slcan::{self, Bitrate, Command, LineReader, Reply, SlcanError};
use neurocan_shared::can::RawFrame;

use crate::node::{BusState, CanFault};

/// Bytes `receive` reads per call at most, so a flood of command lines cannot keep the
/// node's timers from running.
pub const RX_BUDGET: usize = 4 * slcan::MAX_ENCODED;
/// Default size of the transmit queue: a telemetry burst (six frames) and the answers to a
/// full poll of frames fit.
pub const TX_QUEUE: usize = 512;
/// The version the adapter reports to `V` (hardware, software; two hex digits each).
pub const VERSION: (u8, u8) = (0x10, 0x10);

/// The status flag (LAWICEL `F`) set when the transmit queue refused a frame.
pub const FLAG_TX_FULL: u8 = 1 << 1;
/// The status flag set after a serial overrun.
pub const FLAG_OVERRUN: u8 = 1 << 3;
/// The status flag set after a line was refused.
pub const FLAG_BUS_ERROR: u8 = 1 << 7;

/// Why `receive` had no frame but an error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum AdapterError {
    /// A line from the host is not valid SLCAN.
    Line(SlcanError),
    /// A frame from the host while the channel is closed.
    ChannelClosed {
        /// The line's command character.
        command: u8,
    },
    /// `O`, `S` or `s` while the channel is open.
    ChannelOpen {
        /// The command character.
        command: u8,
    },
    /// The serial port reported an error.
    Serial(ErrorKind),
}

impl fmt::Display for AdapterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Line(e) => write!(f, "SLCAN line refused: {e}"),
            Self::ChannelClosed { command } => write!(
                f,
                "SLCAN {:?} refused: the channel is closed",
                char::from(*command)
            ),
            Self::ChannelOpen { command } => write!(
                f,
                "SLCAN {:?} refused: the channel is open",
                char::from(*command)
            ),
            Self::Serial(kind) => write!(f, "serial port: {kind}"),
        }
    }
}

impl core::error::Error for AdapterError {}

impl embedded_can::Error for AdapterError {
    fn kind(&self) -> embedded_can::ErrorKind {
        match self {
            Self::Serial(ErrorKind::Overrun) => embedded_can::ErrorKind::Overrun,
            Self::Line(_) => embedded_can::ErrorKind::Form,
            _ => embedded_can::ErrorKind::Other,
        }
    }
}

impl CanFault for AdapterError {
    /// A serial line has no bus state: every adapter error is a counted bus error only.
    fn bus_state(&self) -> Option<BusState> {
        None
    }
}

/// What went over the serial line, for figures and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Bytes read from the port.
    pub bytes_in: u32,
    /// Bytes written to the port.
    pub bytes_out: u32,
    /// Frames from the host handed to the node.
    pub frames_in: u32,
    /// Frames of the node queued for the host.
    pub frames_out: u32,
    /// Lines answered with BEL.
    pub lines_refused: u32,
    /// Answers dropped because the transmit queue was full.
    pub answers_dropped: u32,
    /// Errors the serial port reported.
    pub serial_errors: u32,
}

/// An SLCAN adapter on serial port `S` with a transmit queue of `TX` bytes.
pub struct SlcanAdapter<S, const TX: usize = TX_QUEUE> {
    serial: S,
    reader: LineReader,
    tx: Deque<u8, TX>,
    open: bool,
    bitrate: Option<Bitrate>,
    bit_timing: Option<(u8, u8)>,
    serial_number: u16,
    flags: u8,
    stats: LinkStats,
}

impl<S, const TX: usize> SlcanAdapter<S, TX>
where
    S: serial::Read<u8> + serial::Write<u8>,
{
    /// A closed adapter on `serial` that reports `serial_number` to `N`.
    pub fn new(serial: S, serial_number: u16) -> Self {
        Self {
            serial,
            reader: LineReader::new(),
            tx: Deque::new(),
            open: false,
            bitrate: None,
            bit_timing: None,
            serial_number,
            flags: 0,
            stats: LinkStats::default(),
        }
    }

    /// Whether the host opened the channel.
    pub fn is_open(&self) -> bool {
        self.open
    }

    /// The bit rate the host set with `S`, if any.
    pub fn bitrate(&self) -> Option<Bitrate> {
        self.bitrate
    }

    /// The bit timing registers the host set with `s`, if any.
    pub fn bit_timing(&self) -> Option<(u8, u8)> {
        self.bit_timing
    }

    /// The traffic so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Bytes queued and not yet accepted by the port.
    pub fn pending_tx(&self) -> usize {
        self.tx.len()
    }

    /// The serial port (e.g. to inspect a test port).
    pub fn serial_mut(&mut self) -> &mut S {
        &mut self.serial
    }

    /// Write queued bytes while the port takes them.
    pub fn drain(&mut self) {
        while let Some(&byte) = self.tx.front() {
            match self.serial.write(byte) {
                Ok(()) => {
                    self.tx.pop_front();
                    self.stats.bytes_out = self.stats.bytes_out.wrapping_add(1);
                }
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(_)) => {
                    self.stats.serial_errors = self.stats.serial_errors.wrapping_add(1);
                    break;
                }
            }
        }
    }

    /// Queue `bytes` whole, or not at all.
    fn enqueue(&mut self, bytes: &[u8]) -> bool {
        if TX - self.tx.len() < bytes.len() {
            return false;
        }
        for byte in bytes {
            // Room was checked above.
            let _ = self.tx.push_back(*byte);
        }
        true
    }

    fn answer(&mut self, reply: Reply) {
        if !self.enqueue(&reply.encode()) {
            self.stats.answers_dropped = self.stats.answers_dropped.wrapping_add(1);
        }
    }

    fn refuse(&mut self, error: AdapterError) -> AdapterError {
        self.answer(Reply::Refused);
        self.flags |= FLAG_BUS_ERROR;
        self.stats.lines_refused = self.stats.lines_refused.wrapping_add(1);
        error
    }

    /// Act on one parsed line: `Some` ends the `receive` call with that result.
    fn on_command(&mut self, command: Command<RawFrame>) -> Option<Result<RawFrame, AdapterError>> {
        let refuse_open = |adapter: &mut Self, command: u8| {
            Some(Err(adapter.refuse(AdapterError::ChannelOpen { command })))
        };
        match command {
            Command::Transmit(frame) => {
                if !self.open {
                    let command = if frame.is_extended() { b'T' } else { b't' };
                    return Some(Err(self.refuse(AdapterError::ChannelClosed { command })));
                }
                self.answer(Reply::Transmitted {
                    extended: frame.is_extended(),
                });
                self.stats.frames_in = self.stats.frames_in.wrapping_add(1);
                return Some(Ok(frame));
            }
            Command::Open if self.open => return refuse_open(self, b'O'),
            Command::Open => {
                self.open = true;
                self.answer(Reply::Ok);
            }
            Command::Close => {
                self.open = false;
                self.answer(Reply::Ok);
            }
            Command::Bitrate(_) if self.open => return refuse_open(self, b'S'),
            Command::Bitrate(rate) => {
                self.bitrate = Some(rate);
                self.answer(Reply::Ok);
            }
            Command::BitTiming { .. } if self.open => return refuse_open(self, b's'),
            Command::BitTiming { btr0, btr1 } => {
                self.bit_timing = Some((btr0, btr1));
                self.answer(Reply::Ok);
            }
            Command::StatusFlags => {
                let flags = core::mem::take(&mut self.flags);
                self.answer(Reply::StatusFlags(flags));
            }
            Command::Version => self.answer(Reply::Version {
                hardware: VERSION.0,
                software: VERSION.1,
            }),
            Command::SerialNumber => self.answer(Reply::SerialNumber(self.serial_number)),
        }
        None
    }
}

impl<S, const TX: usize> Can for SlcanAdapter<S, TX>
where
    S: serial::Read<u8> + serial::Write<u8>,
{
    type Frame = RawFrame;
    type Error = AdapterError;

    fn transmit(&mut self, frame: &RawFrame) -> nb::Result<Option<RawFrame>, AdapterError> {
        self.drain();
        if !self.open {
            return Err(nb::Error::WouldBlock);
        }
        let line =
            slcan::encode_frame(frame).map_err(|e| nb::Error::Other(AdapterError::Line(e)))?;
        if !self.enqueue(&line) {
            self.flags |= FLAG_TX_FULL;
            return Err(nb::Error::WouldBlock);
        }
        self.stats.frames_out = self.stats.frames_out.wrapping_add(1);
        self.drain();
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<RawFrame, AdapterError> {
        self.drain();
        for _ in 0..RX_BUDGET {
            let byte = match self.serial.read() {
                Ok(byte) => byte,
                Err(nb::Error::WouldBlock) => return Err(nb::Error::WouldBlock),
                Err(nb::Error::Other(e)) => {
                    let kind = serial::Error::kind(&e);
                    self.stats.serial_errors = self.stats.serial_errors.wrapping_add(1);
                    if kind == ErrorKind::Overrun {
                        self.flags |= FLAG_OVERRUN;
                    }
                    return Err(nb::Error::Other(AdapterError::Serial(kind)));
                }
            };
            self.stats.bytes_in = self.stats.bytes_in.wrapping_add(1);
            let parsed = match self.reader.push(byte) {
                None => continue,
                Some(Err(e)) => Err(e),
                Some(Ok(line)) => slcan::parse::<RawFrame>(line),
            };
            let outcome = match parsed {
                Ok(command) => self.on_command(command),
                Err(e) => Some(Err(self.refuse(AdapterError::Line(e)))),
            };
            self.drain();
            match outcome {
                None => {}
                Some(Ok(frame)) => return Ok(frame),
                Some(Err(e)) => return Err(nb::Error::Other(e)),
            }
        }
        Err(nb::Error::WouldBlock)
    }
}

#[cfg(test)]
mod tests;
