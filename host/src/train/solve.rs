//! Solve the damped normal equations `(JᵀJ + μI) Δw = Jᵀe` by Cholesky.
//!
//! [`damped_cholesky_solve`] uses faer's `LLᵀ` factorisation and triangular solves,
//! single-threaded (`Par::Seq`), on the matrix in nalgebra's column-major storage. Measured
//! with `cargo bench --bench lm` for the 320 × 320 systems of the thesis' net, in the same run
//! as the hand-written kernels it replaced (issue 13's report): about a third of the time of
//! the blocked kernel (32-wide panels, GEMM trailing update) and a quarter to a sixth of
//! nalgebra's Cholesky. faer's factorisation order is fixed for a given size, so results
//! are deterministic. A test checks it against nalgebra's Cholesky.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{MatMut, Par};
use nalgebra::{DMatrix, DVector};

/// `Δw` with `(A + μI) Δw = b` for symmetric `A` (only its lower triangle is read), or `None`
/// if `A + μI` is not positive definite or the step is not finite (a rejected step for
/// Levenberg–Marquardt).
pub fn damped_cholesky_solve(a: &DMatrix<f64>, mu: f64, b: &DVector<f64>) -> Option<DVector<f64>> {
    let n = a.nrows();
    let mut m = a.clone();
    for d in 0..n {
        m[(d, d)] += mu;
    }
    let par = Par::Seq;
    let params = Default::default();
    let scratch = llt::factor::cholesky_in_place_scratch::<f64>(n, par, params)
        .or(llt::solve::solve_in_place_scratch::<f64>(n, 1, par));
    let mut buffer = MemBuffer::new(scratch);
    let stack = MemStack::new(&mut buffer);
    let mut l = MatMut::from_column_major_slice_mut(m.as_mut_slice(), n, n);
    // No regularisation: a pivot that is not positive (or NaN) is an error.
    llt::factor::cholesky_in_place(l.as_mut(), Default::default(), par, stack, params).ok()?;
    let mut x = b.clone();
    let rhs = MatMut::from_column_major_slice_mut(x.as_mut_slice(), n, 1);
    llt::solve::solve_in_place(l.as_ref(), rhs, par, stack);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn matches_nalgebra_and_refuses_indefinite_matrices() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for n in [1, 3, 7, 50, 64, 65, 200, 320] {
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
        let nan = DMatrix::from_element(2, 2, f64::NAN);
        assert!(damped_cholesky_solve(&nan, 0.0, &DVector::zeros(2)).is_none());
    }
}
