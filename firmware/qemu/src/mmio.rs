//! Every `unsafe` of the board crate: volatile access to the registers of QEMU's
//! `mps2-an386` peripherals at their fixed addresses, the interrupt numbers, and unmasking
//! them in the NVIC.
//!
//! The rule a caller relies on: the only way to a register is [`take`], which hands out each
//! peripheral once, and a [`Reg`] can only name one of the registers below. Reading or writing
//! those registers touches device state only (no DMA, no memory behind them), so the safe
//! methods here cannot break memory safety whatever value is written.
//!
//! Addresses and interrupt numbers (QEMU `hw/arm/mps2.c`, AN385/AN386 FPGA images, the
//! CMSDK Technical Reference Manual for the register layouts; all clocked at 25 MHz):
//!
//! | peripheral | base | interrupt |
//! |---|---|---|
//! | APB UART 0 (`-serial`, the first) | `0x4000_4000` | 0 receive, 1 transmit |
//! | APB timer 0 | `0x4000_0000` | 8 |
//! | APB timer 1 | `0x4000_1000` | 9 |
#![allow(unsafe_code)]

use core::sync::atomic::{AtomicBool, Ordering};

use cortex_m::interrupt::InterruptNumber;
use cortex_m::peripheral::NVIC;

/// One 32-bit device register of this board.
#[derive(Clone, Copy, Debug)]
pub struct Reg {
    address: usize,
}

impl Reg {
    /// Only this module names registers, and only those of the table above.
    const fn at(base: usize, offset: usize) -> Self {
        Self {
            address: base + offset,
        }
    }

    /// Read the register.
    pub fn read(self) -> u32 {
        // SAFETY: `address` is one of the word-aligned device registers listed in the module
        // doc (constructed only below); a volatile read of it has no effect on memory.
        unsafe { core::ptr::read_volatile(self.address as *const u32) }
    }

    /// Write the register.
    pub fn write(self, value: u32) {
        // SAFETY: as in `read`; these devices do no DMA, so no value written to them can
        // change memory the program owns.
        unsafe { core::ptr::write_volatile(self.address as *mut u32, value) }
    }
}

/// A CMSDK APB UART's registers.
#[derive(Debug)]
pub struct UartRegisters {
    /// DATA: the received byte (read) or the byte to send (write).
    pub data: Reg,
    /// STATE: bit 0 TX full, bit 1 RX full, bit 2 TX overrun, bit 3 RX overrun (W1C).
    pub state: Reg,
    /// CTRL: bit 0 TX enable, bit 1 RX enable, bit 2 TX interrupt, bit 3 RX interrupt.
    pub ctrl: Reg,
    /// INTSTATUS (read) / INTCLEAR (write 1 to clear): bit 0 TX, bit 1 RX.
    pub intstatus: Reg,
    /// BAUDDIV: clock cycles per bit, at least 16.
    pub bauddiv: Reg,
}

impl UartRegisters {
    const fn at(base: usize) -> Self {
        Self {
            data: Reg::at(base, 0x00),
            state: Reg::at(base, 0x04),
            ctrl: Reg::at(base, 0x08),
            intstatus: Reg::at(base, 0x0C),
            bauddiv: Reg::at(base, 0x10),
        }
    }
}

/// A CMSDK APB timer's registers (a 32-bit down-counter at the peripheral clock).
#[derive(Debug)]
pub struct TimerRegisters {
    /// CTRL: bit 0 enable, bit 3 interrupt enable.
    pub ctrl: Reg,
    /// VALUE: the counter.
    pub value: Reg,
    /// RELOAD: loaded when the counter passes zero; writing it also sets the counter.
    pub reload: Reg,
    /// INTSTATUS (read) / INTCLEAR (write 1 to clear).
    pub intstatus: Reg,
}

impl TimerRegisters {
    const fn at(base: usize) -> Self {
        Self {
            ctrl: Reg::at(base, 0x00),
            value: Reg::at(base, 0x04),
            reload: Reg::at(base, 0x08),
            intstatus: Reg::at(base, 0x0C),
        }
    }
}

/// The board's interrupts this crate uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Irq {
    /// UART 0 received a byte.
    Uart0Rx = 0,
    /// Timer 1 passed zero.
    Timer1 = 9,
}

// SAFETY: both numbers are external interrupts of the AN386 image (it has 32), so the NVIC
// register bits they select exist.
unsafe impl InterruptNumber for Irq {
    fn number(self) -> u16 {
        self as u16
    }
}

/// The peripherals of the board, handed out once.
#[derive(Debug)]
pub struct Board {
    /// UART 0: QEMU's first `-serial`.
    pub uart0: UartRegisters,
    /// Timer 0.
    pub timer0: TimerRegisters,
    /// Timer 1.
    pub timer1: TimerRegisters,
}

static TAKEN: AtomicBool = AtomicBool::new(false);

/// The board's peripherals, the first time; `None` after.
pub fn take() -> Option<Board> {
    if TAKEN.swap(true, Ordering::AcqRel) {
        return None;
    }
    Some(Board {
        uart0: UartRegisters::at(0x4000_4000),
        timer0: TimerRegisters::at(0x4000_0000),
        timer1: TimerRegisters::at(0x4000_1000),
    })
}

/// Let `irq` reach the core: with PRIMASK set (the node binary never clears it) a pending
/// interrupt wakes `wfi` without running a handler.
pub fn unmask(irq: Irq) {
    // SAFETY: unmasking can break a critical section that relies on the mask; nothing in
    // this crate masks these interrupts for that, and PRIMASK keeps handlers from running.
    unsafe { NVIC::unmask(irq) }
}
