//! An in-memory CAN driver and a settable clock, so the firmware node runs under QEMU
//! (whose Cortex-M boards have no CAN controller) and its cost per frame can be counted.
//!
//! [`LoopbackCan`] hands out the one frame put in [`LoopbackCan::pending`] and keeps the
//! frames the node sent since the last [`LoopbackCan::take_sent`]; it never fails, so the node's error paths are not exercised here
//! (the host's bus tests do that).

use embedded_can::{Frame, Id};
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
