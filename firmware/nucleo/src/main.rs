//! The NeuroCAN firmware node on a NUCLEO-F446RE (STM32F446RE, Cortex-M4F at 168 MHz, bxCAN).
//!
//! - Clocks: the ST-LINK's 8 MHz MCO as HSE (bypass), PLL to 168 MHz, APB1 at 42 MHz.
//! - CAN1 on PB8 (RX) / PB9 (TX) at [`BITRATE`] through an external transceiver
//!   (`README.md` has the wiring). bxcan's driver implements `embedded_can::nb::Can`;
//!   [`BoardCan`] adds the node's [`CanFault`] to its error.
//! - TIM5, a 32-bit hardware timer at 1 MHz, is the node's [`Clock`]: the control period,
//!   the watchdog (5 periods without a sensor frame), telemetry and heartbeat all run on it.
//! - `firmware::node::Node` (the same code as `fw-sim` and the host's in-process bus tests):
//!   modes, watchdog, PD/LQR/NCTC and the model slots, which live in RAM inside the node
//!   (two slots per NCTC net, decoded `Mlp<5, 20, 1>`, plus the ISO-TP receive buffer); the
//!   node sits in a static (`.bss`), so the budget check in `cargo xtask flash` counts it.
//!   Models are not stored in flash yet: erasing a 128 KiB sector stalls the flash for
//!   seconds, which must not happen while the loop runs; that needs a design of its own.
//! - The user LED LD2 (PA5) toggles once a second while the loop runs, and stays on when
//!   the board could not be set up.
//!
//! No `unsafe` here: the HAL, bxcan and `cortex_m::singleton!` own the register and static
//! access. Bus-off is not reported to the node on this board: bxcan has no call for the
//! error status register, and reading it directly would need `unsafe`.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use panic_halt as _;

use core::cell::Cell;

use bxcan::filter::Mask32;
use bxcan::{Fifo, OverrunError};
use cortex_m_rt::entry;
use neurocan_firmware::node::{BusState, CanFault, Clock, Node, NodeConfig};
use neurocan_shared::can::NodeId;
use stm32f4xx_hal::gpio::{Output, PA5};
use stm32f4xx_hal::rcc::Config;
use stm32f4xx_hal::timer::CounterUs;
use stm32f4xx_hal::{can::Can1, pac, prelude::*};

/// CAN bit rate (bit/s).
pub const BITRATE: u32 = 500_000;
/// This board's node address on the bus.
pub const NODE: u8 = 1;
/// Time quanta per bit: 1 sync + 11 (BS1) + 2 (BS2), sample point at 12/14 = 85.7 %.
const QUANTA: u32 = 14;

/// The bxCAN `BTR` value for `bitrate` from the APB1 clock `pclk1`, if an integer prescaler
/// gives it exactly with [`QUANTA`] quanta per bit (42 MHz, 500 kbit/s: prescaler 6).
const fn bit_timing(pclk1: u32, bitrate: u32) -> Option<u32> {
    let per_bit = bitrate * QUANTA;
    if per_bit == 0 || pclk1 % per_bit != 0 {
        return None;
    }
    let prescaler = pclk1 / per_bit;
    if prescaler == 0 || prescaler > 1024 {
        return None;
    }
    // SJW = 1, BS2 = 2, BS1 = 11 (each stored minus one), BRP stored minus one.
    Some(((2 - 1) << 20) | ((11 - 1) << 16) | (prescaler - 1))
}

/// bxCAN's receive error (a FIFO overrun), with the bus state the node asks for.
#[derive(Debug)]
pub struct BoardCanError(OverrunError);

impl embedded_can::Error for BoardCanError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::Error::kind(&self.0)
    }
}

impl CanFault for BoardCanError {
    fn bus_state(&self) -> Option<BusState> {
        // An overrun says nothing about the error counters.
        None
    }
}

/// CAN1 through bxcan, as the node's driver.
pub struct BoardCan(bxcan::Can<Can1>);

impl embedded_can::nb::Can for BoardCan {
    type Frame = bxcan::Frame;
    type Error = BoardCanError;

    fn transmit(&mut self, frame: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
        embedded_can::nb::Can::transmit(&mut self.0, frame).map_err(|e| e.map(BoardCanError))
    }

    fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
        embedded_can::nb::Can::receive(&mut self.0).map_err(|e| e.map(BoardCanError))
    }
}

/// TIM5 counting microseconds, extended to 64 bits (it wraps every 71.6 minutes; the main
/// loop reads it far more often than that, which the extension relies on).
pub struct BoardClock {
    timer: CounterUs<pac::TIM5>,
    last: Cell<u32>,
    total: Cell<u64>,
}

impl BoardClock {
    /// Counter period in ticks: `start` sets the auto-reload to `u32::MAX - 1`.
    const PERIOD: u64 = u32::MAX as u64;
}

impl Clock for BoardClock {
    fn now_us(&self) -> u64 {
        let now = self.timer.now().ticks();
        let last = self.last.get();
        let elapsed = if now >= last {
            u64::from(now - last)
        } else {
            Self::PERIOD - u64::from(last) + u64::from(now)
        };
        self.last.set(now);
        let total = self.total.get().saturating_add(elapsed);
        self.total.set(total);
        total
    }
}

/// Stop here with LD2 on: the board could not be set up.
fn halt(led: &mut PA5<Output>) -> ! {
    led.set_high();
    loop {
        cortex_m::asm::wfi();
    }
}

#[entry]
fn main() -> ! {
    let Some(dp) = pac::Peripherals::take() else {
        loop {
            cortex_m::asm::wfi();
        }
    };
    let mut rcc = dp.RCC.freeze(
        Config::hse(8.MHz())
            .bypass_hse_oscillator()
            .sysclk(168.MHz())
            .pclk1(42.MHz()),
    );
    let gpioa = dp.GPIOA.split(&mut rcc);
    let mut led = gpioa.pa5.into_push_pull_output();
    let gpiob = dp.GPIOB.split(&mut rcc);

    let Some(btr) = bit_timing(rcc.clocks.pclk1().raw(), BITRATE) else {
        halt(&mut led)
    };
    let mut can = bxcan::Can::builder(dp.CAN1.can((gpiob.pb9, gpiob.pb8), &mut rcc))
        .set_bit_timing(btr)
        .enable();
    can.modify_filters()
        .enable_bank(0, Fifo::Fifo0, Mask32::accept_all());

    let mut timer = dp.TIM5.counter_us(&mut rcc);
    if timer.start(u32::MAX.micros()).is_err() {
        halt(&mut led)
    }
    let clock = BoardClock {
        timer,
        last: Cell::new(0),
        total: Cell::new(0),
    };
    let Some(node_id) = NodeId::new(NODE) else {
        halt(&mut led)
    };
    let Ok(node) = Node::<_, _>::new(BoardCan(can), clock, NodeConfig::new(node_id)) else {
        halt(&mut led)
    };
    let Some(node) = cortex_m::singleton!(: Node<BoardCan, BoardClock> = node) else {
        halt(&mut led)
    };

    let mut blink = dp.TIM2.counter_hz(&mut rcc);
    if blink.start(2.Hz()).is_err() {
        halt(&mut led)
    }
    loop {
        node.poll();
        if blink.wait().is_ok() {
            led.toggle();
        }
    }
}
