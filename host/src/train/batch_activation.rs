//! The hidden layer's activation over a whole batch, for the trainers' forward passes.
//!
//! glibc's `tanh` is a call per element (about a sixth of a Levenberg–Marquardt epoch of the
//! thesis' 5-40-2 net went to `__tanh` and `__expm1` under `perf`). Here `exp` is a
//! Cody–Waite range reduction and a degree-13 Taylor polynomial, without branches or calls,
//! so the loop over a slice vectorises; `tanh(x) = 1 − 2/(e^{2|x|} + 1)` with the sign of
//! `x`, and the logistic sigmoid `1/(1 + e^{−x})`.
//!
//! The rule a caller relies on: **absolute** error at most [`MAX_ABS_ERROR`] against the
//! exact function for every finite input (tested over a dense sweep and the edges), NaN in
//! gives NaN out, ±∞ gives the limits. The relative error near zero is not small (tanh of
//! 1e-20 comes out 0): this is for training, where weights move by far more than 1e-15,
//! not for [`ReferenceMlp::phi`](crate::reference::ReferenceMlp::phi), which stays exact.

use neurocan_shared::model::Activation;

/// The bound on `|fast − exact|` for tanh and the sigmoid: four units in the last place of
/// 1.0, the functions' largest magnitude.
pub const MAX_ABS_ERROR: f64 = 4.0 * f64::EPSILON;

/// Beyond this `|x|` both functions round to their limits in f64 (tanh(19.1) and the sigmoid
/// of 37.5 already do), and `e^{2·20}` is far from overflow.
const CLAMP: f64 = 20.0;

/// `e^x` for `|x| ≤ 2·CLAMP`, relative error a few ulp.
#[inline(always)]
fn exp_bounded(x: f64) -> f64 {
    // fdlibm's split of ln 2: `LN2_HI · n` is exact for |n| < 2^20.
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1.5·2^52: adding it rounds to an integer held in the low mantissa bits.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let shifted = x * std::f64::consts::LOG2_E + SHIFT;
    let n = shifted - SHIFT;
    // |r| ≤ ln2/2, where the Taylor remainder r¹⁴/14! is below 5e-18.
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let poly = taylor_estrin(r);
    // 2^n from n's integer bits (n two's complement in the low bits of `shifted`).
    let n_bits = shifted.to_bits().wrapping_sub(SHIFT.to_bits());
    let scale = f64::from_bits(n_bits.wrapping_add(1023) << 52);
    poly * scale
}

/// `Σ r^k/k!` for `k = 0..=13` in Estrin's scheme: a dependency chain of five multiply-adds
/// where Horner's has thirteen, so the vectorised loop is not latency-bound.
#[inline(always)]
fn taylor_estrin(r: f64) -> f64 {
    let c = &INVERSE_FACTORIALS;
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = c[0] + c[1] * r;
    let p23 = c[2] + c[3] * r;
    let p45 = c[4] + c[5] * r;
    let p67 = c[6] + c[7] * r;
    let p89 = c[8] + c[9] * r;
    let p1011 = c[10] + c[11] * r;
    let p1213 = c[12] + c[13] * r;
    let p0_3 = p01 + p23 * r2;
    let p4_7 = p45 + p67 * r2;
    let p8_11 = p89 + p1011 * r2;
    let p0_7 = p0_3 + p4_7 * r4;
    let p8_13 = p8_11 + p1213 * r4;
    p0_7 + p8_13 * r8
}

/// `1/k!` for `k = 0..=13`, the Taylor coefficients of `e^r`.
const INVERSE_FACTORIALS: [f64; 14] = {
    let mut c = [1.0; 14];
    let mut k = 1;
    while k < 14 {
        c[k] = c[k - 1] / k as f64;
        k += 1;
    }
    c
};

/// tanh with absolute error at most [`MAX_ABS_ERROR`].
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let a = x.abs().min(CLAMP);
    let t = 1.0 - 2.0 / (exp_bounded(2.0 * a) + 1.0);
    if x.is_nan() {
        x
    } else {
        t.copysign(x)
    }
}

/// The logistic sigmoid with absolute error at most [`MAX_ABS_ERROR`].
#[inline(always)]
pub fn sigmoid(x: f64) -> f64 {
    let clamped = x.clamp(-2.0 * CLAMP, 2.0 * CLAMP);
    let s = 1.0 / (1.0 + exp_bounded(-clamped));
    if x.is_nan() {
        x
    } else {
        s
    }
}

/// Replace every `z` by `φ(z)` for the hidden activation `activation` (tanh unless sigmoid,
/// as [`ReferenceMlp::phi`](crate::reference::ReferenceMlp::phi)).
pub fn activate_in_place(activation: Activation, z: &mut [f64]) {
    match activation {
        Activation::Sigmoid => z.iter_mut().for_each(|v| *v = sigmoid(*v)),
        _ => z.iter_mut().for_each(|v| *v = tanh(*v)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exact_sigmoid(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    /// Every 2^-16 step over [-45, 45] (5.9 M points, both functions' whole transition and
    /// well past the clamp), plus the edges.
    #[test]
    fn within_the_bound_of_the_exact_functions() {
        let (mut worst_tanh, mut worst_sigmoid) = (0.0f64, 0.0f64);
        let step = 1.0 / 65_536.0;
        let mut x = -45.0;
        while x <= 45.0 {
            worst_tanh = worst_tanh.max((tanh(x) - x.tanh()).abs());
            worst_sigmoid = worst_sigmoid.max((sigmoid(x) - exact_sigmoid(x)).abs());
            x += step;
        }
        for x in [
            0.0,
            -0.0,
            1e-300,
            -1e-20,
            f64::MIN_POSITIVE,
            19.0,
            19.1,
            20.0,
            37.5,
            1e300,
            -1e300,
            f64::MAX,
            f64::MIN,
        ] {
            worst_tanh = worst_tanh.max((tanh(x) - x.tanh()).abs());
            worst_sigmoid = worst_sigmoid.max((sigmoid(x) - exact_sigmoid(x)).abs());
        }
        assert!(worst_tanh <= MAX_ABS_ERROR, "tanh: {worst_tanh:e}");
        assert!(worst_sigmoid <= MAX_ABS_ERROR, "sigmoid: {worst_sigmoid:e}");
    }

    #[test]
    fn limits_signs_and_nan() {
        assert_eq!(tanh(f64::INFINITY), 1.0);
        assert_eq!(tanh(f64::NEG_INFINITY), -1.0);
        assert_eq!(sigmoid(f64::INFINITY), 1.0);
        assert!(sigmoid(f64::NEG_INFINITY) < MAX_ABS_ERROR);
        assert!(tanh(f64::NAN).is_nan());
        assert!(sigmoid(f64::NAN).is_nan());
        assert!(tanh(-0.5) < 0.0 && tanh(0.5) > 0.0);
        assert_eq!(tanh(-0.5), -tanh(0.5));
    }

    #[test]
    fn batch_matches_the_scalar_functions() {
        let mut z: Vec<f64> = (0..101).map(|k| (k as f64 - 50.0) * 0.1).collect();
        let input = z.clone();
        activate_in_place(Activation::Tanh, &mut z);
        assert!(z.iter().zip(&input).all(|(y, x)| *y == tanh(*x)));
        let mut s = input.clone();
        activate_in_place(Activation::Sigmoid, &mut s);
        assert!(s.iter().zip(&input).all(|(y, x)| *y == sigmoid(*x)));
    }
}
