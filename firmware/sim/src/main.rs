//! `fw-sim`: the firmware node on a host SocketCAN interface.
fn main() {}
