//! Sleeping between polls: `wfi` until UART 0 has a byte or the wake-up timer ticks.
//!
//! The node binary keeps PRIMASK set, so no interrupt handler ever runs; an unmasked
//! interrupt that becomes pending still ends `wfi` (ARMv7-M, and QEMU's NVIC raises the core's
//! interrupt line regardless of PRIMASK). [`wait`] clears both wake sources first, then
//! looks for a byte, then sleeps: a byte or tick that comes after the look leaves its
//! interrupt pending and `wfi` returns at once, so no event is slept through.
use cortex_m::peripheral::NVIC;

use crate::clock::WakeTimer;
use crate::mmio::{self, Irq};
use crate::uart::CmsdkUart;

/// Let the UART's receive interrupt and the wake-up timer end `wfi` (and mask every
/// handler: PRIMASK).
pub fn enable_wake_sources() {
    cortex_m::interrupt::disable();
    mmio::unmask(Irq::Uart0Rx);
    mmio::unmask(Irq::Timer1);
}

/// Sleep until there is a byte to read or the wake-up timer ticked; returns whether it slept.
pub fn wait(uart: &CmsdkUart, wake: &WakeTimer) -> bool {
    uart.clear_rx_interrupt();
    wake.clear();
    NVIC::unpend(Irq::Uart0Rx);
    NVIC::unpend(Irq::Timer1);
    if uart.has_byte() {
        return false;
    }
    cortex_m::asm::wfi();
    true
}
