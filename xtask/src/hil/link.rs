//! The serial line between the Linux guest's `ttyS1` and the Cortex-M4's UART 0: two Unix
//! sockets xtask listens on (each QEMU connects to one as a client), and a thread per
//! direction that copies bytes, counts them and, while the guest asks for it, damages lines.
//!
//! The damage hits the first data digit (position 5) of every [`FAULT_EVERY`]-th sensor
//! line (`t021…`, towards the node) and actuator line (`t031…`, towards the guest) of node
//! 1 ([`Damage`]): towards the node the byte is dropped, and a frame line missing a byte
//! never parses (`neurocan_shared::can::slcan`'s contract); towards the guest it is replaced
//! by a byte that is no hex digit, because the guest's parser, Linux 6.1's `slcan` line
//! discipline, does not check a line's length: it reads the missing digit from what the
//! previous line left in its buffer, so a line one byte short arrives as a *changed* frame
//! (seen: an actuator frame shifted by one digit, whose shifted sequence byte still matched
//! at sequence 0, gave the plant a torque of −9.9e19). Either way each damaged line is one
//! lost frame, never a changed one: the node must count exactly one refused line per
//! damaged sensor line, and a lockstep run must still end with the very same torques (the
//! plant resends, the node answers a resend without a second step).
//!
//! Bytes are copied as they come (no line buffering), and a direction whose reader stops
//! stops reading too: backpressure reaches the emulated UARTs, nothing is dropped by the link
//! itself.
use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

/// Every this many sensor (or actuator) lines, one is damaged while faults are on.
pub const FAULT_EVERY: u64 = 10;
/// The position of the damaged byte: the first data digit of a standard frame line.
const DAMAGED_AT: usize = 5;
/// What a damaged line's byte at [`DAMAGED_AT`] becomes: no hex digit, so every SLCAN
/// parser refuses the line.
const NOT_HEX: u8 = b'x';

/// How one direction damages a line (see the module doc for why they differ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Damage {
    /// The byte is dropped: the line is one byte short.
    Drop,
    /// The byte is replaced by [`NOT_HEX`]: the line keeps its length.
    Replace,
}
const CR: u8 = b'\r';
const BEL: u8 = 0x07;

/// What went one way.
#[derive(Clone, Debug, Default)]
pub struct Traffic {
    /// Bytes received from the sender.
    pub bytes: u64,
    /// Lines starting with `t`, `T`, `r` or `R`.
    pub frame_lines: u64,
    /// Lines starting with this direction's marker: `T` towards the node (the burst's
    /// extended frames), `Z` towards the guest (the node's answers to them, sent as it takes
    /// each one).
    pub marked_lines: u64,
    /// When the first marked line began.
    pub first_marked: Option<Instant>,
    /// When the last marked line began.
    pub last_marked: Option<Instant>,
    /// Lines of the damage target seen while faults were on.
    pub targeted: u64,
    /// Lines damaged (one byte dropped or replaced).
    pub damaged: u64,
    /// Every byte passed on, in order (kept for the direction towards the node only).
    pub recording: Vec<u8>,
    /// `(seconds since the link started, bytes so far)`, every 100 ms while bytes flow.
    pub timeline: Vec<(f64, u64)>,
}

/// One direction's line tracking.
struct Pump {
    target: [u8; 4],
    marker: u8,
    damage: Damage,
    position: usize,
    prefix: [u8; 4],
    drop_this_line: bool,
}

