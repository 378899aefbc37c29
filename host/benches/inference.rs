//! One forward pass of the firmware's `Mlp<5, 40, 2>` (the thesis' identifier) and
//! `Mlp<5, 20, 1>` (its controller net), with the minimax (the default), exact (`libm`), fast
//! (`micromath`) and rational activations, on the golden models of `tests/golden/` (trained-like weights).
//!
//! Target (issue 2): within 2x of `MULTIPLY_ADDS` at one multiply-add per cycle plus the
//! activation cost. The `tanh` benches measure that activation cost per call, so the target
//! for a net is `2 · (MULTIPLY_ADDS + H · tanh) cycles`; the figures are in the issue's
//! closing note. Inputs cycle through 64 points inside the envelope so that branches in
//! `tanhf` are not predicted perfectly.
//!
//! `cargo bench -p neurocan-host --bench inference -- --warm-up-time 1 --measurement-time 3`
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use neurocan_firmware::nn::{Exact, Fast, Kernel, Minimax, Mlp, Rational};
use neurocan_shared::model::decode;

#[path = "emlearn/inputs.rs"]
mod inputs;
use inputs::inputs;

static IDENTIFIER: &[u8] = include_bytes!("../../tests/golden/mlp_5_40_2.ncan");
static CONTROLLER: &[u8] = include_bytes!("../../tests/golden/mlp_5_20_1.ncan");

fn bench_net<const H: usize, const O: usize, K: Kernel>(
    c: &mut Criterion,
    name: &str,
    model: &[u8],
) {
    let view = decode(model).expect("golden model decodes");
    let mlp = Mlp::<5, H, O>::from_model(&view).expect("golden model fits");
    let xs = inputs();
    let mut k = 0;
    c.bench_function(name, |b| {
        b.iter(|| {
            k = (k + 1) & 63;
            mlp.forward_with::<K>(black_box(&xs[k])).output
        })
    });
}

fn bench_tanh<K: Kernel>(c: &mut Criterion, name: &str) {
    let zs: Vec<f32> = (0..64).map(|k| (k as f32 - 32.0) / 16.0).collect();
    let mut k = 0;
    c.bench_function(name, |b| {
        b.iter(|| {
            k = (k + 1) & 63;
            K::tanh(black_box(zs[k]))
        })
    });
}

fn forward_passes(c: &mut Criterion) {
    println!(
        "multiply-adds per pass: Mlp<5, 40, 2> {}, Mlp<5, 20, 1> {}",
        Mlp::<5, 40, 2>::MULTIPLY_ADDS,
        Mlp::<5, 20, 1>::MULTIPLY_ADDS
    );
    bench_net::<40, 2, Minimax>(c, "mlp_5_40_2/minimax", IDENTIFIER);
    bench_net::<20, 1, Minimax>(c, "mlp_5_20_1/minimax", CONTROLLER);
    bench_net::<40, 2, Exact>(c, "mlp_5_40_2/exact", IDENTIFIER);
    bench_net::<40, 2, Fast>(c, "mlp_5_40_2/fast", IDENTIFIER);
    bench_net::<20, 1, Exact>(c, "mlp_5_20_1/exact", CONTROLLER);
    bench_net::<20, 1, Fast>(c, "mlp_5_20_1/fast", CONTROLLER);
    bench_net::<40, 2, Rational>(c, "mlp_5_40_2/rational", IDENTIFIER);
    bench_net::<20, 1, Rational>(c, "mlp_5_20_1/rational", CONTROLLER);
    bench_tanh::<Minimax>(c, "tanh/minimax");
    bench_tanh::<Exact>(c, "tanh/exact");
    bench_tanh::<Fast>(c, "tanh/fast");
    bench_tanh::<Rational>(c, "tanh/rational");
}

criterion_group!(benches, forward_passes);
criterion_main!(benches);
