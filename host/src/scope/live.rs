//! The live source: a SocketCAN interface read on its own thread.
//!
//! [`Reader::open`] opens a raw CAN socket with the capture buffer `neurocan record` uses
//! ([`crate::can::CAPTURE_BUFFER`]) and kernel receive time stamps (`SO_TIMESTAMPNS`), and
//! reads it on a thread that hands `(receive time µs since the Unix epoch, frame)` pairs
//! over a bounded queue of [`QUEUE`] frames. The reader has no way to send: it holds the
//! socket only to read, so the scope can never load the bus it watches. When the view falls
//! behind and the queue is full, the reader drops the frame and counts it
//! ([`Reader::take_dropped`]); the scope shows that count. Frames the kernel dropped because
//! the socket buffer was full are not measured: socketcan 3.6 does not hand out the
//! `SO_RXQ_OVFL` count (it reads only time stamp control messages) and the host crate has no
//! unsafe code to call `recvmsg` itself. A gap in the sensor sequence numbers
//! ([`super::model::Tally::seq_skipped`]) shows such losses for the control loop's frames.
//!
//! Time stamps are the kernel's, the same clock `candump -L` writes, so a `candump -L`
//! capture taken beside the scope replays to the same latencies.
//!
//! # What is tested where
//!
//! The build machine's kernel has no CAN, so `cargo test` runs the reader thread on the
//! in-process bus ([`Reader::spawn`] with an endpoint) and everything after it (scope, keys,
//! view, snapshot, replay) sans-IO. Not run yet, and what a test in the vcan guest of
//! `cargo xtask hil` would add: [`Reader::open`] itself (the socket options, kernel
//! `SO_TIMESTAMPNS` stamps, a read timeout that lets the thread stop); `neurocan scope -i
//! vcan0` under `tmux` against `fw-sim` and a lockstep and a 100 Hz real-time `neurocan
//! plant`, the captured pane checked for the law, non-zero traces and the counters; the `s`
//! key's PNG decoding; a `neurocan record` capture taken beside it replayed
//! (`neurocan scope --log … --headless`) to the same `SCOPE` line as the live run's
//! (`--headless --duration`); and the reader-queue drops at 100 Hz and with `cangen` at
//! 80 % bus load.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

use neurocan_shared::can::RawFrame;

use crate::can::LinkError;

/// Frames the reader queues for the view before it drops one.
pub const QUEUE: usize = 1 << 16;

/// How long one read waits, so the thread sees a stop request.
const READ_WAIT: Duration = Duration::from_millis(100);

/// A receive time stamp in µs since the Unix epoch (0 before it).
pub fn epoch_micros(t: SystemTime) -> u64 {
    t.duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros().min(u128::from(u64::MAX)) as u64)
}

/// Hand one frame to the queue, or count it dropped. Returns false once the receiving end
/// is gone.
fn hand_over(tx: &SyncSender<(u64, RawFrame)>, dropped: &AtomicU64, item: (u64, RawFrame)) -> bool {
    match tx.try_send(item) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            dropped.fetch_add(1, Ordering::Relaxed);
            true
        }
        Err(TrySendError::Disconnected(_)) => false,
    }
}

/// The reading thread and its queue.
pub struct Reader {
    rx: Receiver<(u64, RawFrame)>,
    dropped: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<(), LinkError>>>,
}

