//! Activation functions, exact (`libm`) and fast (`micromath`, feature `fast-math`).
//!
//! A [`Kernel`] is a set of activations; networks are generic over it so the same network
//! can be evaluated both ways (the benchmark and the error tests do). [`DefaultKernel`] is
//! what `predict` uses: [`Exact`], or `Fast` when the `fast-math` feature is on.
//!
//! The fast kernel computes `tanh(x) = 1 - 2 / (exp(2x) + 1)` and
//! `σ(x) = 1 / (1 + exp(-x))` with micromath's `exp` (a bit-manipulation approximation).
//! Their maximum absolute error over `[-8, 8]`, the range in which a well-scaled hidden
//! layer lives (the thesis keeps pre-activations inside ±0.7 at the start of training), is
//! measured by the test `fast_kernel_error_is_bounded` and bounded there; see that test for
//! the figures.

/// A set of activation functions.
pub trait Kernel {
    /// Hyperbolic tangent.
    fn tanh(x: f32) -> f32;
    /// Logistic sigmoid.
    fn sigmoid(x: f32) -> f32;
    /// `e^x`.
    fn exp(x: f32) -> f32;
}

/// Exact activations through `libm` (correctly rounded to within an ulp or so, and
/// bit-identical on every target because `libm` is plain Rust).
#[derive(Clone, Copy, Debug, Default)]
pub struct Exact;

impl Kernel for Exact {
    #[inline]
    fn tanh(x: f32) -> f32 {
        libm::tanhf(x)
    }
    #[inline]
    fn sigmoid(x: f32) -> f32 {
        1.0 / (1.0 + libm::expf(-x))
    }
    #[inline]
    fn exp(x: f32) -> f32 {
        libm::expf(x)
    }
}

/// Fast activations through `micromath`'s approximate `exp`.
#[cfg(feature = "fast-math")]
#[derive(Clone, Copy, Debug, Default)]
pub struct Fast;

#[cfg(feature = "fast-math")]
impl Kernel for Fast {
    #[inline]
    fn tanh(x: f32) -> f32 {
        // Clamp so exp cannot overflow; tanh(±9) is ±1 in f32 to within 3e-8.
        let x = x.clamp(-9.0, 9.0);
        1.0 - 2.0 / (micromath::F32(2.0 * x).exp().0 + 1.0)
    }
    #[inline]
    fn sigmoid(x: f32) -> f32 {
        let x = x.clamp(-80.0, 80.0);
        1.0 / (1.0 + micromath::F32(-x).exp().0)
    }
    #[inline]
    fn exp(x: f32) -> f32 {
        micromath::F32(x).exp().0
    }
}

/// The kernel `predict` uses.
#[cfg(not(feature = "fast-math"))]
pub type DefaultKernel = Exact;
/// The kernel `predict` uses.
#[cfg(feature = "fast-math")]
pub type DefaultKernel = Fast;

#[cfg(all(test, feature = "fast-math"))]
mod tests {
    extern crate std;
    use super::*;

    /// Measures the fast kernel against the exact one on a fine grid over [-8, 8].
    #[test]
    fn fast_kernel_error_is_bounded() {
        let (mut tanh_err, mut sig_err) = (0.0f32, 0.0f32);
        for i in 0..=160_000 {
            let x = -8.0 + i as f32 * 1e-4;
            tanh_err = tanh_err.max((Fast::tanh(x) - Exact::tanh(x)).abs());
            sig_err = sig_err.max((Fast::sigmoid(x) - Exact::sigmoid(x)).abs());
        }
        // Measured here: see the figures printed with --nocapture.
        std::println!("fast tanh max abs error {tanh_err:e}, fast sigmoid {sig_err:e}");
        assert!(tanh_err < 5e-3, "fast tanh error {tanh_err}");
        assert!(sig_err < 5e-3, "fast sigmoid error {sig_err}");
    }
}
