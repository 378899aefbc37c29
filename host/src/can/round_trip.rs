//! What the bus alone costs a lockstep step: round trips of one frame each way between two
//! SocketCAN sockets with nothing computed between them (`neurocan round-trip`).
//!
//! A lockstep step over vcan is the plant's frames out, the node's answer back and the two
//! computations between. This measures the first part on its own, laid out three ways:
//! - [`Layout::TwoProcesses`]: the pinging socket and the echoing one in two processes, as
//!   `neurocan plant` and `fw-sim` are. No lockstep run over two processes can be faster.
//! - [`Layout::TwoThreads`]: the same two sockets in two threads of one process: the same
//!   system calls and thread switches, without switching the address space.
//! - [`Layout::OneThread`]: one thread writes and reads both sockets: the CAN stack's system
//!   calls and nothing else.
//!
//! The echo side of [`Layout::TwoProcesses`] is the program itself run again with its own
//! arguments ([`measure`] takes the command), and it says when its socket is bound by a line
//! on its standard output, so no ping is sent before it can be received. The frames use ids
//! [`PING_ID`] and [`PONG_ID`], outside the protocol's (at most 0x0CF): a node on the bus
//! counts them as unknown ids and does nothing else. `cargo xtask hil` runs all three in the
//! guest before any node starts.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use embedded_can::{Frame, StandardId};
use neurocan_shared::can::RawFrame;

use super::{CanLink, LinkError, SocketLink};

/// The id of the frames sent to the echo.
pub const PING_ID: u16 = 0x7F0;
/// The id of the echo's answers.
pub const PONG_ID: u16 = 0x7F1;
/// How long either side waits for the other's frame before the run fails.
pub const ROUND_TRIP_TIMEOUT: Duration = Duration::from_secs(5);
/// The line the echo process prints once its socket is bound.
pub const ECHO_READY: &str = "ECHO ready";

/// Where the two sockets of a round trip live.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// One thread writes and reads both sockets.
    OneThread,
    /// The echo socket on a second thread.
    TwoThreads,
    /// The echo socket in a second process, as the plant and `fw-sim` are.
    TwoProcesses,
}

impl Layout {
    /// Every layout, cheapest first.
    pub const ALL: [Layout; 3] = [Layout::OneThread, Layout::TwoThreads, Layout::TwoProcesses];

    /// The layout's name on the command line and in the report.
    pub fn name(self) -> &'static str {
        match self {
            Layout::OneThread => "one-thread",
            Layout::TwoThreads => "two-threads",
            Layout::TwoProcesses => "two-processes",
        }
    }

    /// The layout called `name`.
    pub fn from_name(name: &str) -> Option<Layout> {
        Layout::ALL.into_iter().find(|l| l.name() == name)
    }
}

/// Why a round-trip run failed.
#[derive(Debug, thiserror::Error)]
pub enum RoundTripError {
    /// A socket could not be opened, written or read.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The other side's frame did not come.
    #[error("round trip {index}: no {what} frame within {timeout:?}")]
    Timeout {
        /// Which round trip (from 0).
        index: u32,
        /// Ping or pong.
        what: &'static str,
        /// The wait.
        timeout: Duration,
    },
    /// The echo process could not be started, or failed.
    #[error("echo process: {0}")]
    Echo(String),
}

/// The figures of one run.
#[derive(Clone, Copy, Debug)]
pub struct RoundTrips {
    /// The layout measured.
    pub layout: Layout,
    /// Round trips completed.
    pub count: u32,
    /// Wall time from the first ping to the last pong.
    pub elapsed: Duration,
}

impl RoundTrips {
    /// Round trips per second.
    pub fn per_second(&self) -> f64 {
        f64::from(self.count) / self.elapsed.as_secs_f64().max(f64::MIN_POSITIVE)
    }

    /// Microseconds per round trip.
    pub fn micros_each(&self) -> f64 {
        self.elapsed.as_secs_f64() * 1e6 / f64::from(self.count.max(1))
    }
}

fn standard(id: u16) -> StandardId {
    StandardId::new(id).unwrap_or(StandardId::ZERO)
}

/// A socket on `interface` that receives only frames with `id`.
fn open_accepting(interface: &str, id: u16) -> Result<SocketLink, LinkError> {
    let mut link = SocketLink::open(interface)?;
    link.accept_only(&[standard(id)])?;
    Ok(link)
}

fn frame(id: u16) -> Result<RawFrame, LinkError> {
    RawFrame::new(standard(id), &[0; 8])
        .ok_or_else(|| LinkError::Bus(format!("no frame with id {id:#x}")))
}

