//! One Levenberg–Marquardt epoch for the thesis' case: 501 samples, a 5-40-2 net without
//! output bias (320 weights, a 1002 × 320 Jacobian), target at most 2 ms per epoch (issue
//! 13); and a larger case for scale, 1001 samples of a 5-100-2 net (800 weights).
//!
//! An epoch is what `train` does for one epoch from a fresh start: the forward pass, `JᵀJ`
//! and `Jᵀe`, then trial steps (Cholesky of `JᵀJ + μI`, forward pass, loss) until one
//! lowers the loss. Here that takes two trials: `μ₀ = 0.001` is rejected and `0.01`
//! accepted (so `μ` reads `0.001` again after the epoch, as printed). `cholesky_320` is the
//! trainer's solve (faer); `cholesky_320_nalgebra` is nalgebra's Cholesky for reference.
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::DMatrix;
use neurocan_host::reference::ReferenceMlp;
use neurocan_host::train::{initialise, normal_equations, train, Init, Samples, TrainOptions};
use neurocan_shared::model::Activation;

fn thesis_case() -> (ReferenceMlp, Samples) {
    case(501, 40)
}

/// `n` samples of deterministic smooth data of the identifier's shape (5 inputs, 2
/// outputs) and a 5-`hidden`-2 net initialised on them.
fn case(n: usize, hidden: usize) -> (ReferenceMlp, Samples) {
    let inputs = DMatrix::from_fn(n, 5, |k, c| {
        let t = k as f64 * 0.01;
        (t * (1.0 + c as f64) * 1.7).sin() * (1.0 + c as f64)
    });
    let targets = DMatrix::from_fn(n, 2, |k, o| {
        let x = inputs.row(k);
        (x[1] + 0.3 * x[0]).sin() * 10.0 - x[3] * (o as f64 + 1.0) + 0.1 * x[4] * x[2]
    });
    let samples = Samples::new(inputs, targets).expect("finite samples");
    let mut net = ReferenceMlp::zeros(5, hidden, 2, Activation::Tanh, false);
    initialise(&mut net, &samples, Init::InputScaled, 1);
    (net, samples)
}

fn lm_epoch(c: &mut Criterion) {
    let (net, samples) = thesis_case();
    assert_eq!(net.parameter_count(), 320);
    let options = TrainOptions {
        init: Init::Keep,
        max_epochs: 1,
        ..TrainOptions::default()
    };
    let mut probe = net.clone();
    let r = train(&mut probe, &samples, None, &options).expect("valid options");
    eprintln!(
        "mu after one epoch: {:?}",
        r.best().history.last().and_then(|h| h.mu)
    );
    c.bench_function("lm_epoch_501x5-40-2", |b| {
        b.iter(|| {
            let mut n = net.clone();
            train(&mut n, &samples, None, &options).expect("valid options")
        })
    });
    c.bench_function("normal_equations_501x5-40-2", |b| {
        b.iter(|| normal_equations(&net, &samples))
    });
    let ne = normal_equations(&net, &samples);
    c.bench_function("cholesky_320", |b| {
        b.iter(|| neurocan_host::train::solve::damped_cholesky_solve(&ne.jtj, 1e-3, &ne.jte))
    });
    c.bench_function("cholesky_320_nalgebra", |b| {
        b.iter(|| {
            let mut a = ne.jtj.clone();
            for d in 0..a.nrows() {
                a[(d, d)] += 1e-3;
            }
            a.cholesky().map(|ch| ch.solve(&ne.jte))
        })
    });
    c.bench_function("loss_501x5-40-2", |b| {
        b.iter(|| neurocan_host::train::loss(&net, &samples))
    });
    let (big, big_samples) = case(1001, 100);
    assert_eq!(big.parameter_count(), 800);
    let mut group = c.benchmark_group("large");
    group.sample_size(10);
    group.bench_function("lm_epoch_1001x5-100-2", |b| {
        b.iter(|| {
            let mut n = big.clone();
            train(&mut n, &big_samples, None, &options).expect("valid options")
        })
    });
    group.finish();
}

criterion_group!(benches, lm_epoch);
criterion_main!(benches);