impl Reader {
    /// Open `interface` and start reading it.
    pub fn open(interface: &str) -> Result<Self, LinkError> {
        use socketcan::{Socket, SocketOptions};
        let name = interface.to_owned();
        let io = move |source| LinkError::Io {
            interface: name.clone(),
            source,
        };
        let socket = socketcan::CanSocket::open(interface).map_err(|source| LinkError::Open {
            interface: interface.to_owned(),
            source,
        })?;
        let size = crate::can::CAPTURE_BUFFER;
        if socket
            .set_socket_option(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, &size)
            .is_err()
        {
            socket
                .set_socket_option(libc::SOL_SOCKET, libc::SO_RCVBUF, &size)
                .map_err(&io)?;
        }
        socket.set_recv_timestamp(true).map_err(&io)?;
        socket.set_read_timeout(READ_WAIT).map_err(&io)?;
        Ok(Self::spawn(move || {
            match socket.read_frame_with_timestamp() {
                Ok((socketcan::CanFrame::Data(f), at)) => {
                    Ok(Some((epoch_micros(at), RawFrame::from_frame(&f))))
                }
                Ok(_) => Ok(None),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    Ok(None)
                }
                Err(e) => Err(io(e)),
            }
        }))
    }

    /// Read with `read` on a thread (what [`Reader::open`] does with a socket; a test
    /// passes an in-process bus endpoint). `read` returns the next frame with its receive
    /// time, or `None` after waiting a while (at most a tenth of a second or so, so the
    /// thread sees a stop request).
    pub fn spawn(
        mut read: impl FnMut() -> Result<Option<(u64, RawFrame)>, LinkError> + Send + 'static,
    ) -> Self {
        let (tx, rx) = mpsc::sync_channel(QUEUE);
        let dropped = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (d, s) = (dropped.clone(), stop.clone());
        let handle = std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                if let Some(item) = read()? {
                    if !hand_over(&tx, &d, item) {
                        return Ok(());
                    }
                }
            }
            Ok(())
        });
        Self {
            rx,
            dropped,
            stop,
            handle: Some(handle),
        }
    }

    /// Up to `max` queued frames, without waiting.
    pub fn drain(&mut self, max: usize) -> Vec<(u64, RawFrame)> {
        self.rx.try_iter().take(max).collect()
    }

    /// Frames dropped since the last call.
    pub fn take_dropped(&self) -> u64 {
        self.dropped.swap(0, Ordering::Relaxed)
    }

    /// If the thread has ended (a read error), why.
    pub fn failure(&mut self) -> Option<LinkError> {
        if !self.handle.as_ref().is_some_and(JoinHandle::is_finished) {
            return None;
        }
        match self.handle.take()?.join() {
            Ok(Ok(())) => None,
            Ok(Err(e)) => Some(e),
            Err(_) => Some(LinkError::Bus("the reader thread panicked".into())),
        }
    }
}

impl Drop for Reader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(handle) = self.handle.take() {
            let _ = handle.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::{Frame, StandardId};

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_blocking() {
        let (tx, rx) = mpsc::sync_channel(2);
        let dropped = AtomicU64::new(0);
        let f = RawFrame::new(StandardId::new(0x21).unwrap(), &[0; 8]).unwrap();
        for t in 0..5 {
            assert!(hand_over(&tx, &dropped, (t, f)));
        }
        assert_eq!(dropped.load(Ordering::Relaxed), 3);
        assert_eq!(rx.try_iter().map(|(t, _)| t).collect::<Vec<_>>(), [0, 1]);
        drop(rx);
        assert!(!hand_over(&tx, &dropped, (9, f)));
    }

    #[test]
    fn time_stamps_are_micros_since_the_epoch() {
        let t = SystemTime::UNIX_EPOCH + Duration::from_micros(1_700_000_000_123_456);
        assert_eq!(epoch_micros(t), 1_700_000_000_123_456);
        assert_eq!(
            epoch_micros(SystemTime::UNIX_EPOCH - Duration::from_secs(1)),
            0
        );
    }

