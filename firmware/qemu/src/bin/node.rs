//! The firmware node on the emulated Cortex-M4F, on a CAN bus through SLCAN on UART 0.
//!
//! The very `neurocan_firmware::node::Node` of the board and of `fw-sim`, with
//! [`neurocan_firmware::slcan::SlcanAdapter`] on the CMSDK UART as its CAN driver and
//! CMSDK timer 0 as its clock (see [`neurocan_qemu::clock`] for what that clock means with
//! and without `-icount`). Node 1 with the default configuration (`NodeConfig::new`, as
//! `fw-sim`: 100 Hz, telemetry at 10 Hz) but for the watchdog, which trips after
//! [`WATCHDOG_PERIODS`] periods instead of five (see there why).
//!
//! The loop: poll the node, time the poll in timer ticks, sleep in `wfi` until a byte or
//! the 1 kHz wake-up. Once a second of the node's clock it prints one `NODE-STATS
//! key=value …` line through semihosting (cumulative figures, read by `cargo xtask hil`).
//! A tick is 40 ns of QEMU's virtual time: 40 instructions under `-icount shift=0`, 40 ns of
//! host time without `-icount` (see [`neurocan_qemu::clock`]).
//!
//! - `uptime_us`: the node's clock; `polls`, `sleeps`: loop iterations and `wfi`s;
//! - `busy_ticks`: ticks in all polls;
//! - `step_polls`, `step_ticks`, `step_max_ticks`: the polls of a running node that took
//!   frames and sent frames (in a lockstep run: a sensor frame's last bytes, the control
//!   step, the actuator frame; more than one when the bytes had piled up);
//! - `running_polls`, `running_ticks`, `running_frames_out`: every poll while running, so
//!   `running_ticks / running_frames_out` is a control period's cost with the byte-by-byte
//!   reading of the UART included;
//! - `idle_polls`, `idle_ticks`: polls that read no byte;
//! - the adapter's `bytes_in`, `bytes_out`, `frames_in`, `frames_out`, `refused`,
//!   `answers_dropped`, `serial_errors`.
//!
//! Run by hand: `cargo run --release --bin node` in `firmware/qemu` starts it with UART 0
//! on QEMU's stdio; `cargo xtask hil` connects it to the Linux guest (see the README).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use cortex_m_rt::entry;
use neurocan_firmware::node::{Clock, Node, NodeConfig};
use neurocan_firmware::slcan::{LinkStats, SlcanAdapter};
use neurocan_qemu::clock::{TimerClock, WakeTimer, PCLK_HZ};
use neurocan_qemu::console::Console;
use neurocan_qemu::uart::CmsdkUart;
use neurocan_qemu::{idle, mmio, outln};
use neurocan_shared::can::{NodeId, NodeMode};

/// The node's address.
const NODE: u8 = 1;
/// The nominal baud rate (QEMU does not pace a socket by it).
const BAUD: u32 = 115_200;
/// The adapter's serial number (`N`): the node id.
const SERIAL_NUMBER: u16 = NODE as u16;
/// Ticks between two wake-ups while idle: 1 ms, fw-sim's timer resolution too.
const WAKE_TICKS: u32 = PCLK_HZ / 1000;
/// Periods without a sensor frame before the watchdog trips. The Linux guest on the other
/// end of the serial line is emulated too, and stalls as a whole now and then when the host
/// is busy (measured: a 67 ms gap in a lockstep run on this 2-core machine, with other builds
/// running); a lockstep run with lost frames waits the plant's 20 ms reply timeout once or
/// twice per loss on top. With fw-sim's 50 ms such a stall tripped the watchdog in one run of
/// six and zeroed the rest of the run; 200 ms does not, and still bounds a silent plant.
const WATCHDOG_PERIODS: u32 = 20;
/// Microseconds of the node's clock between two `NODE-STATS` lines.
const STATS_PERIOD_US: u64 = 1_000_000;

/// The node on this board: the SLCAN adapter on UART 0, timer 0 as its clock.
type BoardNode<'a> = Node<SlcanAdapter<CmsdkUart>, &'a TimerClock>;

