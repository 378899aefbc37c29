//! Counting executed instructions on the emulated Cortex-M4 with SysTick.
//!
//! # Method
//!
//! QEMU does not emulate the DWT cycle counter (it reads 0). Run with `-icount shift=0`,
//! QEMU's virtual clock advances exactly 1 ns per executed instruction, and SysTick on
//! `mps2-an386`, clocked from the core clock, ticks at 25 MHz: one tick per 40 instructions,
//! deterministically (same image, same count, every run).
//!
//! [`InstructionCounter::measure`] runs the code under test `repeats` times between two
//! SysTick reads, runs an empty loop of the same length the same way, and reports
//! `(ticks(work) - ticks(empty)) · 40 / repeats`: the loop overhead cancels and the 40-
//! instruction granularity is divided by `repeats`.
//!
//! # Limits (the rule a reader of the figures relies on)
//!
//! - These are *instructions*, not Cortex-M4 cycles: on silicon a VFP divide or square root
//!   takes 14 cycles, a load 2, a taken branch 2–4, flash wait states add more. Cycles on a
//!   real board are higher than these counts; at 168 MHz a count `n` is a lower bound of
//!   `n / 168` µs.
//! - QEMU counts an instruction when its translation block retires; the figures include the
//!   code's calls into `libm`/compiler-builtins (soft-float `f64`), which is the point.
//! - The counter is 24 bits wide: a measurement longer than 2^24 ticks (671 M instructions)
//!   is refused ([`CountError::Overflow`]) rather than reported wrong.
//! - Without `-icount` the ticks follow host time and are meaningless; the xtask always
//!   passes it.

use core::fmt;
use core::hint::black_box;

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;

/// Instructions per SysTick tick under `-icount shift=0` on `mps2-an386`.
pub const INSTRUCTIONS_PER_TICK: u64 = 40;
/// SysTick's reload value: the full 24-bit range.
const RELOAD: u32 = 0x00FF_FFFF;

/// Why a measurement has no figure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CountError {
    /// The measured code ran longer than the 24-bit counter can hold.
    Overflow,
    /// `repeats` was zero.
    NoRepeats,
}

impl fmt::Display for CountError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Overflow => f.write_str("measurement longer than 2^24 SysTick ticks"),
            Self::NoRepeats => f.write_str("zero repeats"),
        }
    }
}

impl core::error::Error for CountError {}

/// Instructions per run of the measured code, in hundredths (the division by `repeats`
/// keeps two decimals).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Instructions {
    /// Instructions per run × 100.
    pub centi: u64,
}

impl fmt::Display for Instructions {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{:02}", self.centi / 100, self.centi % 100)
    }
}

/// SysTick configured as a free-running down-counter from the core clock.
pub struct InstructionCounter {
    syst: SYST,
}

impl InstructionCounter {
    /// Take SysTick over: core clock, full reload, no interrupt, running.
    pub fn new(mut syst: SYST) -> Self {
        syst.disable_interrupt();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_counter();
        Self { syst }
    }

    /// SysTick ticks spent in `body`, refused if the counter wrapped.
    fn ticks(&mut self, body: impl FnOnce()) -> Result<u64, CountError> {
        self.syst.clear_current();
        // Clears COUNTFLAG, so a wrap during `body` is seen below.
        let _ = self.syst.has_wrapped();
        let start = SYST::get_current();
        body();
        let end = SYST::get_current();
        if self.syst.has_wrapped() {
            return Err(CountError::Overflow);
        }
        Ok(u64::from(start.wrapping_sub(end) & RELOAD))
    }

    /// Instructions per call of `work`, over `repeats` calls, loop overhead removed.
    pub fn measure<R>(
        &mut self,
        repeats: u32,
        mut work: impl FnMut() -> R,
    ) -> Result<Instructions, CountError> {
        if repeats == 0 {
            return Err(CountError::NoRepeats);
        }
        let busy = self.ticks(|| {
            for _ in 0..repeats {
                black_box(work());
            }
        })?;
        let idle = self.ticks(|| {
            for i in 0..repeats {
                black_box(i);
            }
        })?;
        let instructions = busy.saturating_sub(idle) * INSTRUCTIONS_PER_TICK * 100;
        Ok(Instructions {
            centi: instructions / u64::from(repeats),
        })
    }
}