fn receive(link: &mut SocketLink, index: u32, what: &'static str) -> Result<(), RoundTripError> {
    match link.recv(ROUND_TRIP_TIMEOUT)? {
        Some(_) => Ok(()),
        None => Err(RoundTripError::Timeout {
            index,
            what,
            timeout: ROUND_TRIP_TIMEOUT,
        }),
    }
}

/// The echo side: bind the socket, call `ready`, then answer `count` pings with a pong each.
pub fn echo(interface: &str, count: u32, ready: impl FnOnce()) -> Result<(), RoundTripError> {
    let mut link = open_accepting(interface, PING_ID)?;
    ready();
    let pong = frame(PONG_ID)?;
    for index in 0..count {
        receive(&mut link, index, "ping")?;
        link.send(&pong)?;
    }
    Ok(())
}

/// `count` round trips in `layout` on `interface`. For [`Layout::TwoProcesses`],
/// `echo_command` is the command that runs [`echo`] for the same interface and count and
/// prints [`ECHO_READY`] when its socket is bound (`neurocan round-trip --echo`).
pub fn measure(
    interface: &str,
    layout: Layout,
    count: u32,
    echo_command: impl FnOnce() -> Command,
) -> Result<RoundTrips, RoundTripError> {
    let mut pinger = open_accepting(interface, PONG_ID)?;
    let ping = frame(PING_ID)?;
    let pings = |pinger: &mut SocketLink| -> Result<Duration, RoundTripError> {
        let start = Instant::now();
        for index in 0..count {
            pinger.send(&ping)?;
            receive(pinger, index, "pong")?;
        }
        Ok(start.elapsed())
    };
    let elapsed = match layout {
        Layout::OneThread => {
            let mut echo = open_accepting(interface, PING_ID)?;
            let pong = frame(PONG_ID)?;
            let start = Instant::now();
            for index in 0..count {
                pinger.send(&ping)?;
                receive(&mut echo, index, "ping")?;
                echo.send(&pong)?;
                receive(&mut pinger, index, "pong")?;
            }
            start.elapsed()
        }
        Layout::TwoThreads => {
            let (bound, is_bound) = mpsc::channel();
            let interface = interface.to_owned();
            let echo = std::thread::spawn(move || {
                echo(&interface, count, || {
                    let _ = bound.send(());
                })
            });
            if is_bound.recv().is_err() {
                // The thread ended before binding: its error says why.
                return Err(join(echo).err().unwrap_or(RoundTripError::Echo(
                    "the echo thread ended before its socket was bound".into(),
                )));
            }
            let elapsed = pings(&mut pinger);
            join(echo)?;
            elapsed?
        }
        Layout::TwoProcesses => {
            let mut child = echo_command()
                .stdout(Stdio::piped())
                .spawn()
                .map_err(|e| RoundTripError::Echo(format!("cannot start: {e}")))?;
            let mut line = String::new();
            if let Some(out) = child.stdout.take() {
                let _ = BufReader::new(out).read_line(&mut line);
            }
            if line.trim_end() != ECHO_READY {
                let _ = child.kill();
                let status = child.wait().map(|s| s.to_string()).unwrap_or_default();
                return Err(RoundTripError::Echo(format!(
                    "did not say {ECHO_READY:?} (said {:?}, {status})",
                    line.trim_end()
                )));
            }
            let elapsed = pings(&mut pinger);
            if elapsed.is_err() {
                let _ = child.kill();
            }
            let status = child
                .wait()
                .map_err(|e| RoundTripError::Echo(format!("cannot wait for it: {e}")))?;
            let elapsed = elapsed?;
            if !status.success() {
                return Err(RoundTripError::Echo(format!("ended with {status}")));
            }
            elapsed
        }
    };
    Ok(RoundTrips {
        layout,
        count,
        elapsed,
    })
}

fn join(handle: std::thread::JoinHandle<Result<(), RoundTripError>>) -> Result<(), RoundTripError> {
    match handle.join() {
        Ok(result) => result,
        Err(panic) => std::panic::resume_unwind(panic),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_found_by_their_names() {
        for layout in Layout::ALL {
            assert_eq!(Layout::from_name(layout.name()), Some(layout));
        }
        assert_eq!(Layout::from_name("three-threads"), None);
    }

    #[test]
    fn the_ids_lie_outside_the_protocol() {
        use neurocan_shared::can::split_id;
        for id in [PING_ID, PONG_ID] {
            assert!(split_id(standard(id)).is_err(), "{id:#x} is a protocol id");
        }
        assert_ne!(standard(PING_ID), StandardId::ZERO);
    }
}
