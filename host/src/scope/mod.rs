//! `neurocan scope` and `neurocan plot`: a node's control loop as a bus shows it, live on a
//! SocketCAN interface or from a `candump -L` log.
//!
//! The scope is sans-IO: [`model::Scope`] is fed `(time, frame)` pairs and holds what the
//! view shows (the traces of the window, the law and its CRCs, the node's counters, latency
//! and deadline misses, the frames the reader could not keep up with).
//!
//! Rule every caller relies on: time is the frame's receive stamp in microseconds (the
//! kernel's receive time stamp live, candump's stamp from a log: the same clock and the same
//! resolution), never the scope's own clock, so a log of the frames a live scope saw gives
//! the same figures.

pub mod model;

pub use model::{Scope, ScopeConfig, Summary};
