//! Solve the damped normal equations `(JᵀJ + μI) Δw = Jᵀe` by Cholesky.
//!
//! Two factorisations, both checked against nalgebra's Cholesky in a test:
//! [`damped_cholesky_solve`], a dense row-oriented kernel (left-looking, each entry one
//! contiguous dot product with sixteen accumulators so it vectorises), and
//! [`blocked_damped_cholesky_solve`], which the trainer uses: 32-wide panels factored by that
//! kernel and the trailing update done as one GEMM. Measured with `cargo bench --bench lm`
//! for the 320 × 320 systems of the thesis' net (same run, loaded machine): blocked about
//! half the row kernel's time and a third of nalgebra's. The summation order is fixed, so
//! results are deterministic.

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

/// Block size of [`blocked_damped_cholesky_solve`].
const BLOCK: usize = 32;

/// The same solve with a right-looking blocked Cholesky: each 32-wide panel is factored by
/// the row-oriented kernel and the trailing matrix is updated with one matrix product
/// (nalgebra's `gemm`, which uses `matrixmultiply`), so most of the work runs at GEMM speed.
pub fn blocked_damped_cholesky_solve(
    a: &DMatrix<f64>,
    mu: f64,
    b: &DVector<f64>,
) -> Option<DVector<f64>> {
    let n = a.nrows();
    let mut m = a.clone();
    for d in 0..n {
        m[(d, d)] += mu;
    }
    let mut k = 0;
    while k < n {
        let w = BLOCK.min(n - k);
        let l11 = factor_small(&m.view((k, k), (w, w)).into_owned())?;
        m.view_mut((k, k), (w, w)).copy_from(&l11);
        let rest = n - k - w;
        if rest > 0 {
            // L21ᵀ = L11⁻¹ A21ᵀ.
            let mut l21t = m.view((k + w, k), (rest, w)).transpose();
            if !l11.solve_lower_triangular_mut(&mut l21t) {
                return None;
            }
            let l21 = l21t.transpose();
            m.view_mut((k + w, k), (rest, w)).copy_from(&l21);
            // A22 ← A22 − L21 L21ᵀ.
            m.view_mut((k + w, k + w), (rest, rest))
                .gemm(-1.0, &l21, &l21t, 1.0);
        }
        k += w;
    }
    // Keep the lower triangle only, then solve L y = b and Lᵀ x = y.
    let l = m.lower_triangle();
    let mut x = b.clone();
    if !l.solve_lower_triangular_mut(&mut x) || !l.tr_solve_lower_triangular_mut(&mut x) {
        return None;
    }
    Some(x)
}

fn factor_small(a: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut l = vec![0.0; n * n];
    let data = a.as_slice();
    for i in 0..n {
        for j in 0..=i {
            let sum = data[j * n + i] - dot(&l[i * n..i * n + j], &l[j * n..j * n + j]);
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
    Some(DMatrix::from_row_slice(n, n, &l))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Sixteen independent partial sums (four AVX registers): the loop is throughput-bound
    // instead of waiting on one addition chain. Fixed order, so deterministic.
    const LANES: usize = 16;
    let mut acc = [0.0; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        // Fixed-size views so the loop has no bounds checks and vectorises.
        if let (Ok(x), Ok(y)) = (<&[f64; LANES]>::try_from(x), <&[f64; LANES]>::try_from(y)) {
            for k in 0..LANES {
                acc[k] += x[k] * y[k];
            }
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
        for n in [1, 3, 7, 50, 64, 65, 200] {
            let j = DMatrix::from_fn(2 * n, n, |_, _| rng.random_range(-1.0..1.0));
            let a = j.transpose() * &j;
            let b = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
            let mut damped = a.clone();
            for d in 0..n {
                damped[(d, d)] += 0.01;
            }
            let expected = damped.cholesky().unwrap().solve(&b);
            let got = damped_cholesky_solve(&a, 0.01, &b).unwrap();
            assert!((got - &expected).amax() < 1e-9, "n = {n}");
            let blocked = blocked_damped_cholesky_solve(&a, 0.01, &b).unwrap();
            assert!((blocked - expected).amax() < 1e-9, "n = {n}");
        }
        let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(damped_cholesky_solve(&indefinite, 0.0, &DVector::zeros(2)).is_none());
        assert!(blocked_damped_cholesky_solve(&indefinite, 0.0, &DVector::zeros(2)).is_none());
    }
}
