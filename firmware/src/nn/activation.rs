//! Activation functions: exact (`libm`), fast (`micromath`, feature `micromath`) and
//! rational (a continued fraction, always available).
//!
//! A [`Kernel`] is a set of activations; networks are generic over it so the same network
//! can be evaluated both ways (the benchmark and the error tests do). [`DefaultKernel`] is
//! what `predict` and the controllers use: [`Exact`], or `Fast` when the `fast-math` feature
//! is on.
//!
//! Two features, on purpose: `micromath` only makes `Fast` available (benchmarks and error
//! tests enable it), `fast-math` also switches [`DefaultKernel`]. Cargo unifies features
//! across a workspace build, so a dev-dependency that turned on `fast-math` would silently
//! change what every other crate's controllers compute; no crate in the root workspace, the
//! QEMU image or the board image turns it on.
//!
//! The fast kernel computes `tanh(x) = 1 - 2 / (exp(2x) + 1)` (input clamped to ±9) and
//! `σ(x) = 1 / (1 + exp(-x))` (clamped to ±80) with micromath's `exp`: a range reduction to
//! `2^n · e^f` and a 4-term Taylor series for `e^f`, `|f| < ln 2`.
//!
//! # Measured error of the fast kernel
//!
//! Against [`Exact`], on grids of step 1e-4 (1e-5 on `[-2, 2]`), measured by the tests
//! below (`cargo test -p neurocan-firmware --features fast-math --lib activation --
//! --nocapture` prints them):
//!
//! | function | range | max abs error | where |
//! | --- | --- | --- | --- |
//! | tanh | `[-10, 10]` (beyond, both are ±1 to 1e-6) | 1.06e-3 | `|x| ≈ 0.347` (`2x = ±ln 2`) |
//! | tanh | `[-2, 2]`, where a trained hidden layer mostly works | 1.06e-3 | same |
//! | sigmoid | `[-20, 20]` | 5.3e-4 | `x ≈ ±0.693` |
//! | exp (relative) | `[-20, 20]` | 2.4e-3 | |
//! | [`Rational`] tanh | `[-20, 20]` | 9.6e-5 | `|x| ≈ 4.97` (the clamp) |
//! | [`Rational`] tanh | `[-2, 2]` | 1.8e-7 | |
//! | [`Rational`] sigmoid | `[-20, 20]` | 4.8e-5 | |
//!
//! The error is largest just where hidden units are most sensitive (small `|z|`), so it does
//! not average away: on the two golden nets (`tests/golden/`, trained-like weights, 10,000
//! inputs inside the envelope) the fast kernel moves the outputs by up to 1.4e-4 (5-40-2)
//! and 2.4e-4 (5-20-1) of the output's magnitude scale `|s'|·‖W2_k‖₁` (test
//! `fast_kernel_error_on_the_golden_nets` in `tests/tests/inference.rs`), about 2000 times
//! the f32 rounding error of the exact kernel. The tests assert 1.2e-3 (tanh), 6e-4
//! (sigmoid) and 2.5e-3 (exp, relative).
//!
//! # The fast kernel is not fast; [`Rational`] is
//!
//! micromath's `exp` spends four divisions on its series, so `Fast` is *slower* than
//! `Exact`: per tanh 18 ns against 12 ns on the x86-64 host (criterion, `host/benches/
//! inference.rs`) and 81 against 70 instructions on the Cortex-M4 (QEMU instruction count,
//! `cargo xtask qemu`). [`Rational`] (a continued fraction, one division, no library) costs
//! 5.5 ns per tanh on the host, is branch-free so the compiler vectorises it across the
//! hidden units (`Mlp<5, 40, 2>`: 169 ns against 616 ns exact), and is accurate to 9.6e-5
//! over all inputs and 1.8e-7 on `[-2, 2]`; on the golden nets it moves the outputs by at
//! most 1.3e-7 of their scale, as little as f32 rounding. The product therefore runs
//! [`Exact`]; `fast-math` still selects `Fast`, as the feature was specified. Making
//! `Rational` the default would be a one-line change here plus re-blessing the golden traces.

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

/// Fast activations through `micromath`'s approximate `exp` (feature `micromath`).
#[cfg(feature = "micromath")]
#[derive(Clone, Copy, Debug, Default)]
pub struct Fast;

#[cfg(feature = "micromath")]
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

/// Fast activations without a library: `tanh` as the 7th-order Lambert continued fraction
/// `x(135135 + 17325x² + 378x⁴ + x⁶) / (135135 + 62370x² + 3150x⁴ + 28x⁶)`, with the input
/// clamped to `±4.97` where the fraction reaches 1 (to 6e-7), and `σ(x) = (1 + tanh(x/2)) / 2`. One division and ten
/// multiply-adds, no branches but the clamps: about 3 times cheaper than [`Exact`]'s tanh
/// and 10 times more accurate than `Fast` (see the module doc). `exp` is `libm`'s.
#[derive(Clone, Copy, Debug, Default)]
pub struct Rational;

