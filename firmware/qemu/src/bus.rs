//! An in-memory CAN driver, an in-memory serial port and a settable clock, so the firmware
//! node runs under QEMU (whose Cortex-M boards have no CAN controller) and its cost per frame
//! can be counted, on a CAN driver and on the SLCAN adapter.
//!
//! [`MemorySerial`] hands out the bytes put in [`MemorySerial::feed`] and counts the lines
//! written to it (ended by `\r` or BEL) without keeping them.
//!
//! [`LoopbackCan`] hands out the one frame put in [`LoopbackCan::pending`] and keeps the
//! frames the node sent since the last [`LoopbackCan::take_sent`]; it never fails, so the node's error paths are not exercised here
//! (the host's bus tests do that).

use embedded_can::{Frame, Id};
use embedded_hal_nb::serial::{ErrorKind, ErrorType, Read, Write};
use neurocan_firmware::node::{BusState, CanFault, Clock};

/// A classic CAN data frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanFrame {
    id: Id,
    len: u8,
    data: [u8; 8],
}

impl Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        let len = u8::try_from(data.len()).ok().filter(|len| *len <= 8)?;
        let mut bytes = [0; 8];
        for (dst, src) in bytes.iter_mut().zip(data) {
            *dst = *src;
        }
        Some(Self {
            id: id.into(),
            len,
            data: bytes,
        })
    }

    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

/// The loopback driver never fails; this is its (uninhabited in practice) error.
#[derive(Debug)]
pub enum NoError {}

impl embedded_can::Error for NoError {
    fn kind(&self) -> embedded_can::ErrorKind {
        match *self {}
    }
}

impl CanFault for NoError {
    fn bus_state(&self) -> Option<BusState> {
        match *self {}
    }
}

/// Frames kept between two [`LoopbackCan::take_sent`] calls; more are counted, not kept.
pub const SENT_KEPT: usize = 16;

/// One pending received frame, the frames transmitted since the last look, a count.
#[derive(Debug, Default)]
pub struct LoopbackCan {
    /// Handed to the next `receive`.
    pub pending: Option<CanFrame>,
    sent: heapless::Vec<CanFrame, SENT_KEPT>,
    /// Frames transmitted so far.
    pub transmitted: u32,
}

impl LoopbackCan {
    /// The frames transmitted since the last call (the first [`SENT_KEPT`] of them).
    pub fn take_sent(&mut self) -> heapless::Vec<CanFrame, SENT_KEPT> {
        core::mem::take(&mut self.sent)
    }
}

impl embedded_can::nb::Can for LoopbackCan {
    type Frame = CanFrame;
    type Error = NoError;

    fn transmit(&mut self, frame: &CanFrame) -> nb::Result<Option<CanFrame>, NoError> {
        // A full queue drops the frame; `transmitted` still counts it.
        let _ = self.sent.push(*frame);
        self.transmitted = self.transmitted.wrapping_add(1);
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<CanFrame, NoError> {
        self.pending.take().ok_or(nb::Error::WouldBlock)
    }
}

/// A clock that stands still: after the first poll the node's telemetry and heartbeat stay
/// quiet and the watchdog never trips, so a measurement sees the control path alone.
#[derive(Debug, Default)]
pub struct StillClock;

impl Clock for StillClock {
    fn now_us(&self) -> u64 {
        0
    }
}

/// Bytes of input [`MemorySerial`] holds.
pub const SERIAL_HELD: usize = 64;

/// A serial port in memory: input fed by the caller, output counted.
#[derive(Debug, Default)]
pub struct MemorySerial {
    rx: heapless::Deque<u8, SERIAL_HELD>,
    /// Lines written (each ended by `\r` or BEL).
    pub lines_out: u32,
}

impl MemorySerial {
    /// Queue `bytes` for reading; false (and nothing queued) if they do not fit.
    pub fn feed(&mut self, bytes: &[u8]) -> bool {
        if SERIAL_HELD - self.rx.len() < bytes.len() {
            return false;
        }
        for byte in bytes {
            let _ = self.rx.push_back(*byte);
        }
        true
    }
}

impl ErrorType for MemorySerial {
    type Error = ErrorKind;
}

impl Read<u8> for MemorySerial {
    fn read(&mut self) -> nb::Result<u8, ErrorKind> {
        self.rx.pop_front().ok_or(nb::Error::WouldBlock)
    }
}

impl Write<u8> for MemorySerial {
    fn write(&mut self, byte: u8) -> nb::Result<(), ErrorKind> {
        if byte == b'\r' || byte == 0x07 {
            self.lines_out = self.lines_out.wrapping_add(1);
        }
        Ok(())
    }

    fn flush(&mut self) -> nb::Result<(), ErrorKind> {
        Ok(())
    }
}