impl Pump {
    /// Copy `input` to `output`, with the damage rule applied.
    fn process(&mut self, input: &[u8], faults: bool, traffic: &mut Traffic, output: &mut Vec<u8>) {
        for &byte in input {
            traffic.bytes += 1;
            if byte == CR || byte == BEL {
                self.position = 0;
                self.drop_this_line = false;
                output.push(byte);
                continue;
            }
            if self.position == 0 {
                if matches!(byte, b't' | b'T' | b'r' | b'R') {
                    traffic.frame_lines += 1;
                }
                if byte == self.marker {
                    traffic.marked_lines += 1;
                    let now = Instant::now();
                    traffic.first_marked.get_or_insert(now);
                    traffic.last_marked = Some(now);
                }
            }
            if let Some(slot) = self.prefix.get_mut(self.position) {
                *slot = byte;
            }
            if self.position == self.prefix.len() && faults && self.prefix == self.target {
                traffic.targeted += 1;
                if traffic.targeted % FAULT_EVERY == 0 {
                    self.drop_this_line = true;
                    traffic.damaged += 1;
                }
            }
            let damaged = self.position == DAMAGED_AT && self.drop_this_line;
            self.position += 1;
            match (damaged, self.damage) {
                (false, _) => output.push(byte),
                (true, Damage::Drop) => {}
                (true, Damage::Replace) => output.push(NOT_HEX),
            }
        }
    }
}

/// A Unix socket a QEMU `-serial unix:PATH` connects to.
pub struct Listener {
    /// The socket's path.
    pub path: PathBuf,
    listener: UnixListener,
}

impl Listener {
    /// Listen on `path` (a socket file left by an earlier run is removed first).
    pub fn bind(path: PathBuf) -> Result<Self> {
        let _ = std::fs::remove_file(&path);
        let listener = UnixListener::bind(&path)
            .with_context(|| format!("cannot listen on {}", path.display()))?;
        listener.set_nonblocking(true)?;
        Ok(Self { path, listener })
    }

    /// The `-serial` argument that connects to it.
    pub fn serial_arg(&self) -> String {
        format!("unix:{}", self.path.display())
    }