/// Cumulative figures of the loop (see the module doc).
#[derive(Default)]
struct LoopStats {
    polls: u64,
    sleeps: u64,
    busy_ticks: u64,
    step_polls: u64,
    step_ticks: u64,
    step_max_ticks: u64,
    running_polls: u64,
    running_ticks: u64,
    running_frames_out: u64,
    idle_polls: u64,
    idle_ticks: u64,
}

impl LoopStats {
    fn record(&mut self, ticks: u64, running: bool, before: &LinkStats, after: &LinkStats) {
        let frames_in = after.frames_in.wrapping_sub(before.frames_in);
        let frames_out = after.frames_out.wrapping_sub(before.frames_out);
        self.polls += 1;
        self.busy_ticks += ticks;
        if after.bytes_in == before.bytes_in {
            self.idle_polls += 1;
            self.idle_ticks += ticks;
        }
        if running {
            self.running_polls += 1;
            self.running_ticks += ticks;
            self.running_frames_out += u64::from(frames_out);
            if frames_in > 0 && frames_out > 0 {
                self.step_polls += 1;
                self.step_ticks += ticks;
                self.step_max_ticks = self.step_max_ticks.max(ticks);
            }
        }
    }

    fn print(&self, console: &mut Console, uptime_us: u64, link: &LinkStats) {
        outln!(
            console,
            "NODE-STATS uptime_us={uptime_us} polls={} sleeps={} busy_ticks={} step_polls={} \
             step_ticks={} step_max_ticks={} running_polls={} running_ticks={} \
             running_frames_out={} idle_polls={} idle_ticks={} bytes_in={} bytes_out={} \
             frames_in={} frames_out={} refused={} answers_dropped={} serial_errors={}",
            self.polls,
            self.sleeps,
            self.busy_ticks,
            self.step_polls,
            self.step_ticks,
            self.step_max_ticks,
            self.running_polls,
            self.running_ticks,
            self.running_frames_out,
            self.idle_polls,
            self.idle_ticks,
            link.bytes_in,
            link.bytes_out,
            link.frames_in,
            link.frames_out,
            link.lines_refused,
            link.answers_dropped,
            link.serial_errors,
        );
    }
}

#[entry]
fn main() -> ! {
    let mut console = Console::open();
    let (Some(board), Some(node_id)) = (mmio::take(), NodeId::new(NODE)) else {
        outln!(console, "NODE-FAIL board peripherals already taken");
        console.fail();
        console.finish()
    };
    let clock = TimerClock::start(board.timer0);
    let wake = WakeTimer::start(board.timer1, WAKE_TICKS);
    let uart = CmsdkUart::new(board.uart0, PCLK_HZ, BAUD);
    idle::enable_wake_sources();
    let adapter = SlcanAdapter::new(uart, SERIAL_NUMBER);
    let config = NodeConfig {
        watchdog_periods: WATCHDOG_PERIODS,
        ..NodeConfig::new(node_id)
    };
    let built: Result<BoardNode<'_>, _> = Node::new(adapter, &clock, config);
    let mut node = match built {
        Ok(node) => node,
        Err(e) => {
            outln!(console, "NODE-FAIL configuration refused: {e}");
            console.fail();
            console.finish()
        }
    };
    outln!(
        console,
        "NODE-START node={NODE} period_us={} watchdog_us={} uart0 slcan",
        config.period_us,
        config.watchdog_us()
    );
    let mut stats = LoopStats::default();
    let mut next_report = STATS_PERIOD_US;
    loop {
        let before = node.can_mut().stats();
        let start = clock.ticks();
        node.poll();
        let spent = clock.ticks() - start;
        let after = node.can_mut().stats();
        stats.record(spent, node.mode() == NodeMode::Running, &before, &after);
        let now = clock.now_us();
        if now >= next_report {
            next_report = now + STATS_PERIOD_US;
            stats.print(&mut console, now, &after);
        }
        if idle::wait(node.can_mut().serial_mut(), &wake) {
            stats.sleeps += 1;
        }
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    let mut console = Console::open();
    outln!(console, "NODE-FAIL panic: {info}");
    console.fail();
    console.finish()
}
