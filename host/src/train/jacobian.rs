//! Exact derivatives of a [`ReferenceMlp`]'s normalised outputs with respect to its
//! parameters, in file order, and the Gauss–Newton normal equations built from them.
//!
//! Residuals are `e = t_n − y_n` in normalised output units (targets mapped through the
//! inverse of the output de-normalisation). Row `k·O + o` of the Jacobian is sample `k`,
//! output `o`; column `p` is parameter `p` of [`ReferenceMlp::parameters`].
//!
//! [`normal_equations`] forms `JᵀJ` and `Jᵀe` without materialising `J`: the hidden-layer
//! columns of output `o` are `W2[o, j] · φ'(z_kj) · x̃_k`, so their Gram matrix factors as
//! `(W2ᵀW2)[j, j'] · Σ_k (φ'_kj x̃_k)(φ'_kj' x̃_k)ᵀ`, instead of an `NO × P` product. The
//! sum itself is symmetric in `(j, j')` and in `(c, c')` separately, so it is formed as
//! `Σ_k (φ'_kj φ'_kj') (x̃_kc x̃_kc')` for `j' ≤ j`, `c' ≤ c` only: one GEMM of
//! `H(H+1)/2 × N` by `N × (I+1)(I+2)/2` (8.6 M multiply-adds for the thesis' 501 samples of
//! a 5-40-2 net, against 17 M for the lower half of the `N × H(I+1)` Gram matrix it
//! replaced). The products run on faer's GEMM, single-threaded, with the narrow factor on the
//! left (faer packs the transposed left operand; packing the 820-column one was an eighth of
//! the epoch under `perf`). A test checks it against the
//! explicit [`jacobian`], and that against finite differences.

use nalgebra::{DMatrix, DVector};

use super::batch_activation::activate_in_place;
use super::Samples;
use crate::reference::ReferenceMlp;

/// One batch forward pass with what the derivatives need.
pub(crate) struct Batch {
    /// Normalised inputs with a trailing 1 (`N × (I+1)`).
    pub x1: DMatrix<f64>,
    /// Hidden activations (`N × H`).
    pub hidden: DMatrix<f64>,
    /// Activation slopes `φ'(z)` (`N × H`).
    pub slope: DMatrix<f64>,
    /// Normalised residuals `t_n − y_n` (`N × O`).
    pub residual: DMatrix<f64>,
}

/// Normalised targets for `net` (inverse of its output de-normalisation).
pub(crate) fn normalised_targets(net: &ReferenceMlp, samples: &Samples) -> DMatrix<f64> {
    let t = &samples.targets;
    DMatrix::from_fn(t.nrows(), t.ncols(), |k, o| {
        let s = net.output_denorm[o];
        (t[(k, o)] - s.offset) / s.scale
    })
}

/// Normalised inputs with a bias column.
pub(crate) fn normalised_inputs(net: &ReferenceMlp, samples: &Samples) -> DMatrix<f64> {
    let x = &samples.inputs;
    let i = net.inputs();
    DMatrix::from_fn(x.nrows(), i + 1, |k, c| {
        if c == i {
            1.0
        } else {
            let s = net.input_norm[c];
            (x[(k, c)] - s.offset) * s.scale
        }
    })
}

/// Forward pass over a whole batch. `x1` and `tn` come from [`normalised_inputs`] and
/// [`normalised_targets`] so repeated evaluations do not recompute them.
pub(crate) fn forward(net: &ReferenceMlp, x1: &DMatrix<f64>, tn: &DMatrix<f64>) -> Batch {
    let (i, h) = (net.inputs(), net.hidden());
    // W̃1 = [W1 b1] (H × (I+1)); Z = X̃ W̃1ᵀ.
    let mut w1b = DMatrix::zeros(h, i + 1);
    w1b.view_mut((0, 0), (h, i)).copy_from(&net.w1);
    w1b.set_column(i, &net.b1);
    let mut hidden = x1 * w1b.transpose();
    activate_in_place(net.activation, hidden.as_mut_slice());
    let slope = hidden.map(|v| net.phi_slope(v));
    let mut y = &hidden * net.w2.transpose();
    if net.output_bias {
        for mut row in y.row_iter_mut() {
            row += net.b2.transpose();
        }
    }
    Batch {
        x1: x1.clone(),
        hidden,
        slope,
        residual: tn - y,
    }
}

/// Mean squared normalised residual over every sample and output.
pub(crate) fn mean_square(residual: &DMatrix<f64>) -> f64 {
    let n = residual.len().max(1) as f64;
    residual.iter().map(|e| e * e).sum::<f64>() / n
}

