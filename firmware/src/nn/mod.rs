//! Fixed-size neural networks built from NeuroCAN model files.
//!
//! A network type fixes its sizes as const generics and refuses a model file whose kind or
//! sizes differ from its own. Once built, inference never fails and never panics.

pub mod activation;
pub mod mlp;

#[cfg(feature = "micromath")]
pub use activation::Fast;
pub use activation::{DefaultKernel, Exact, Kernel, Rational};
pub use mlp::{Forward, HiddenActivation, Mlp, MlpError, Trainable};
