//! Activation functions: minimax (the default, a fitted rational function), exact (`libm`,
//! the reference), fast (`micromath`, feature `micromath`) and rational (a continued
//! fraction).
//!
//! A [`Kernel`] is a set of activations; networks are generic over it so the same network
//! can be evaluated several ways (the benchmarks and the error tests do). [`DefaultKernel`]
//! is what `predict` and the controllers use: [`Minimax`], or `Fast` when the `fast-math`
//! feature is on.
//!
//! Two features, on purpose: `micromath` only makes `Fast` available (benchmarks and error
//! tests enable it), `fast-math` also switches [`DefaultKernel`]. Cargo unifies features
//! across a workspace build, so a dev-dependency that turned on `fast-math` would silently
//! change what every other crate's controllers compute; no crate in the root workspace, the
//! QEMU image or the board image turns it on.
//!
//! # The default: [`Minimax`]
//!
//! `tanh(x) = x·P(x²) / Q(x²)` with `P` and `Q` of degree 4 (a [9/8] odd rational function),
//! the input clamped to `±7.9`; `σ(x) = ½ + ½·tanh(x/2)`; `exp` is `libm`'s. The
//! coefficients were fitted here (iteratively reweighted least squares towards the minimax
//! fit of `tanh` on `[0, 7.9]`, then rounded to `f32`); `Q ≥ 1` on the whole range, so the
//! division never loses precision, and `P(0) = Q(0) = 1` exactly, so `tanh(x) = x` for
//! `|x| < 2⁻¹²`. Nine multiply-adds, one division, two compares and no branch: the compiler
//! vectorises it across a hidden layer on the host, and it is plain `f32` `*`, `+`, `/` in
//! a fixed order, so it gives the same bits on x86-64 and the Cortex-M4.
//!
//! **Bound** (test `minimax_tanh_is_within_its_bound_for_every_f32`, which evaluates every
//! `f32` in `[2⁻¹², 9]`, checks `tanh(x) = x` below and `tanh(−x) = −tanh(x)` for every one,
//! against `f64` `tanh`): `|Minimax::tanh(x) − tanh(x)| ≤ 3.5e-7` for every `f32` `x` (the
//! measured maximum is 3.41e-7, at `x ≈ 3.997`; beyond `±9` the output is the constant at
//! the clamp), and `|Minimax::tanh(x)| ≤ 1`. `libm`'s `tanhf` (the reference) is
//! within about 6e-8 (one ulp near 1); the 1e-6 the product allows is three times the
//! bound. On the golden nets it moves the outputs by at most 1.1e-7 of their scale from the
//! exact kernel's, about the f32 rounding of the pass itself (test
//! `fast_kernel_error_on_the_golden_nets` in `tests/tests/inference.rs`).
//!
//! Cost: 30 instructions per tanh alone and 28–29 in a hidden layer on the Cortex-M4,
//! against 79 and 74 for `libm` (`cargo xtask qemu`), and a few ns per unit on the host,
//! where [`Mlp`](crate::nn::mlp::Mlp)'s forward pass evaluates four hidden units side by side so
//! that the compiler vectorises this kernel across them (`cargo xtask bench` has the
//! figures).
//!
//! # `Fast` and [`Rational`]
//!
//! The fast kernel computes `tanh(x) = 1 - 2 / (exp(2x) + 1)` (input clamped to ±9) and
//! `σ(x) = 1 / (1 + exp(-x))` (clamped to ±80) with micromath's `exp`: a range reduction to
//! `2^n · e^f` and a 4-term Taylor series for `e^f`, `|f| < ln 2`. micromath's `exp` spends
//! four divisions on its series, so `Fast` is *slower* than `Exact` on the Cortex-M4 (82
//! against 79 instructions per tanh) and a thousand times less accurate than [`Minimax`]:
//! `fast-math` still selects it, as the feature was specified. [`Rational`] is a continued
//! fraction clamped at `±4.97`: cheap, but 9.6e-5 off near the clamp.
//!
//! Measured against [`Exact`], on grids of step 1e-4 (1e-5 on `[-2, 2]`), by the tests
//! below (`cargo test -p neurocan-firmware --features micromath --lib activation --
//! --nocapture` prints them):
//!
//! | function | range | max abs error | where |
//! | --- | --- | --- | --- |
//! | fast tanh | `[-10, 10]` (beyond, both are ±1 to 1e-6) | 1.06e-3 | `|x| ≈ 0.347` (`2x = ±ln 2`) |
//! | fast sigmoid | `[-20, 20]` | 5.3e-4 | `x ≈ ±0.693` |
//! | fast exp (relative) | `[-20, 20]` | 2.4e-3 | |
//! | [`Rational`] tanh | `[-20, 20]` | 9.6e-5 | `|x| ≈ 4.97` (the clamp) |
//! | [`Rational`] tanh | `[-2, 2]` | 1.8e-7 | |
//! | [`Rational`] sigmoid | `[-20, 20]` | 4.8e-5 | |
//!
//! The fast kernel's error is largest just where hidden units are most sensitive (small
//! `|z|`), so it does not average away: on the two golden nets (`tests/golden/`,
//! trained-like weights, 10,000 inputs inside the envelope) it moves the outputs by up to
//! 1.4e-4 (5-40-2) and 2.4e-4 (5-20-1) of the output's magnitude scale `|s'|·‖W2_k‖₁` (test
//! `fast_kernel_error_on_the_golden_nets` in `tests/tests/inference.rs`). The tests assert
//! 1.2e-3 (tanh), 6e-4 (sigmoid) and 2.5e-3 (exp, relative).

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
/// bit-identical on every target because `libm` is plain Rust): the reference the other
/// kernels are measured against, and the kernel of the `*.vectors` golden files.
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
/// and 10 times more accurate than `Fast`, but 9.6e-5 off near its clamp, where
/// [`Minimax`] is within 3.5e-7 (see the module doc). `exp` is `libm`'s.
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

