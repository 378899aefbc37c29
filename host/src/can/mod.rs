//! The host's CAN side: links to a bus, the tools behind `neurocan upload|commit|mode|status|
//! monitor|record|plant`, the in-process test bus, candump logs and the DBC check.
//!
//! Every tool is written against [`CanLink`] (send a frame; receive one with a timeout), which
//! both [`SocketLink`] (Linux SocketCAN, e.g. `vcan0`) and [`bus::Endpoint`] (the in-process
//! bus) implement, so `cargo test` runs the same tool code the command line runs.
//!
//! - [`bus`]: in-process bus with fault injection.
//! - [`tools`]: upload (ISO-TP, progress), commit, abort, mode, status, the plant node.
//! - [`log`]: the `candump -L` format, both ways.
//! - [`dbc`]: the DBC file as an independent reading of the protocol.
//! - [`sim`]: the setpoint scenario over a bus, and the node on an in-process thread.
//! - [`nets`]: NCTC nets from the plant's linearisation, for transfer tests and vcan runs.
//! - [`round_trip`]: what the bus alone costs a lockstep step (round trips, nothing computed).
//! - [`lockstep`]: a single-threaded wire with faults on a simulated clock: exact time
//!   bounds, no threads.
//! - [`soak`]: the node and a real-time plant for millions of steps on that wire, with
//!   faults, uploads, commits and watchdog pauses, invariants checked at every tick.

use std::time::{Duration, Instant};

use embedded_can::Frame;
use neurocan_shared::can::RawFrame;

pub mod bus;
pub mod dbc;
pub mod lockstep;
pub mod log;
pub mod nets;
pub mod round_trip;
pub mod sim;
pub mod soak;
pub mod tools;

/// Why a link could not send or receive.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The interface cannot be opened.
    #[error("cannot open CAN interface {interface}: {source}")]
    Open {
        /// Interface name.
        interface: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A socket read or write failed.
    #[error("CAN interface {interface}: {source}")]
    Io {
        /// Interface name.
        interface: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The (in-process) bus refused the frame.
    #[error("bus error: {0}")]
    Bus(String),
}

/// A connection to a CAN bus for the host tools.
pub trait CanLink {
    /// Send one frame.
    fn send(&mut self, frame: &RawFrame) -> Result<(), LinkError>;
    /// The next frame, or `None` after `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<RawFrame>, LinkError>;
}

/// The receive buffer a capture asks for ([`SocketLink::open_capture`]), in bytes.
pub const CAPTURE_BUFFER: libc::c_int = 8 << 20;

/// How far a receive's wait may be from the read timeout the socket has before
/// [`SocketLink::recv`] sets a new one: setting it is a system call per frame otherwise (a
/// lockstep plant waits once per step), and the kernel keeps the timeout in jiffies (1 to
/// 10 ms) in any case. A wait may so end up to this much after its deadline.
pub const READ_TIMEOUT_SLACK: Duration = Duration::from_millis(1);

/// A SocketCAN interface.
pub struct SocketLink {
    socket: socketcan::CanSocket,
    interface: String,
    /// The read timeout last set on the socket (`None`: never set, blocking).
    read_timeout: Option<Duration>,
}

impl SocketLink {
    /// Open `interface` (e.g. `vcan0`).
    pub fn open(interface: &str) -> Result<Self, LinkError> {
        use socketcan::Socket;
        let socket = socketcan::CanSocket::open(interface).map_err(|source| LinkError::Open {
            interface: interface.to_owned(),
            source,
        })?;
        Ok(Self {
            socket,
            interface: interface.to_owned(),
            read_timeout: None,
        })
    }

    /// Open `interface` for a capture (`neurocan record`, `monitor`): with a receive buffer of
    /// [`CAPTURE_BUFFER`] bytes, so a capture that is starved of the CPU for a while (a
    /// loaded emulated guest: a lockstep loop sends 4,500 frames/s) catches up instead of
    /// losing frames; the default buffer holds a few hundred. Needs root for more than the
    /// system's `net.core.rmem_max`; otherwise the buffer is as large as that allows.
    pub fn open_capture(interface: &str) -> Result<Self, LinkError> {
        use socketcan::SocketOptions;
        let link = Self::open(interface)?;
        let size = CAPTURE_BUFFER;
        if link
            .socket
            .set_socket_option(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, &size)
            .is_err()
        {
            link.socket
                .set_socket_option(libc::SOL_SOCKET, libc::SO_RCVBUF, &size)
                .map_err(|e| link.io(e))?;
        }
        Ok(link)
    }

    /// Let the kernel deliver only data frames with these standard ids to this socket
    /// (a CAN_RAW_FILTER, as a board's acceptance filter): the plant node asks for its
    /// node's actuator frames, so the other traffic on a busy bus never wakes it.
    pub fn accept_only(&mut self, ids: &[embedded_can::StandardId]) -> Result<(), LinkError> {
        use socketcan::id::{CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_SFF_MASK};
        use socketcan::SocketOptions;
        let filters: Vec<socketcan::CanFilter> = ids
            .iter()
            .map(|id| {
                socketcan::CanFilter::new(
                    u32::from(id.as_raw()),
                    CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG,
                )
            })
            .collect();
        self.socket.set_filters(&filters).map_err(|e| self.io(e))
    }

    fn io(&self, source: std::io::Error) -> LinkError {
        LinkError::Io {
            interface: self.interface.clone(),
            source,
        }
    }
}

impl CanLink for SocketLink {
    fn send(&mut self, frame: &RawFrame) -> Result<(), LinkError> {
        use socketcan::Socket;
        let Some(out) = socketcan::CanFrame::new(frame.id(), frame.data()) else {
            return Err(LinkError::Bus(format!("frame {frame:?} cannot be sent")));
        };
        self.socket.write_frame_insist(&out).map_err(|e| self.io(e))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RawFrame>, LinkError> {
        use socketcan::Socket;
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let wait = left.max(Duration::from_micros(10));
            if self
                .read_timeout
                .is_none_or(|t| t.abs_diff(wait) > READ_TIMEOUT_SLACK)
            {
                self.socket.set_read_timeout(wait).map_err(|e| self.io(e))?;
                self.read_timeout = Some(wait);
            }
            match self.socket.read_frame() {
                Ok(socketcan::CanFrame::Data(f)) => return Ok(Some(RawFrame::from_frame(&f))),
                Ok(_) => continue,
                // The read timed out, perhaps on a timeout a little shorter than this
                // wait's: the deadline decides.
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    continue
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.io(e)),
            }
        }
    }
}

/// The host's monotonic clock for the firmware node (`fw-sim`, tests).
#[derive(Clone, Copy, Debug)]
pub struct StdClock {
    start: Instant,
}

impl Default for StdClock {
    fn default() -> Self {
        Self {
            start: Instant::now(),
        }
    }
}

impl neurocan_firmware::node::Clock for StdClock {
    fn now_us(&self) -> u64 {
        self.start.elapsed().as_micros().min(u128::from(u64::MAX)) as u64
    }
}
