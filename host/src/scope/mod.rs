//! `neurocan scope` and `neurocan plot`: a node's control loop as a bus shows it, live on a
//! SocketCAN interface or from a `candump -L` log.
//!
//! The scope is sans-IO: [`model::Scope`] is fed `(time, frame)` pairs and holds what the
//! view shows (the traces of the window, the law and its CRCs, the node's counters, latency
//! and deadline misses, the frames the reader could not keep up with). The sources only feed
//! it: [`live`] reads a SocketCAN interface (read-only: it has no way to send), [`replay`]
//! walks a log at real or chosen speed. [`app`] turns keys into pause, zoom, node and
//! snapshot; [`view`] draws an [`app::App`] with ratatui; [`figures`] draws a scope's traces
//! as the report's figures (through [`crate::report::plot`]) and writes the snapshot files.
//!
//! Rule every caller relies on: time is the frame's receive stamp in microseconds (the
//! kernel's receive time stamp live, candump's stamp from a log: the same clock and the same
//! resolution), never the scope's own clock, so a `candump -L` capture of what a live scope
//! saw gives the same figures when plotted or replayed.

pub mod app;
pub mod figures;
pub mod live;
pub mod model;
pub mod replay;
pub mod view;

pub use app::App;
pub use model::{Scope, ScopeConfig, Summary};
