//! The NeuroCAN firmware on a NUCLEO-F446RE (STM32F446RE, Cortex-M4F at 168 MHz, bxCAN).
//!
//! - Clocks: the ST-LINK's 8 MHz MCO as HSE (bypass), PLL to 168 MHz, APB1 at 42 MHz.
//! - CAN1 on PB8 (RX) / PB9 (TX) at [`BITRATE`] through an external transceiver
//!   (`README.md` has the wiring); `bxcan::Can` implements `embedded_can::nb::Can`.
//! - TIM2 ticks the control period (`firmware::twin::PERIOD`, 100 Hz); each tick drains the
//!   receive FIFO and runs one controller step.
//! - Two model slots of `MAX_FILE_LEN` bytes each in RAM (`.bss`), for model files received
//!   over CAN; none in flash yet (writing flash while the loop runs needs the sector-erase
//!   timing worked out first).
//!
//! No `unsafe` here: the HAL and `cortex_m::singleton!` own the register and static access.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use panic_halt as _;

use bxcan::filter::Mask32;
use bxcan::Fifo;
use cortex_m_rt::entry;
use neurocan_firmware::control::{Controller, Pd, PendulumState, Reference};
use neurocan_firmware::twin;
use neurocan_shared::model::MAX_FILE_LEN;
use stm32f4xx_hal::rcc::Config;
use stm32f4xx_hal::{pac, prelude::*};

/// CAN bit rate (bit/s).
pub const BITRATE: u32 = 500_000;
/// Time quanta per bit: 1 sync + 11 (BS1) + 2 (BS2), sample point at 12/14 = 85.7 %.
const QUANTA: u32 = 14;
/// Number of model slots.
const SLOTS: usize = 2;

/// The bxCAN `BTR` value for `bitrate` from the APB1 clock `pclk1`, if an integer prescaler
/// gives it exactly with [`QUANTA`] quanta per bit.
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
    Some((2 - 1) << 20 | (11 - 1) << 16 | (prescaler - 1))
}

/// Stop here, visibly (the user LED LD2 on PA5 stays on), when the board cannot be set up.
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

#[entry]
fn main() -> ! {
    let Some(dp) = pac::Peripherals::take() else {
        halt()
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
        led.set_high();
        halt()
    };
    let mut can = bxcan::Can::builder(dp.CAN1.can((gpiob.pb9, gpiob.pb8), &mut rcc))
        .set_bit_timing(btr)
        .enable();
    can.modify_filters()
        .enable_bank(0, Fifo::Fifo0, Mask32::accept_all());

    let Some(slots) =
        cortex_m::singleton!(: [[u8; MAX_FILE_LEN]; SLOTS] = [[0; MAX_FILE_LEN]; SLOTS])
    else {
        led.set_high();
        halt()
    };
    let Ok(mut controller) = Pd::new(twin::PD) else {
        led.set_high();
        halt()
    };

    let mut period = dp.TIM2.counter_hz(&mut rcc);
    if period.start(((1.0 / twin::PERIOD) as u32).Hz()).is_err() {
        led.set_high();
        halt()
    }
    let mut frames: u32 = 0;
    let mut ticks: u32 = 0;
    let state = PendulumState::default();
    loop {
        if nb::block!(period.wait()).is_err() {
            continue;
        }
        ticks = ticks.wrapping_add(1);
        while let Ok(frame) = can.receive() {
            frames = frames.wrapping_add(1);
            // Keep the last payload in slot 0's header until the node parses frames.
            if let (Some(data), Some(slot)) = (frame.data(), slots.first_mut()) {
                for (dst, src) in slot.iter_mut().zip(data.iter()) {
                    *dst = *src;
                }
            }
        }
        let out = controller.step(&state, &Reference::default());
        // Heartbeat: LD2 toggles every second while the loop keeps its period.
        if ticks % 100 == 0 {
            led.toggle();
        }
        core::hint::black_box((out, frames));
    }
}