    /// Wait up to 20 s for the connection of `what`, giving up as soon as `alive` says its
    /// process is gone.
    pub fn accept(&self, what: &str, mut alive: impl FnMut() -> Result<()>) -> Result<UnixStream> {
        let start = Instant::now();
        loop {
            match self.listener.accept() {
                Ok((stream, _)) => {
                    stream.set_nonblocking(false)?;
                    return Ok(stream);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                Err(e) => return Err(e).with_context(|| format!("accepting {what}")),
            }
            alive()?;
            if start.elapsed() > Duration::from_secs(20) {
                bail!(
                    "{what} did not connect to {} within 20 s",
                    self.path.display()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// The running link: both directions and the fault switch.
pub struct Link {
    /// While set, lines are damaged (see the module doc).
    pub faults: Arc<AtomicBool>,
    to_node: Arc<Mutex<Traffic>>,
    to_guest: Arc<Mutex<Traffic>>,
    threads: Vec<JoinHandle<()>>,
}

fn spawn_pump(
    mut from: UnixStream,
    mut to: UnixStream,
    (target, marker, damage): ([u8; 4], u8, Damage),
    record: bool,
    faults: Arc<AtomicBool>,
    traffic: Arc<Mutex<Traffic>>,
) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let mut pump = Pump {
            target,
            marker,
            damage,
            position: 0,
            prefix: [0; 4],
            drop_this_line: false,
        };
        let mut buf = [0u8; 4096];
        let mut out = Vec::with_capacity(buf.len());
        let started = Instant::now();
        let mut sampled = started;
        loop {
            let n = match from.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            out.clear();
            if let (Some(input), Ok(mut traffic)) = (buf.get(..n), traffic.lock()) {
                pump.process(
                    input,
                    faults.load(Ordering::Relaxed),
                    &mut traffic,
                    &mut out,
                );
                if record {
                    traffic.recording.extend_from_slice(&out);
                }
                if sampled.elapsed() >= Duration::from_millis(100) {
                    sampled = Instant::now();
                    let bytes = traffic.bytes;
                    traffic
                        .timeline
                        .push((started.elapsed().as_secs_f64(), bytes));
                }
            }
            if to.write_all(&out).is_err() {
                break;
            }
        }
        let _ = to.shutdown(std::net::Shutdown::Write);
    })
}

impl Link {
    /// Start copying between the two connections.
    pub fn start(guest: UnixStream, node: UnixStream) -> Result<Self> {
        let faults = Arc::new(AtomicBool::new(false));
        let to_node = Arc::new(Mutex::new(Traffic::default()));
        let to_guest = Arc::new(Mutex::new(Traffic::default()));
        let threads = vec![
            spawn_pump(
                guest.try_clone()?,
                node.try_clone()?,
                (*b"t021", b'T', Damage::Drop),
                true,
                faults.clone(),
                to_node.clone(),
            ),
            spawn_pump(
                node,
                guest,
                (*b"t031", b'Z', Damage::Replace),
                false,
                faults.clone(),
                to_guest.clone(),
            ),
        ];
        Ok(Self {
            faults,
            to_node,
            to_guest,
            threads,
        })
    }

    /// The traffic so far: (towards the node, towards the guest).
    pub fn traffic(&self) -> (Traffic, Traffic) {
        let read = |t: &Arc<Mutex<Traffic>>| t.lock().map(|t| t.clone()).unwrap_or_default();
        (read(&self.to_node), read(&self.to_guest))
    }

    /// Wait for both directions to end (both QEMUs closed their sockets).
    pub fn join(self) {
        for thread in self.threads {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pump(target: &[u8; 4]) -> Pump {
        Pump {
            target: *target,
            marker: b'T',
            damage: Damage::Drop,
            position: 0,
            prefix: [0; 4],
            drop_this_line: false,
        }
    }

    #[test]
    fn every_tenth_target_line_loses_its_first_data_digit() {
        let mut p = pump(b"t021");
        let mut traffic = Traffic::default();
        let mut out = Vec::new();
        let line = b"t0218E803CE4F0618FC07\r";
        let other = b"t0311ff\r";
        for _ in 0..FAULT_EVERY {
            p.process(line, true, &mut traffic, &mut out);
            p.process(other, true, &mut traffic, &mut out);
        }
        assert_eq!(traffic.targeted, FAULT_EVERY);
        assert_eq!(traffic.damaged, 1);
        let expected_len = (line.len() + other.len()) * FAULT_EVERY as usize - 1;
        assert_eq!(out.len(), expected_len);
        let last = &out[out.len() - line.len() - other.len() + 1..][..line.len() - 1];
        assert_eq!(last, b"t0218803CE4F0618FC07\r".as_slice());
        assert_eq!(traffic.frame_lines, 2 * FAULT_EVERY);
        assert_eq!(traffic.bytes as usize, expected_len + 1);
    }

    #[test]
    fn towards_the_guest_the_digit_is_replaced_not_dropped() {
        let mut p = Pump {
            damage: Damage::Replace,
            ..pump(b"t031")
        };
        let mut traffic = Traffic::default();
        let mut out = Vec::new();
        let line = b"t0318AAF3ABE000000000\r";
        for _ in 0..FAULT_EVERY {
            out.clear();
            p.process(line, true, &mut traffic, &mut out);
        }
        assert_eq!(traffic.damaged, 1);
        assert_eq!(out, b"t0318xAF3ABE000000000\r".as_slice());
    }

    #[test]
    fn nothing_is_damaged_while_faults_are_off_and_lines_split_anywhere() {
        let mut p = pump(b"t021");
        let mut traffic = Traffic::default();
        let mut out = Vec::new();
        let stream: Vec<u8> = (0..30)
            .flat_map(|_| b"t0218E803CE4F0618FC07\rT123456780\r".iter().copied())
            .collect();
        for chunk in stream.chunks(7) {
            p.process(chunk, false, &mut traffic, &mut out);
        }
        assert_eq!(out, stream);
        assert_eq!((traffic.targeted, traffic.damaged), (0, 0));
        assert_eq!(traffic.marked_lines, 30);
        assert!(traffic.first_marked.is_some() && traffic.last_marked.is_some());
    }
}
