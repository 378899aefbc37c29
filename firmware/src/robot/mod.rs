//! Robot neurocontrollers on the firmware: what a robot-arm node runs, fixed-size and
//! heap-free like the rest of the crate.
//!
//! - [`dmp`]: dynamic movement primitives (discrete, and rhythmic with a discrete start)
//!   rolled out from a `movement-primitive` model file, with phase stopping, position
//!   coupling and goal filtering.
//! - [`differential_ik`]: the differential inverse-statics net `(q_i, x_i, x_{i+1}) → q_{i+1}`
//!   and its on-device adaptation (one back-propagation step per move).
//! - [`reaching`]: the end of the robot chain on the device: a primitive's end-effector
//!   targets mapped through a learned inverse-kinematics net to joint references.
//! - [`trace`]: the scenarios the QEMU image and the host run alike, printed bit for bit.
pub mod differential_ik;
pub mod dmp;
pub mod reaching;
pub mod trace;
