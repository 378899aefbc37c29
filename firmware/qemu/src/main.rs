//! The NeuroCAN firmware on an emulated Cortex-M4F (QEMU `mps2-an386`).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

mod icount;

use core::hint::black_box;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};

#[entry]
fn main() -> ! {
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        debug::exit(debug::EXIT_FAILURE);
        loop {}
    };
    let mut counter = icount::InstructionCounter::new(peripherals.SYST);
    let m = counter.measure(100, || {
        let mut acc = 0u32;
        for i in 0..black_box(1000u32) {
            acc = black_box(acc.wrapping_add(i));
        }
        acc
    });
    hprintln!("## golden smoke\nhello");
    hprintln!("## report icount\nloop {:?}", m.map(|m| m.centi));
    debug::exit(debug::EXIT_SUCCESS);
    loop {}
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {}
}
