//! The NeuroCAN firmware on an emulated Cortex-M4F (QEMU `mps2-an386`).
//!
//! `cargo xtask qemu` builds and runs this image and splits what it prints into sections
//! (`## golden NAME` are compared with `golden/NAME.txt`, `## report NAME` are measurements):
//!
//! - `twin-pd`, `twin-lqr`: the closed loop of `firmware::twin` on the target, one row per
//!   control period in IEEE bit patterns; the host test `tests/tests/twin.rs` runs the same
//!   code on x86-64 against the same golden files.
//! - `instructions`: instructions per forward pass and per control step (see [`icount`]).
//!
//! The image exits with status 1 if any check on the target failed, if a line could not be
//! printed, or on a panic (which the firmware rules say cannot happen on any input).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

mod console;
mod icount;

use core::hint::black_box;

use cortex_m_rt::entry;
use neurocan_firmware::control::{Controller, Lqr, Pd, PendulumState, Reference};
use neurocan_firmware::twin::{self, Header, Scenario};
use neurocan_shared::plant::furuta::THESIS_LAB;
use neurocan_shared::plant::{FurutaPendulum, Integrator};

use console::Console;
use icount::InstructionCounter;

/// A state inside every net's training envelope, for the instruction counts.
const COUNT_STATE: PendulumState = PendulumState {
    alpha: 0.05,
    beta: 0.02,
    alpha_rate: -0.1,
    beta_rate: 0.05,
};

/// Print one closed-loop trace as a golden section.
fn trace<C: Controller>(
    console: &mut Console,
    plant: &FurutaPendulum,
    controller: &mut C,
    scenario: &Scenario,
) {
    outln!(console, "## golden twin-{}", scenario.name);
    outln!(console, "{}", Header(scenario));
    twin::run(plant, &Integrator::DEFAULT, controller, scenario, |row| {
        outln!(console, "{row}");
    });
}

/// Print the instructions of one control step of `controller`.
fn count_step<C: Controller>(
    console: &mut Console,
    counter: &mut InstructionCounter,
    name: &str,
    controller: &mut C,
) {
    let reference = Reference::default();
    match counter.measure(1000, || {
        controller.step(black_box(&COUNT_STATE), black_box(&reference))
    }) {
        Ok(n) => outln!(console, "{name} control step: {n} instructions"),
        Err(e) => {
            outln!(console, "{name} control step: no count ({e})");
            console.fail();
        }
    }
}

#[entry]
fn main() -> ! {
    let mut console = Console::open();
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        outln!(console, "## report error\ncore peripherals already taken");
        console.fail();
        console.finish()
    };
    let mut counter = InstructionCounter::new(peripherals.SYST);
    let (plant, mut pd, mut lqr) = match (
        FurutaPendulum::new(THESIS_LAB),
        Pd::new(twin::PD),
        Lqr::new(twin::LQR),
    ) {
        (Ok(plant), Ok(pd), Ok(lqr)) => (plant, pd, lqr),
        _ => {
            outln!(
                console,
                "## report error\nplant or controller configuration refused"
            );
            console.fail();
            console.finish()
        }
    };

    trace(&mut console, &plant, &mut pd, &twin::tilt("pd"));
    trace(&mut console, &plant, &mut lqr, &twin::tilt("lqr"));

    outln!(console, "## report instructions");
    outln!(
        console,
        "method: -icount shift=0, SysTick at 40 instructions per tick, loop overhead removed; \
         instructions, not cycles"
    );
    count_step(&mut console, &mut counter, "pd", &mut pd);
    count_step(&mut console, &mut counter, "lqr", &mut lqr);
    let x = twin::tilt("count").initial;
    match counter.measure(20, || {
        Integrator::DEFAULT.step(&plant, black_box(&x), black_box(0.5))
    }) {
        Ok(n) => outln!(
            console,
            "plant sample (10 RK4 steps, soft-float f64): {n} instructions"
        ),
        Err(e) => {
            outln!(console, "plant sample: no count ({e})");
            console.fail();
        }
    }
    console.finish()
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    let mut console = Console::open();
    outln!(console, "## report panic\n{info}");
    console.fail();
    console.finish()
}
