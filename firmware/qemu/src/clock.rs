//! Time on the emulated board: the node's clock (CMSDK timer 0, free running) and a 1 kHz
//! wake-up (timer 1), both at the 25 MHz peripheral clock.
//!
//! # What the clock means under QEMU (the rule the node's timers rely on)
//!
//! The timers count QEMU's virtual time, and what that is depends on `-icount`:
//!
//! - **Without `-icount`** (how `cargo xtask hil` runs the node on the bus) virtual time is
//!   the host's time: the node's 10 ms period, its 50 ms watchdog and its 100 ms telemetry
//!   are wall-clock times, as the Linux guest on the other end of the serial line sees them
//!   (it runs in real time). Ticks around a poll are then host time, not instructions.
//! - **With `-icount shift=0`** virtual time advances 1 ns per executed instruction, so one
//!   tick is exactly 40 instructions ([`INSTRUCTIONS_PER_TICK`]) and ticks around a poll
//!   count its instructions (the hil tier replays the bus run's serial input this way to
//!   count them). It does not track wall time: the emulated core "runs" at 10⁹ instructions
//!   per second, which TCG does not reach, and every `wfi` loses the time QEMU's main loop
//!   takes to start its idle warp (measured: about 65 µs per sleep on this 2-core machine
//!   under load, the node's clock 23 % behind wall time over a bus run that sleeps once per
//!   received byte). `shift=auto` tracks wall time but makes a tick a varying number of
//!   instructions.
//!
use core::cell::Cell;

use neurocan_firmware::node::Clock;

use crate::mmio::TimerRegisters;

/// The peripheral clock of `mps2-an386`.
pub const PCLK_HZ: u32 = 25_000_000;
/// Timer ticks per microsecond.
pub const TICKS_PER_US: u64 = PCLK_HZ as u64 / 1_000_000;
/// Instructions per timer tick under `-icount shift=0` (1 ns each, 40 ns per tick).
pub const INSTRUCTIONS_PER_TICK: u64 = 1_000_000_000 / PCLK_HZ as u64;

const CTRL_ENABLE: u32 = 1 << 0;
const CTRL_INTERRUPT: u32 = 1 << 3;

/// Timer 0 counting down from 2³² − 1 for ever, extended to 64 bits on every read.
///
/// The extension is exact as long as two reads are less than 2³² ticks (171 s) apart; the
/// node reads the clock on every poll, and the idle wake-up polls at least every
/// millisecond.
pub struct TimerClock {
    regs: TimerRegisters,
    last: Cell<u32>,
    ticks: Cell<u64>,
}

impl TimerClock {
    /// Start the counter.
    pub fn start(regs: TimerRegisters) -> Self {
        regs.ctrl.write(0);
        // Writing RELOAD also loads the counter; with a reload of 2³² − 1 a period is 2³²
        // ticks, so wrapping differences of two reads are the ticks between them.
        regs.reload.write(u32::MAX);
        regs.ctrl.write(CTRL_ENABLE);
        let last = regs.value.read();
        Self {
            regs,
            last: Cell::new(last),
            ticks: Cell::new(0),
        }
    }

    /// Ticks (25 MHz) since [`TimerClock::start`].
    pub fn ticks(&self) -> u64 {
        let now = self.regs.value.read();
        let elapsed = self.last.get().wrapping_sub(now);
        self.last.set(now);
        let ticks = self.ticks.get() + u64::from(elapsed);
        self.ticks.set(ticks);
        ticks
    }
}

impl Clock for TimerClock {
    fn now_us(&self) -> u64 {
        self.ticks() / TICKS_PER_US
    }
}

/// The node and the main loop share the clock.
impl Clock for &TimerClock {
    fn now_us(&self) -> u64 {
        (*self).now_us()
    }
}

/// Timer 1 raising its interrupt every `period` ticks: wakes the core from `wfi` so the
/// node's timers run while the bus is quiet.
pub struct WakeTimer {
    regs: TimerRegisters,
}

impl WakeTimer {
    /// Start it with a period of `period_ticks` (the counter runs `period_ticks − 1` to 0).
    pub fn start(regs: TimerRegisters, period_ticks: u32) -> Self {
        regs.ctrl.write(0);
        regs.reload.write(period_ticks.saturating_sub(1).max(1));
        regs.intstatus.write(1);
        regs.ctrl.write(CTRL_ENABLE | CTRL_INTERRUPT);
        Self { regs }
    }

    /// Clear the interrupt.
    pub fn clear(&self) {
        self.regs.intstatus.write(1);
    }
}