/// The default activations: `tanh` as a fitted odd rational function (see the module doc
/// for its bound, its cost and why its bits are the same on every target), `σ` through it,
/// `exp` from `libm`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Minimax;

impl Minimax {
    /// Where the input is clamped: beyond, `tanh` is within 2.8e-7 of ±1.
    pub const CLAMP: f32 = 7.9;
    /// `P(t)`, lowest degree first.
    const P: [f32; 5] = [
        1.0,
        0.134_444_55,
        0.003_571_699_6,
        2.190_347e-5,
        1.525_974_5e-8,
    ];
    /// `Q(t)`, lowest degree first.
    const Q: [f32; 5] = [
        1.0,
        0.467_777_76,
        0.026_164_427,
        3.411_748_6e-4,
        8.530_576_6e-7,
    ];
}

impl Kernel for Minimax {
    #[inline]
    fn tanh(x: f32) -> f32 {
        // NaN stays NaN (as with `libm`), so a controller sees a non-finite output.
        let x = x.clamp(-Self::CLAMP, Self::CLAMP);
        let t = x * x;
        let [p0, p1, p2, p3, p4] = Self::P;
        let [q0, q1, q2, q3, q4] = Self::Q;
        let p = (((p4 * t + p3) * t + p2) * t + p1) * t + p0;
        let q = (((q4 * t + q3) * t + q2) * t + q1) * t + q0;
        x * p / q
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
pub type DefaultKernel = Minimax;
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

#[cfg(test)]
mod minimax_tests {
    extern crate std;
    use super::*;

    /// Every `f32` in `[2⁻¹², 9]` against `f64` `tanh`, the identity below, oddness for
    /// every one, saturation beyond: the bound stated in the module doc.
    #[test]
    fn minimax_tanh_is_within_its_bound_for_every_f32() {
        const BOUND: f64 = 3.5e-7;
        let (lo, hi) = (2f32.powi(-12).to_bits(), 9f32.to_bits());
        let mut worst = (0.0f64, 0.0f32);
        let mut odd_failures = 0u32;
        for bits in lo..=hi {
            let x = f32::from_bits(bits);
            let y = Minimax::tanh(x);
            let e = (f64::from(y) - libm::tanh(f64::from(x))).abs();
            if e > worst.0 {
                worst = (e, x);
            }
            odd_failures += u32::from(Minimax::tanh(-x).to_bits() != (-y).to_bits());
            assert!(y.abs() <= 1.0, "|tanh({x})| = {y} exceeds 1");
        }
        std::println!(
            "minimax tanh: max abs error {:.3e} at {} over every f32 in [2^-12, 9]",
            worst.0,
            worst.1
        );
        assert!(worst.0 <= BOUND, "error {} at {}", worst.0, worst.1);
        assert_eq!(odd_failures, 0, "tanh(-x) != -tanh(x)");
        // Below 2^-12, P(x²) and Q(x²) round to 1: the kernel is the identity there, and
        // |x - tanh(x)| < x³/3 < 2e-11. Checked on every 97th f32 and the ends.
        for bits in (0..lo).step_by(97).chain([lo - 1, 1, 0]) {
            let x = f32::from_bits(bits);
            assert_eq!(Minimax::tanh(x).to_bits(), x.to_bits(), "tanh({x})");
            assert_eq!(Minimax::tanh(-x).to_bits(), (-x).to_bits(), "tanh(-{x})");
        }
        // Beyond 9 the output is the clamp's, and f64 tanh is 1 to 3e-8.
        let top = Minimax::tanh(9.0);
        for x in [9.5f32, 20.0, 1e3, 1e30, f32::MAX, f32::INFINITY] {
            assert_eq!(Minimax::tanh(x), top, "tanh({x})");
            assert_eq!(Minimax::tanh(-x), -top, "tanh(-{x})");
            assert!((f64::from(top) - libm::tanh(f64::from(x))).abs() <= BOUND);
        }
        assert!(Minimax::tanh(f32::NAN).is_nan());
    }

    #[test]
    fn minimax_sigmoid_follows_from_tanh() {
        let mut worst = 0.0f64;
        for i in 0..=400_000 {
            let x = -20.0 + i as f32 * 1e-4;
            let exact = 1.0 / (1.0 + libm::exp(-f64::from(x)));
            worst = worst.max((f64::from(Minimax::sigmoid(x)) - exact).abs());
        }
        std::println!("minimax sigmoid: max abs error {worst:.3e} over [-20, 20]");
        assert!(worst < 2.5e-7, "sigmoid error {worst}");
    }
}