/// The loss of `net` on `samples`: mean squared error in normalised output units.
pub fn loss(net: &ReferenceMlp, samples: &Samples) -> f64 {
    let x1 = normalised_inputs(net, samples);
    let tn = normalised_targets(net, samples);
    mean_square(&forward(net, &x1, &tn).residual)
}

fn w1_index(net: &ReferenceMlp, j: usize, c: usize) -> usize {
    let i = net.inputs();
    if c < i {
        j * i + c
    } else {
        net.hidden() * i + j
    }
}

fn w2_index(net: &ReferenceMlp, o: usize, j: usize) -> usize {
    let (i, h) = (net.inputs(), net.hidden());
    h * i + h + o * h + j
}

fn b2_index(net: &ReferenceMlp, o: usize) -> usize {
    let (i, h, out) = (net.inputs(), net.hidden(), net.outputs());
    h * i + h + out * h + o
}

/// The explicit Jacobian `∂y_n/∂w` (`N·O × P`) of the normalised outputs.
pub fn jacobian(net: &ReferenceMlp, samples: &Samples) -> DMatrix<f64> {
    let x1 = normalised_inputs(net, samples);
    let tn = normalised_targets(net, samples);
    let b = forward(net, &x1, &tn);
    let (n, i, h, o) = (samples.len(), net.inputs(), net.hidden(), net.outputs());
    let mut jac = DMatrix::zeros(n * o, net.parameter_count());
    for k in 0..n {
        for out in 0..o {
            let row = k * o + out;
            for j in 0..h {
                let g = net.w2[(out, j)] * b.slope[(k, j)];
                for c in 0..=i {
                    jac[(row, w1_index(net, j, c))] = g * b.x1[(k, c)];
                }
                jac[(row, w2_index(net, out, j))] = b.hidden[(k, j)];
            }
            if net.output_bias {
                jac[(row, b2_index(net, out))] = 1.0;
            }
        }
    }
    jac
}

/// `JᵀJ`, `Jᵀe` and the mean squared residual, in file order.
pub struct NormalEquations {
    /// `JᵀJ` (`P × P`).
    pub jtj: DMatrix<f64>,
    /// `Jᵀe` (`P`), with `e = t_n − y_n`.
    pub jte: DVector<f64>,
    /// Mean squared normalised residual at the current weights.
    pub loss: f64,
}

/// Index of the unordered pair `(a, b)`, `b ≤ a`, in a packed lower triangle.
#[inline(always)]
fn pair(a: usize, b: usize) -> usize {
    let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
    hi * (hi + 1) / 2 + lo
}

/// `AᵀB` by faer's GEMM, single-threaded (`Par::Seq`), reading nalgebra's column-major
/// storage in place. Against nalgebra's product (`matrixmultiply`) in alternating
/// `cargo bench --bench lm` runs the normal equations were faster in two of three (by
/// 2–19 %) and slower in one (issue 13's LM report): about even, the Cholesky is where faer wins.
fn at_b(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    use faer::{Accum, MatMut, MatRef, Par};
    let mut out = DMatrix::zeros(a.ncols(), b.ncols());
    let (m, n) = (out.nrows(), out.ncols());
    faer::linalg::matmul::matmul(
        MatMut::from_column_major_slice_mut(out.as_mut_slice(), m, n),
        Accum::Replace,
        MatRef::from_column_major_slice(a.as_slice(), a.nrows(), a.ncols()).transpose(),
        MatRef::from_column_major_slice(b.as_slice(), b.nrows(), b.ncols()),
        1.0,
        Par::Seq,
    );
    out
}

/// The columns `a_j ∘ a_j'` for `j' ≤ j` in [`pair`] order, of the column-major `n × m`
/// matrix `a`, column-major.
fn pair_products(a: &[f64], n: usize, m: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n * m * (m + 1) / 2);
    for j in 0..m {
        let aj = &a[j * n..(j + 1) * n];
        for j2 in 0..=j {
            let aj2 = &a[j2 * n..(j2 + 1) * n];
            out.extend(aj.iter().zip(aj2).map(|(x, y)| x * y));
        }
    }
    out
}

