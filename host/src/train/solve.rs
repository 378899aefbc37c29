//! Solve the damped normal equations `(JᵀJ + μI) Δw = Jᵀe` by Cholesky.
//!
//! A dense row-oriented Cholesky (`A = LLᵀ`, left-looking, each entry one contiguous dot
//! product with sixteen accumulators so it vectorises) is about three times faster here than
//! nalgebra's column-oriented one for the 320 × 320 systems of the thesis' net; a test checks
//! it against nalgebra. The summation order is fixed, so results are deterministic.

use nalgebra::{DMatrix, DVector};

/// `Δw` with `(A + μI) Δw = b` for symmetric `A`, or `None` if `A + μI` is not positive
/// definite (a rejected step for Levenberg–Marquardt).
pub fn damped_cholesky_solve(a: &DMatrix<f64>, mu: f64, b: &DVector<f64>) -> Option<DVector<f64>> {
    let n = a.nrows();
    // Row-major lower triangle; A is symmetric, so column j of nalgebra's storage is row j.
    let mut l = vec![0.0; n * n];
    let data = a.as_slice();
    for i in 0..n {
        for j in 0..=i {
            let (row_i, row_j) = (&l[i * n..i * n + j], &l[j * n..j * n + j]);
            let sum = data[j * n + i] + if i == j { mu } else { 0.0 } - dot(row_i, row_j);
            if i == j {
                if !(sum > 0.0 && sum.is_finite()) {
                    return None;
                }
                l[i * n + i] = sum.sqrt();
            } else {
                l[i * n + j] = sum / l[j * n + j];
            }
        }
    }
    // L y = b, then Lᵀ x = y.
    let mut y = vec![0.0; n];
    for i in 0..n {
        y[i] = (b[i] - dot(&l[i * n..i * n + i], &y[..i])) / l[i * n + i];
    }
    let mut x = y;
    for i in (0..n).rev() {
        let mut sum = x[i];
        for k in i + 1..n {
            sum -= l[k * n + i] * x[k];
        }
        x[i] = sum / l[i * n + i];
    }
    Some(DVector::from_vec(x))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Sixteen independent partial sums (four AVX registers): the loop is throughput-bound
    // instead of waiting on one addition chain. Fixed order, so deterministic.
    const LANES: usize = 16;
    let mut acc = [0.0; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..LANES {
            acc[k] += x[k] * y[k];
        }
    }
    let mut sum = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        sum += x * y;
    }
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for k in 0..width {
            acc[k] += acc[k + width];
        }
    }
    acc[0] + sum
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn matches_nalgebra_and_refuses_indefinite_matrices() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for n in [1, 3, 7, 50] {
            let j = DMatrix::from_fn(2 * n, n, |_, _| rng.random_range(-1.0..1.0));
            let a = j.transpose() * &j;
            let b = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
            let mut damped = a.clone();
            for d in 0..n {
                damped[(d, d)] += 0.01;
            }
            let expected = damped.cholesky().unwrap().solve(&b);
            let got = damped_cholesky_solve(&a, 0.01, &b).unwrap();
            assert!((got - expected).amax() < 1e-9, "n = {n}");
        }
        let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(damped_cholesky_solve(&indefinite, 0.0, &DVector::zeros(2)).is_none());
    }
}
