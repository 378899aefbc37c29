//! Line-at-a-time output through semihosting, and the exit status.
//!
//! Each line is formatted into a fixed buffer and written with one semihosting call (fast,
//! and a line is never torn). A line longer than the buffer, or a host that refuses the
//! write, marks the run failed instead of panicking: [`Console::finish`] then exits non-zero.

use core::fmt::{self, Write};

use cortex_m_semihosting::{debug, hio};

/// Longest line the image prints (bytes, newline included).
const LINE: usize = 512;

/// The semihosting console and whether anything failed so far.
pub struct Console {
    stream: Option<hio::HostStream>,
    failed: bool,
}

impl Console {
    /// Open the host's stdout (a failure is remembered, not fatal).
    pub fn open() -> Self {
        let stream = hio::hstdout().ok();
        let failed = stream.is_none();
        Self { stream, failed }
    }

    /// Print one line.
    pub fn line(&mut self, args: fmt::Arguments<'_>) {
        let mut buffer = heapless::String::<LINE>::new();
        if buffer.write_fmt(args).is_err() || buffer.push('\n').is_err() {
            self.failed = true;
            let _ = buffer.push('\n');
        }
        match &mut self.stream {
            Some(stream) => {
                if stream.write_all(buffer.as_bytes()).is_err() {
                    self.failed = true;
                }
            }
            None => self.failed = true,
        }
    }

    /// Record a failed check.
    pub fn fail(&mut self) {
        self.failed = true;
    }

    /// Exit QEMU: status 0 if nothing failed, 1 otherwise.
    pub fn finish(self) -> ! {
        debug::exit(if self.failed {
            debug::EXIT_FAILURE
        } else {
            debug::EXIT_SUCCESS
        });
        // Only reached when not run under a semihosting debugger.
        loop {
            cortex_m::asm::wfi();
        }
    }
}

/// `outln!(console, "fmt", args…)`: print one line.
#[macro_export]
macro_rules! outln {
    ($console:expr, $($arg:tt)*) => {
        $console.line(format_args!($($arg)*))
    };
}