/// `G[pair(c, c'), pair(j, j')] = Σ_k φ'_kj φ'_kj' x̃_kc x̃_kc'` (see the module doc).
fn hidden_gram(slope: &DMatrix<f64>, x1: &DMatrix<f64>) -> DMatrix<f64> {
    let (n, h, w) = (slope.nrows(), slope.ncols(), x1.ncols());
    let (hp, wp) = (h * (h + 1) / 2, w * (w + 1) / 2);
    // S2 (`N × hp`, column pair(j, j') the products of the two units' slopes) and X2
    // (`N × wp`, likewise for the inputs), built column by column from contiguous slices.
    let s2 = DMatrix::from_vec(n, hp, pair_products(slope.as_slice(), n, h));
    let x2 = DMatrix::from_vec(n, wp, pair_products(x1.as_slice(), n, w));
    // The narrow factor on the left: faer packs the transposed left operand, and X2 has
    // 21 columns where S2 has 820.
    at_b(&x2, &s2)
}

/// Build the normal equations from a forward pass (see the module doc for the factoring).
pub(crate) fn normal_equations_of(net: &ReferenceMlp, b: &Batch) -> NormalEquations {
    let (n, i, h, o) = (b.x1.nrows(), net.inputs(), net.hidden(), net.outputs());
    let width = i + 1;
    // B[k, j·(I+1) + c] = φ'_kj x̃_kc.
    let (slope, x1) = (b.slope.as_slice(), b.x1.as_slice());
    let mut bm = Vec::with_capacity(n * h * width);
    for j in 0..h {
        let sj = &slope[j * n..(j + 1) * n];
        for c in 0..width {
            let xc = &x1[c * n..(c + 1) * n];
            bm.extend(sj.iter().zip(xc).map(|(s, x)| s * x));
        }
    }
    let bm = DMatrix::from_vec(n, h * width, bm);
    let gram_bb = hidden_gram(&b.slope, &b.x1);
    // Transposed (`H × H(I+1)`) for the same reason as in `hidden_gram`.
    let gram_hb = at_b(&b.hidden, &bm);
    let gram_hh = at_b(&b.hidden, &b.hidden);
    let g = net.w2.transpose() * &net.w2;
    let p = net.parameter_count();
    let mut jtj = DMatrix::zeros(p, p);
    // Hidden × hidden, column by column of `jtj` (column-major, so each write of the inner
    // loop lands in the same column), with the index maps computed once.
    let w1_of: Vec<usize> = (0..h)
        .flat_map(|j| (0..width).map(move |c| (j, c)))
        .map(|(j, c)| w1_index(net, j, c))
        .collect();
    let input_pair: Vec<usize> = (0..width * width)
        .map(|cc| pair(cc / width, cc % width))
        .collect();
    {
        let gram_bb = gram_bb.as_slice();
        let gram_rows = gram_bb.len() / (h * (h + 1) / 2).max(1);
        let out = jtj.as_mut_slice();
        for j2 in 0..h {
            for c2 in 0..width {
                let column = &mut out[w1_of[j2 * width + c2] * p..][..p];
                for j in 0..h {
                    let gj = g[(j, j2)];
                    let gram = &gram_bb[pair(j, j2) * gram_rows..][..gram_rows];
                    let rows = &w1_of[j * width..][..width];
                    let pairs = &input_pair[c2 * width..][..width];
                    for (&r, &cc) in rows.iter().zip(pairs) {
                        column[r] = gj * gram[cc];
                    }
                }
            }
        }
    }
    // Hidden × output weights (and the transpose block).
    for j in 0..h {
        for c in 0..width {
            let r = w1_index(net, j, c);
            let row = j * width + c;
            for out in 0..o {
                let w = net.w2[(out, j)];
                for j2 in 0..h {
                    let v = w * gram_hb[(j2, row)];
                    let col = w2_index(net, out, j2);
                    jtj[(r, col)] = v;
                    jtj[(col, r)] = v;
                }
            }
        }
    }
    // Output weights × output weights: block diagonal, HᵀH per output.
    for out in 0..o {
        for j in 0..h {
            for j2 in 0..h {
                jtj[(w2_index(net, out, j), w2_index(net, out, j2))] = gram_hh[(j, j2)];
            }
        }
    }
    // Output biases.
    if net.output_bias {
        let sum_b = bm.row_sum();
        let sum_h = b.hidden.row_sum();
        for out in 0..o {
            let col = b2_index(net, out);
            jtj[(col, col)] = n as f64;
            for j in 0..h {
                let v = sum_h[j];
                jtj[(w2_index(net, out, j), col)] = v;
                jtj[(col, w2_index(net, out, j))] = v;
                for c in 0..width {
                    let v = net.w2[(out, j)] * sum_b[j * width + c];
                    jtj[(w1_index(net, j, c), col)] = v;
                    jtj[(col, w1_index(net, j, c))] = v;
                }
            }
        }
    }
    let jte = jt_residual(net, b);
    NormalEquations {
        jtj,
        jte,
        loss: mean_square(&b.residual),
    }
}

