//! `fw-sim`: the firmware node (`neurocan_firmware::node`, the very code the board runs) on a
//! host SocketCAN interface such as `vcan0`.
//!
//! The socket is read with a 1 ms timeout, which is the node's timer resolution here: each
//! `poll` reads every pending frame, then runs the watchdog, ISO-TP timeout, telemetry and
//! heartbeat timers. Error frames from the kernel (bus-off, controller problems) reach the
//! node as driver errors with their bus state.
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Parser;
use embedded_can::Frame;
use neurocan_firmware::node::{BusState, CanFault, Clock, Node, NodeConfig};
use neurocan_shared::can::NodeId;
use socketcan::{CanError, CanSocket, Socket, SocketOptions};

/// Run the NeuroCAN firmware node on a SocketCAN interface.
#[derive(Debug, Parser)]
#[command(name = "fw-sim", version, about)]
struct Args {
    /// The CAN interface, e.g. vcan0.
    interface: String,
    /// The node id (0..=15).
    #[arg(long, default_value_t = 1)]
    node: u8,
    /// Control periods without a sensor frame before the watchdog trips.
    #[arg(long, default_value_t = 5)]
    watchdog_periods: u32,
    /// Telemetry period in milliseconds.
    #[arg(long, default_value_t = 100)]
    telemetry_ms: u32,
    /// Stop after this many seconds (default: run until killed).
    #[arg(long)]
    seconds: Option<f64>,
}

/// A `CanSocket` as a non-blocking `embedded_can` driver with a 1 ms receive wait.
struct SimCan {
    socket: CanSocket,
}

/// A SocketCAN error with the bus state it implies.
#[derive(Debug)]
struct SimError(socketcan::Error);

impl embedded_can::Error for SimError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::Error::kind(&self.0)
    }
}

impl CanFault for SimError {
    fn bus_state(&self) -> Option<BusState> {
        match &self.0 {
            socketcan::Error::Can(CanError::BusOff) => Some(BusState::BusOff),
            socketcan::Error::Can(CanError::ControllerProblem(_)) => Some(BusState::ErrorPassive),
            socketcan::Error::Can(CanError::Restarted) => Some(BusState::ErrorActive),
            _ => None,
        }
    }
}

impl embedded_can::nb::Can for SimCan {
    type Frame = socketcan::CanFrame;
    type Error = SimError;

    fn transmit(&mut self, frame: &Self::Frame) -> nb::Result<Option<Self::Frame>, SimError> {
        match self.socket.write_frame(frame) {
            Ok(()) => Ok(None),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Err(nb::Error::WouldBlock),
            Err(e) => Err(nb::Error::Other(SimError(e.into()))),
        }
    }

    fn receive(&mut self) -> nb::Result<Self::Frame, SimError> {
        match self.socket.read_frame() {
            Ok(socketcan::CanFrame::Error(e)) => {
                Err(nb::Error::Other(SimError(e.into_error().into())))
            }
            Ok(frame) if frame.is_data_frame() => Ok(frame),
            Ok(_) => Err(nb::Error::WouldBlock),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                Err(nb::Error::WouldBlock)
            }
            Err(e) => Err(nb::Error::Other(SimError(e.into()))),
        }
    }
}

struct HostClock(Instant);

impl Clock for HostClock {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros().min(u128::from(u64::MAX)) as u64
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    let Some(node_id) = NodeId::new(args.node) else {
        bail!("--node {}: node ids are 0..=15", args.node);
    };
    let socket = CanSocket::open(&args.interface)
        .with_context(|| format!("cannot open CAN interface {}", args.interface))?;
    socket
        .set_read_timeout(Duration::from_millis(1))
        .context("cannot set the socket read timeout")?;
    socket
        .set_error_filter_accept_all()
        .context("cannot enable error frames")?;
    let mut config = NodeConfig::new(node_id);
    config.watchdog_periods = args.watchdog_periods;
    config.telemetry_period_us = args.telemetry_ms.saturating_mul(1000);
    let mut node: Node<SimCan, HostClock> =
        Node::new(SimCan { socket }, HostClock(Instant::now()), config)
            .map_err(|e| anyhow::anyhow!("node configuration: {e}"))?;
    eprintln!(
        "fw-sim: {node_id} on {} (watchdog {} µs)",
        args.interface,
        config.watchdog_us()
    );
    let start = Instant::now();
    loop {
        node.poll();
        if args
            .seconds
            .is_some_and(|s| start.elapsed().as_secs_f64() >= s)
        {
            return Ok(());
        }
    }
}
