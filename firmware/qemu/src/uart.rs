//! The CMSDK APB UART as an `embedded-hal-nb` serial port, for [`neurocan_firmware::slcan`].
//!
//! QEMU's model (`hw/char/cmsdk-apb-uart.c`) holds one received byte and one byte to send:
//! it takes the next byte from its chardev only after DATA was read (so nothing is lost,
//! the socket behind it waits), and a written byte goes to the chardev at once, with TX
//! full set only while the chardev cannot take it. The baud rate divisor must be at least
//! 16 or QEMU ignores it; over a socket QEMU does not pace bytes by it, so the link runs as
//! fast as both emulators move bytes.
use embedded_hal_nb::serial::{ErrorKind, ErrorType, Read, Write};

use crate::mmio::UartRegisters;

const STATE_TX_FULL: u32 = 1 << 0;
const STATE_RX_FULL: u32 = 1 << 1;
const STATE_RX_OVERRUN: u32 = 1 << 3;
const CTRL_TX_ENABLE: u32 = 1 << 0;
const CTRL_RX_ENABLE: u32 = 1 << 1;
const CTRL_RX_INTERRUPT: u32 = 1 << 3;
const INT_RX: u32 = 1 << 1;
/// The smallest divisor the UART accepts.
const MIN_BAUDDIV: u32 = 16;

/// UART with receiver and transmitter on, and the receive interrupt raised per byte (it
/// wakes the core from `wfi`, see [`crate::idle`]).
pub struct CmsdkUart {
    regs: UartRegisters,
}

impl CmsdkUart {
    /// Set the UART up for `baud` from a peripheral clock of `pclk_hz`.
    pub fn new(regs: UartRegisters, pclk_hz: u32, baud: u32) -> Self {
        let bauddiv = (pclk_hz / baud.max(1)).max(MIN_BAUDDIV);
        regs.ctrl.write(0);
        regs.bauddiv.write(bauddiv);
        regs.intstatus.write(u32::MAX);
        regs.ctrl
            .write(CTRL_TX_ENABLE | CTRL_RX_ENABLE | CTRL_RX_INTERRUPT);
        Self { regs }
    }

    /// Whether a received byte is waiting.
    pub fn has_byte(&self) -> bool {
        self.regs.state.read() & STATE_RX_FULL != 0
    }

    /// Clear the receive interrupt (the byte itself stays until read).
    pub fn clear_rx_interrupt(&self) {
        self.regs.intstatus.write(INT_RX);
    }
}

impl ErrorType for CmsdkUart {
    type Error = ErrorKind;
}

impl Read<u8> for CmsdkUart {
    /// The received byte; an overrun is reported once, before the byte that follows it.
    fn read(&mut self) -> nb::Result<u8, ErrorKind> {
        let state = self.regs.state.read();
        if state & STATE_RX_OVERRUN != 0 {
            self.regs.state.write(STATE_RX_OVERRUN);
            return Err(nb::Error::Other(ErrorKind::Overrun));
        }
        if state & STATE_RX_FULL == 0 {
            return Err(nb::Error::WouldBlock);
        }
        Ok(self.regs.data.read() as u8)
    }
}

impl Write<u8> for CmsdkUart {
    fn write(&mut self, byte: u8) -> nb::Result<(), ErrorKind> {
        if self.regs.state.read() & STATE_TX_FULL != 0 {
            return Err(nb::Error::WouldBlock);
        }
        self.regs.data.write(u32::from(byte));
        Ok(())
    }

    fn flush(&mut self) -> nb::Result<(), ErrorKind> {
        if self.regs.state.read() & STATE_TX_FULL != 0 {
            Err(nb::Error::WouldBlock)
        } else {
            Ok(())
        }
    }
}