/// `Jᵀe` alone (back-propagation), for the first-order optimisers.
pub(crate) fn jt_residual(net: &ReferenceMlp, b: &Batch) -> DVector<f64> {
    let (i, h, o) = (net.inputs(), net.hidden(), net.outputs());
    let e = &b.residual;
    // R[k, j] = φ'_kj Σ_o e_ko W2[o, j]: the error back-propagated to hidden unit j.
    let r = (e * &net.w2).component_mul(&b.slope);
    let grad_w1 = r.transpose() * &b.x1; // H × (I+1)
    let mut jte = DVector::zeros(net.parameter_count());
    for j in 0..h {
        for c in 0..=i {
            jte[w1_index(net, j, c)] = grad_w1[(j, c)];
        }
    }
    let hte = b.hidden.transpose() * e; // H × O
    for out in 0..o {
        for j in 0..h {
            jte[w2_index(net, out, j)] = hte[(j, out)];
        }
        if net.output_bias {
            jte[b2_index(net, out)] = e.column(out).sum();
        }
    }
    jte
}

/// The normal equations of `net` on `samples`.
pub fn normal_equations(net: &ReferenceMlp, samples: &Samples) -> NormalEquations {
    let x1 = normalised_inputs(net, samples);
    let tn = normalised_targets(net, samples);
    normal_equations_of(net, &forward(net, &x1, &tn))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::init::{initialise, Init};
    use neurocan_shared::model::Activation;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn problem(bias: bool, activation: Activation) -> (ReferenceMlp, Samples) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 37;
        let inputs = DMatrix::from_fn(n, 3, |_, _| rng.random_range(-2.0..2.0));
        let targets = DMatrix::from_fn(n, 2, |k, o| {
            (inputs[(k, 0)] * (o as f64 + 1.0)).sin() + 0.3 * inputs[(k, 2)]
        });
        let samples = Samples::new(inputs, targets).unwrap();
        let mut net = ReferenceMlp::zeros(3, 4, 2, activation, bias);
        initialise(&mut net, &samples, Init::NguyenWidrow, 11);
        // Give the output biases something non-zero.
        if bias {
            net.b2[0] = 0.2;
            net.b2[1] = -0.4;
        }
        (net, samples)
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for bias in [false, true] {
            for activation in [Activation::Tanh, Activation::Sigmoid] {
                let (net, samples) = problem(bias, activation);
                let jac = jacobian(&net, &samples);
                let p0 = net.parameters();
                let outputs = |p: &[f64]| {
                    let mut m = net.clone();
                    m.set_parameters(p);
                    let x1 = normalised_inputs(&m, &samples);
                    let tn = normalised_targets(&m, &samples);
                    // y_n = t_n − e.
                    let residual = forward(&m, &x1, &tn).residual;
                    tn - residual
                };
                let eps = 1e-6;
                let mut worst = 0.0f64;
                for col in 0..p0.len() {
                    let (mut up, mut down) = (p0.clone(), p0.clone());
                    up[col] += eps;
                    down[col] -= eps;
                    let diff = (outputs(&up) - outputs(&down)) / (2.0 * eps);
                    for k in 0..samples.len() {
                        for o in 0..2 {
                            let err = (diff[(k, o)] - jac[(k * 2 + o, col)]).abs();
                            worst = worst.max(err);
                        }
                    }
                }
                assert!(worst < 1e-7, "bias {bias} {activation}: worst {worst}");
            }
        }
    }

    #[test]
    fn normal_equations_match_the_explicit_jacobian() {
        for bias in [false, true] {
            let (net, samples) = problem(bias, Activation::Tanh);
            let jac = jacobian(&net, &samples);
            let x1 = normalised_inputs(&net, &samples);
            let tn = normalised_targets(&net, &samples);
            let batch = forward(&net, &x1, &tn);
            let e = DVector::from_iterator(
                samples.len() * 2,
                (0..samples.len()).flat_map(|k| [batch.residual[(k, 0)], batch.residual[(k, 1)]]),
            );
            let ne = normal_equations_of(&net, &batch);
            let jtj = jac.transpose() * &jac;
            let jte = jac.transpose() * e;
            assert!((&ne.jtj - &jtj).amax() < 1e-10 * jtj.amax(), "bias {bias}");
            assert!(
                (&ne.jte - &jte).amax() < 1e-10 * (1.0 + jte.amax()),
                "bias {bias}"
            );
        }
    }
}
