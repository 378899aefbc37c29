//! Fixed-size neural networks built from NeuroCAN model files.
//!
//! A network type fixes its sizes as const generics and refuses a model file whose kind or
//! sizes differ from its own. Once built, inference never fails and never panics; the
//! online learners (perceptron, linear neuron, competitive layer, SOM, growing neural gas)
//! learn on the device with the same guarantee, and skip inputs that are not finite.
//!
//! - [`mlp`]: the thesis' two-layer perceptron.
//! - The lecture's family: [`perceptron`] (Rosenblatt), [`linear`] (LMS neuron and the
//!   online signal predictor), [`rbf`], [`esn`] (echo state network), [`competitive`]
//!   (winner-take-all), [`som`] (Kohonen), [`gng`] (growing neural gas).
//! - [`replay`]: golden sequences through any of them, compared bit for bit.

pub mod activation;
pub mod competitive;
pub mod esn;
pub mod gng;
pub mod linear;
pub mod load;
pub mod mlp;
pub mod perceptron;
pub mod prototypes;
pub mod rbf;
pub mod replay;
pub mod som;

#[cfg(feature = "micromath")]
pub use activation::Fast;
pub use activation::{DefaultKernel, Exact, Kernel, Minimax, Rational};
pub use competitive::Competitive;
pub use esn::EchoState;
pub use gng::Gng;
pub use linear::{LinearNeuron, OnlinePredictor};
pub use load::{InputMap, OutputMap};
pub use mlp::{Forward, HiddenActivation, Mlp, MlpError, Trainable};
pub use perceptron::Perceptron;
pub use rbf::Rbf;
pub use som::Som;