    /// The live path with the in-process bus in place of the socket: a 100 Hz real-time
    /// loop read by the reader thread, fed to a scope as `neurocan scope` does, then the
    /// scope's frames written as a candump log and plotted back.
    #[test]
    fn a_real_time_loop_read_live_replays_to_the_same_figures() {
        use crate::can::bus::Bus;
        use crate::can::sim::spawn_node;
        use crate::can::tools::{self, PlantOptions};
        use crate::can::CanLink;
        use crate::scope::figures::{self, Traces};
        use crate::scope::{Scope, ScopeConfig};
        use neurocan_firmware::node::NodeConfig;
        use neurocan_shared::can::{ControllerId, ModeCommand, NodeId};
        use neurocan_shared::plant::{FurutaPendulum, Integrator};

        let bus = Bus::new(11);
        let node = NodeId::new(1).unwrap();
        let thread = spawn_node(bus.endpoint(), NodeConfig::new(node)).unwrap();
        let mut watch = bus.endpoint();
        let mut reader = Reader::spawn(move || {
            Ok(watch
                .recv(Duration::from_millis(50))?
                .map(|f| (epoch_micros(SystemTime::now()), f)))
        });
        let mut host = bus.endpoint();
        let steps = 100;
        let run = (|| {
            tools::mode(&mut host, node, ModeCommand::Arm)?;
            tools::mode(&mut host, node, ModeCommand::Run(ControllerId::Pd))?;
            let options = PlantOptions {
                steps,
                lockstep: false,
                ..PlantOptions::default()
            };
            let plant = FurutaPendulum::new(neurocan_firmware::twin::PLANT).unwrap();
            let run = tools::run_plant(
                &mut host,
                node,
                &plant,
                &Integrator::DEFAULT,
                &options,
                |_, _, _| {},
            )?;
            tools::mode(&mut host, node, ModeCommand::Stop)?;
            Ok::<_, tools::ToolError>(run)
        })();
        thread.stop();
        let run = run.unwrap();
        std::thread::sleep(Duration::from_millis(300));
        let mut scope = Scope::new(ScopeConfig::new(node, Some(60_000_000)));
        for (t, f) in reader.drain(usize::MAX) {
            scope.feed(t, &f);
        }
        scope.note_dropped(reader.take_dropped());
        assert!(reader.failure().is_none());
        drop(reader);
        // Every sensor frame of the run seen once, nothing dropped or skipped.
        let sum = scope.summary();
        assert_eq!(sum.samples, steps as usize);
        assert_eq!(scope.tally().dropped, 0);
        assert_eq!(scope.tally().seq_skipped, 0);
        // Every answer the plant took in its period, the scope saw, with the same torque.
        let fresh: Vec<usize> = (0..steps as usize)
            .filter(|&k| run.commands[k].seq == k as u8 && k >= run.lost as usize)
            .collect();
        assert!(sum.answered >= run.latencies.len(), "{sum:?}");
        for &k in &fresh {
            if let Some(a) = scope.samples()[k].answer {
                assert_eq!(a.torque, run.commands[k].torque, "step {k}");
            }
        }
        let lat = sum.latency.unwrap();
        let mut plant_side: Vec<u64> = run.latencies.iter().map(|d| d.as_micros() as u64).collect();
        let plant_side = crate::scope::model::Latency::of(&mut plant_side);
        eprintln!(
            "scope latency {lat:?}; plant-side {plant_side:?}; lost {}",
            run.lost
        );
        // The scope's frames as a candump log, plotted: the same figures.
        let dir = std::env::temp_dir().join(format!("neurocan-live-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("live.log");
        figures::write_log(&log, scope.frames(), "vcan0").unwrap();
        let replayed = figures::plot_log(&log, &dir.join("live.png"), scope.config()).unwrap();
        assert_eq!(replayed.summary(), sum);
        // (Compared as text: the reference is NaN, no reference was sent, and NaN ≠ NaN.)
        assert_eq!(
            format!("{:?}", Traces::of(&replayed, None)),
            format!("{:?}", Traces::of(&scope, None))
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_interface_that_does_not_exist_is_named_in_the_error() {
        match Reader::open("nosuchcan9") {
            Err(e) => assert!(e.to_string().contains("nosuchcan9"), "{e}"),
            Ok(_) => panic!("opened an interface that does not exist"),
        }
    }
}