impl Kernel for Rational {
    #[inline]
    fn tanh(x: f32) -> f32 {
        let x = x.clamp(-4.97, 4.97);
        let x2 = x * x;
        let p = x * (135_135.0 + x2 * (17_325.0 + x2 * (378.0 + x2)));
        let q = 135_135.0 + x2 * (62_370.0 + x2 * (3_150.0 + x2 * 28.0));
        (p / q).clamp(-1.0, 1.0)
    }
    #[inline]
    fn sigmoid(x: f32) -> f32 {
        0.5 + 0.5 * Self::tanh(0.5 * x)
    }
    #[inline]
    fn exp(x: f32) -> f32 {
        libm::expf(x)
    }
}

/// The kernel `predict` uses.
#[cfg(not(feature = "fast-math"))]
pub type DefaultKernel = Exact;
/// The kernel `predict` uses.
#[cfg(feature = "fast-math")]
pub type DefaultKernel = Fast;

#[cfg(all(test, feature = "micromath"))]
mod tests {
    extern crate std;
    use super::*;

    /// Largest `|fast(x) - exact(x)|` on a grid of step `step` over `[lo, hi]`, and where.
    fn max_error(f: fn(f32) -> f32, g: fn(f32) -> f32, lo: f32, hi: f32, step: f32) -> (f32, f32) {
        let n = ((hi - lo) / step) as u32;
        (0..=n)
            .map(|i| lo + i as f32 * step)
            .map(|x| ((f(x) - g(x)).abs(), x))
            .fold((0.0, lo), |a, b| if b.0 > a.0 { b } else { a })
    }

    /// Measures the fast kernel against the exact one; the figures are in the module doc.
    #[test]
    fn fast_kernel_error_is_bounded() {
        let (tanh_all, at_all) = max_error(Fast::tanh, Exact::tanh, -10.0, 10.0, 1e-4);
        let (tanh_core, at_core) = max_error(Fast::tanh, Exact::tanh, -2.0, 2.0, 1e-5);
        let (sig_all, sig_at) = max_error(Fast::sigmoid, Exact::sigmoid, -20.0, 20.0, 1e-4);
        std::println!(
            "fast tanh: max abs error {tanh_all:.3e} at {at_all} over [-10, 10], \
             {tanh_core:.3e} at {at_core} over [-2, 2]; \
             fast sigmoid: {sig_all:.3e} at {sig_at} over [-20, 20]"
        );
        assert!(tanh_all < 1.2e-3, "fast tanh error {tanh_all}");
        assert!(
            tanh_core < 1.2e-3,
            "fast tanh error {tanh_core} over [-2, 2]"
        );
        assert!(sig_all < 6e-4, "fast sigmoid error {sig_all}");
        // Far outside, both saturate to the same limits; nothing is NaN for finite input.
        for x in [
            -1e30f32,
            -1e3,
            -50.0,
            50.0,
            1e3,
            1e30,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ] {
            assert!((Fast::tanh(x) - Exact::tanh(x)).abs() < 1e-6, "tanh({x})");
            assert!(
                (Fast::sigmoid(x) - Exact::sigmoid(x)).abs() < 1e-6,
                "sigmoid({x})"
            );
        }
    }

    /// micromath's `exp` on its own: relative error over the range the activations use.
    #[test]
    fn fast_exp_relative_error_is_bounded() {
        let mut worst = 0.0f32;
        for i in 0..=400_000 {
            let x = -20.0 + i as f32 * 1e-4;
            let exact = Exact::exp(x);
            worst = worst.max((Fast::exp(x) - exact).abs() / exact);
        }
        std::println!("fast exp: max relative error {worst:.3e} over [-20, 20]");
        assert!(worst < 2.5e-3, "fast exp error {worst}");
    }
}

#[cfg(test)]
mod rational_tests {
    extern crate std;
    use super::*;

    /// Measures the rational kernel against the exact one; the figures are in the module doc.
    #[test]
    fn rational_kernel_error_is_bounded() {
        let mut tanh_worst = (0.0f32, 0.0f32);
        let mut core_worst = 0.0f32;
        let mut sig_worst = 0.0f32;
        for i in 0..=400_000 {
            let x = -20.0 + i as f32 * 1e-4;
            let e = (Rational::tanh(x) - Exact::tanh(x)).abs();
            if e > tanh_worst.0 {
                tanh_worst = (e, x);
            }
            if x.abs() <= 2.0 {
                core_worst = core_worst.max(e);
            }
            sig_worst = sig_worst.max((Rational::sigmoid(x) - Exact::sigmoid(x)).abs());
        }
        std::println!(
            "rational tanh: max abs error {:.3e} at {} over [-20, 20], {core_worst:.3e} over \
             [-2, 2]; rational sigmoid: {sig_worst:.3e} over [-20, 20]",
            tanh_worst.0,
            tanh_worst.1
        );
        assert!(tanh_worst.0 < 1e-4, "rational tanh error {}", tanh_worst.0);
        assert!(
            core_worst < 1e-6,
            "rational tanh error {core_worst} over [-2, 2]"
        );
        assert!(sig_worst < 5e-5, "rational sigmoid error {sig_worst}");
        for x in [
            -1e30f32,
            -50.0,
            50.0,
            1e30,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ] {
            assert!((Rational::tanh(x) - x.signum()).abs() < 1e-6, "tanh({x})");
        }
        assert_eq!(Rational::tanh(0.0), 0.0);
        assert_eq!(Rational::tanh(-1e-3), -Rational::tanh(1e-3), "odd");
    }
}
