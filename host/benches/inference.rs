//! Placeholder replaced by the foundation benchmark.
fn main() {}
