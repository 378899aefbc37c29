//! `cargo xtask`: every CI step and the main job as one command each.
fn main() {}
