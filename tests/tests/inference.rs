//! Inference across the crates: the firmware's f32 `Mlp` against the host's f64
//! `ReferenceMlp`, and the golden vectors in `tests/golden/` that the Cortex-M4 image
//! compares bit for bit (see `tests/golden/README.md`).
//!
//! The golden files are generated here from fixed seeds. `golden_files_are_current` fails if
//! a file on disk differs from what this code generates; `NEUROCAN_BLESS=1 cargo test -p
//! neurocan-tests --test inference` rewrites them, which is the deliberate way to change them.

use std::path::PathBuf;

use nalgebra::SVector;
use neurocan_firmware::nn::{Exact, Fast, Kernel, Minimax, Mlp, Rational};
use neurocan_host::reference::{ReferenceMlp, Scaling};
use neurocan_shared::golden::{self, GoldenVectors, KernelId};
use neurocan_shared::model::{decode, Activation, ModelFile};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha20Rng;

/// A deterministic generator: ChaCha20 from a fixed 32-byte seed (its stream is portable
/// and fixed by the algorithm, not by a crate version's choices).
fn rng(seed: u8) -> ChaCha20Rng {
    ChaCha20Rng::from_seed([seed; 32])
}

/// Uniform on `[lo, hi)` from the top 53 bits of one `u64` (plain arithmetic, so the same
/// numbers on every machine).
fn uniform(rng: &mut ChaCha20Rng, lo: f64, hi: f64) -> f64 {
    let unit = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    lo + (hi - lo) * unit
}

/// A bell-shaped value with mean 0 and standard deviation `std` (the Irwin-Hall sum of
/// three uniforms on `[-1, 1)`, whose variance is 1; no transcendental functions).
fn bell(rng: &mut ChaCha20Rng, std: f64) -> f64 {
    std * (uniform(rng, -1.0, 1.0) + uniform(rng, -1.0, 1.0) + uniform(rng, -1.0, 1.0))
}

/// One of the two checked-in nets.
struct GoldenNet {
    /// File stem in `tests/golden/`.
    stem: &'static str,
    /// The f64 net the model file is made from.
    reference: ReferenceMlp,
    /// Seed of the random golden inputs.
    input_seed: u8,
    /// Model name and provenance written into the file.
    name: &'static str,
    provenance: &'static str,
}

/// Training envelope of the pendulum identifier's inputs (arm angle θ, pendulum angle α,
/// their rates, motor voltage): realistic ranges, one of them off-centre.
const IDENTIFIER_ENVELOPE: [(f64, f64); 5] = [
    (-2.4, 2.4),
    (-0.45, 0.55),
    (-12.0, 12.0),
    (-20.0, 18.0),
    (-6.0, 6.0),
];

/// A net with trained-like weights: inputs normalised onto `[-1, 1]` over the envelope,
/// `W1` with spread `1/√I` (pre-activations mostly within ±2, some saturating), hidden
/// biases of spread 0.5, `W2` with spread `1.5/√H`.
fn trained_like(
    seed: u8,
    hidden: usize,
    outputs: &[Scaling],
    output_bias: bool,
    envelope: &[(f64, f64)],
) -> ReferenceMlp {
    let inputs = envelope.len();
    let mut rng = rng(seed);
    let mut net = ReferenceMlp::zeros(inputs, hidden, outputs.len(), Activation::Tanh, output_bias);
    let w1_std = 1.0 / (inputs as f64).sqrt();
    let w2_std = 1.5 / (hidden as f64).sqrt();
    net.w1 = net.w1.map(|_| bell(&mut rng, w1_std));
    net.b1 = net.b1.map(|_| bell(&mut rng, 0.5));
    net.w2 = net.w2.map(|_| bell(&mut rng, w2_std));
    if output_bias {
        net.b2 = net.b2.map(|_| bell(&mut rng, 0.1));
    }
    net.input_norm = envelope
        .iter()
        .map(|&(lo, hi)| Scaling::to_unit_range(lo, hi))
        .collect();
    net.output_denorm = outputs.to_vec();
    net.envelope = envelope.to_vec();
    net
}

fn golden_nets() -> [GoldenNet; 2] {
    [
        GoldenNet {
            stem: "mlp_5_40_2",
            reference: trained_like(
                0x52,
                40,
                &[
                    Scaling {
                        offset: 0.05,
                        scale: 35.0,
                    },
                    Scaling {
                        offset: -0.2,
                        scale: 110.0,
                    },
                ],
                false,
                &IDENTIFIER_ENVELOPE,
            ),
            input_seed: 0x62,
            name: "golden-identifier-5-40-2",
            provenance: "tests/tests/inference.rs: ChaCha20 seed 0x52, trained-like random \
                         weights (W1 ~ 1/sqrt(5), b1 ~ 0.5, W2 ~ 1.5/sqrt(40)), tanh, no \
                         output bias (as the thesis' identifier)",
        },
        GoldenNet {
            stem: "mlp_5_20_1",
            reference: trained_like(
                0x51,
                20,
                &[Scaling {
                    offset: 0.0,
                    scale: 6.0,
                }],
                true,
                &IDENTIFIER_ENVELOPE,
            ),
            input_seed: 0x61,
            name: "golden-controller-5-20-1",
            provenance: "tests/tests/inference.rs: ChaCha20 seed 0x51, trained-like random \
                         weights (W1 ~ 1/sqrt(5), b1 ~ 0.5, W2 ~ 1.5/sqrt(20), b2 ~ 0.1), \
                         tanh, output bias",
        },
    ]
}

/// Raw inputs uniformly inside the envelope, rounded to f32 (what a sensor gives).
fn inside_envelope(rng: &mut ChaCha20Rng, envelope: &[(f64, f64)]) -> Vec<f32> {
    envelope
        .iter()
        .map(|&(lo, hi)| uniform(rng, lo, hi) as f32)
        .collect()
}

/// The golden inputs: edge cases first (centre, corners, each input at its limits, outside
/// the envelope, saturating, tiny and signed zeros), then random points inside the envelope.
fn golden_inputs(envelope: &[(f64, f64)], seed: u8, random: usize) -> Vec<Vec<f32>> {
    let n = envelope.len();
    let lo: Vec<f32> = envelope.iter().map(|r| r.0 as f32).collect();
    let hi: Vec<f32> = envelope.iter().map(|r| r.1 as f32).collect();
    let mut cases = vec![
        vec![0.0; n],
        vec![-0.0; n],
        lo.clone(),
        hi.clone(),
        envelope
            .iter()
            .map(|r| (0.5 * (r.0 + r.1)) as f32)
            .collect(),
        lo.iter().map(|v| v * 1.5).collect(),
        hi.iter().map(|v| v * 1.5).collect(),
        hi.iter().map(|v| v * 100.0).collect(),
        vec![1e-30; n],
        vec![f32::MIN_POSITIVE; n],
    ];
    for i in 0..n {
        for limit in [&lo, &hi] {
            let mut x = vec![0.0; n];
            x[i] = limit[i];
            cases.push(x);
        }
    }
    let mut rng = rng(seed);
    cases.extend((0..random).map(|_| inside_envelope(&mut rng, envelope)));
    cases
}

/// Everything that goes into `tests/golden/` for one net: the model, then per kernel the
/// file-name suffix (`""` for exact, `"_fast"`, `"_minimax"`), the binary vectors and their
/// text twin.
struct GoldenSet {
    model: Vec<u8>,
    vectors: Vec<(&'static str, Vec<u8>, String)>,
}

/// The firmware's outputs with kernel `K`: what the target must reproduce.
fn firmware_outputs<const I: usize, const H: usize, const O: usize, K: Kernel>(
    model_bytes: &[u8],
    inputs: &[Vec<f32>],
) -> Vec<Vec<f32>> {
    let view = decode(model_bytes).expect("golden model decodes");
    let mlp = Mlp::<I, H, O>::from_model(&view).expect("golden model fits");
    inputs
        .iter()
        .map(|x| {
            let x = SVector::<f32, I>::from_column_slice(x);
            mlp.forward_with::<K>(&x).output.iter().copied().collect()
        })
        .collect()
}

fn outputs_with<K: Kernel>(net: &GoldenNet, model: &[u8], inputs: &[Vec<f32>]) -> Vec<Vec<f32>> {
    match (net.reference.hidden(), net.reference.outputs()) {
        (40, 2) => firmware_outputs::<5, 40, 2, K>(model, inputs),
        (20, 1) => firmware_outputs::<5, 20, 1, K>(model, inputs),
        sizes => panic!("no golden net of sizes {sizes:?}"),
    }
}

fn hex_list(values: &[f32]) -> String {
    values
        .iter()
        .map(|v| format!("{:08x}", v.to_bits()))
        .collect::<Vec<_>>()
        .join(" ")
}

fn decimal_list(values: &[f32]) -> String {
    values
        .iter()
        .map(|v| format!("{v:e}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn generate(net: &GoldenNet) -> GoldenSet {
    let file = net.reference.to_model_file(net.name, net.provenance);
    let model = file.to_bytes().expect("golden model encodes");
    let crc = decode(&model).expect("golden model decodes").crc;
    let inputs = golden_inputs(&net.reference.envelope, net.input_seed, 500);
    let kernels = [
        (
            "",
            KernelId::Exact,
            outputs_with::<Exact>(net, &model, &inputs),
        ),
        (
            "_fast",
            KernelId::Fast,
            outputs_with::<Fast>(net, &model, &inputs),
        ),
        (
            "_minimax",
            KernelId::Minimax,
            outputs_with::<Minimax>(net, &model, &inputs),
        ),
    ];
    let mut vectors = Vec::new();
    for (suffix, kernel, outputs) in kernels {
        let records: Vec<(Vec<f32>, Vec<f32>)> = inputs.iter().cloned().zip(outputs).collect();
        let bytes = golden::to_bytes(
            net.reference.inputs(),
            net.reference.outputs(),
            crc,
            kernel,
            &records,
        )
        .expect("golden vectors encode");
        let mut text = format!(
            "# {stem}{suffix}.vectors as text: {n} vectors, {i} inputs, {o} outputs, kernel \
             {kernel},\n# model {stem}.ncan (CRC-32 {crc:#010x}). Each line: input bits | \
             output bits | the\n# same as decimals. Generated by tests/tests/inference.rs; do \
             not edit.\n",
            stem = net.stem,
            n = records.len(),
            i = net.reference.inputs(),
            o = net.reference.outputs(),
            kernel = kernel.name(),
        );
        for (x, y) in &records {
            text += &format!(
                "{} | {} | {} -> {}\n",
                hex_list(x),
                hex_list(y),
                decimal_list(x),
                decimal_list(y)
            );
        }
        vectors.push((suffix, bytes, text));
    }
    GoldenSet { model, vectors }
}

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("golden")
}

fn blessing() -> bool {
    std::env::var_os("NEUROCAN_BLESS").is_some_and(|v| v == "1")
}

#[test]
fn golden_files_are_current() {
    let dir = golden_dir();
    let mut stale = Vec::new();
    for net in golden_nets() {
        let set = generate(&net);
        let mut files = vec![(format!("{}.ncan", net.stem), set.model)];
        for (suffix, bytes, text) in set.vectors {
            files.push((format!("{}{suffix}.vectors", net.stem), bytes));
            files.push((
                format!("{}{suffix}.vectors.txt", net.stem),
                text.into_bytes(),
            ));
        }
        for (name, bytes) in files {
            let path = dir.join(&name);
            if blessing() {
                std::fs::write(&path, &bytes)
                    .unwrap_or_else(|e| panic!("{}: cannot write: {e}", path.display()));
            } else if std::fs::read(&path).ok().as_deref() != Some(bytes.as_slice()) {
                stale.push(name);
            }
        }
    }
    assert!(
        stale.is_empty(),
        "golden files differ from what tests/tests/inference.rs generates: {stale:?}; \
         if the change is intended, run `NEUROCAN_BLESS=1 cargo test -p neurocan-tests \
         --test inference golden` and commit tests/golden/"
    );
}

/// Reads a checked-in file from `tests/golden/`.
fn read_golden(name: &str) -> Vec<u8> {
    let path = golden_dir().join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// What the Cortex-M4 image does, on the host: decode the stored model, build the
/// firmware net, run every stored input with kernel `K` and compare the output bits with
/// the stored ones.
fn check_stored_bits<const I: usize, const H: usize, const O: usize, K: Kernel>(
    stem: &str,
    suffix: &str,
    kernel: KernelId,
) -> usize {
    let model = read_golden(&format!("{stem}.ncan"));
    let name = format!("{stem}{suffix}.vectors");
    let vectors = read_golden(&name);
    let view = decode(&model).unwrap_or_else(|e| panic!("{stem}.ncan: {e}"));
    let mlp = Mlp::<I, H, O>::from_model(&view).unwrap_or_else(|e| panic!("{stem}.ncan: {e}"));
    let golden = GoldenVectors::parse(&vectors).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(
        golden.model_crc(),
        view.crc,
        "{name}: vectors of another model"
    );
    assert_eq!(golden.kernel(), kernel, "{name}");
    let mut checked = 0;
    for (index, record) in golden.records::<I, O>().unwrap().enumerate() {
        let y: [f32; O] = mlp
            .forward_with::<K>(&SVector::from(record.inputs))
            .output
            .into();
        assert_eq!(
            record.first_mismatch(&y),
            None,
            "{name} vector {index}: inputs {:?} gave {y:?}, stored {:?}",
            record.inputs,
            record.outputs()
        );
        checked += 1;
    }
    checked
}

#[test]
fn firmware_reproduces_the_stored_output_bits() {
    let exact = KernelId::Exact;
    let fast = KernelId::Fast;
    assert_eq!(
        check_stored_bits::<5, 40, 2, Exact>("mlp_5_40_2", "", exact),
        520
    );
    assert_eq!(
        check_stored_bits::<5, 20, 1, Exact>("mlp_5_20_1", "", exact),
        520
    );
    assert_eq!(
        check_stored_bits::<5, 40, 2, Fast>("mlp_5_40_2", "_fast", fast),
        520
    );
    assert_eq!(
        check_stored_bits::<5, 20, 1, Fast>("mlp_5_20_1", "_fast", fast),
        520
    );
    let minimax = KernelId::Minimax;
    assert_eq!(
        check_stored_bits::<5, 40, 2, Minimax>("mlp_5_40_2", "_minimax", minimax),
        520
    );
    assert_eq!(
        check_stored_bits::<5, 20, 1, Minimax>("mlp_5_20_1", "_minimax", minimax),
        520
    );
}

#[test]
fn stored_models_are_the_documented_nets() {
    let big = ModelFile::from_bytes(&read_golden("mlp_5_40_2.ncan")).unwrap();
    assert_eq!(big.layers[0].activation, Activation::Tanh);
    assert!(!big.layers[1].bias, "the identifier has no output bias");
    let small = ModelFile::from_bytes(&read_golden("mlp_5_20_1.ncan")).unwrap();
    assert!(small.layers[1].bias);
    for model in [&big, &small] {
        let envelope: Vec<(f64, f64)> = model
            .envelope
            .iter()
            .map(|r| (f64::from(r.min), f64::from(r.max)))
            .collect();
        let expected: Vec<(f64, f64)> = IDENTIFIER_ENVELOPE
            .iter()
            .map(|&(lo, hi)| (f64::from(lo as f32), f64::from(hi as f32)))
            .collect();
        assert_eq!(envelope, expected);
        assert!(model.input_norm.iter().all(|a| a.scale != 1.0));
    }
}

// ---------------------------------------------------------------------------------------
// f32 firmware against the f64 reference

/// Unit roundoff of f32 (round to nearest): every f32 operation, and every rounding of an
/// f64 to f32, has a relative error of at most this.
const U: f64 = f32::EPSILON as f64 / 2.0;

/// The a-priori bound on the *normalised* error of output `k` (see
/// [`f32_firmware_matches_the_f64_reference`]), first order in `U`:
///
/// - input normalisation `x_n = (x - o)·s`: the subtraction, the product and the rounding of
///   `o` and `s` to f32 give `|Δx_n| ≤ ε_x = U·(2·max|o·s| + 3)` for `|x_n| ≤ 1`;
/// - hidden pre-activation `z_j = Σ_i W1_ji x_n,i + b1_j`, an (I+1)-term sum of rounded
///   weights: `|Δz_j| ≤ ‖W1_j‖₁·ε_x + (I+2)·U·(‖W1_j‖₁ + |b1_j|)`;
/// - `h_j = tanh(z_j)` (slope ≤ 1; the kernel's tanh within `tanh_error` of the true value:
///   `libm::tanhf` within 2 ulp, ulp ≤ U below 1, so `2U`; [`Minimax`] within
///   [`MINIMAX_TANH_ERROR`]): `|Δh_j| ≤ |Δz_j| + tanh_error`;
/// - output `y_n = Σ_j W2_kj h_j + b2_k`, an (H+1)-term sum: `|Δy_n| ≤ Σ_j |W2_kj|·|Δh_j| +
///   (H+2)·U·(‖W2_k‖₁ + |b2_k|)`;
/// - de-normalisation `y = y_n·s' + o'`: `3U` relative to `|s'|·(‖W2_k‖₁ + |b2_k|) + |o'|`.
fn normalised_error_bound(net: &ReferenceMlp, k: usize, tanh_error: f64) -> f64 {
    let (i, h) = (net.inputs() as f64, net.hidden() as f64);
    let max_os = net
        .input_norm
        .iter()
        .map(|s| (s.offset * s.scale).abs())
        .fold(0.0, f64::max);
    let eps_x = U * (2.0 * max_os + 3.0);
    let dh: Vec<f64> = (0..net.hidden())
        .map(|j| {
            let row_l1: f64 = net.w1.row(j).iter().map(|w| w.abs()).sum();
            let dz = row_l1 * eps_x + (i + 2.0) * U * (row_l1 + net.b1[j].abs());
            dz + tanh_error
        })
        .collect();
    let w2_l1: f64 = net.w2.row(k).iter().map(|w| w.abs()).sum();
    let b2 = if net.output_bias {
        net.b2[k].abs()
    } else {
        0.0
    };
    let dyn_k = net
        .w2
        .row(k)
        .iter()
        .zip(&dh)
        .map(|(w, d)| w.abs() * d)
        .sum::<f64>()
        + (h + 2.0) * U * (w2_l1 + b2);
    let s = net.output_denorm[k];
    let magnitude = s.scale.abs() * (w2_l1 + b2) + s.offset.abs();
    (s.scale.abs() * dyn_k) / magnitude + 3.0 * U
}

/// `|s'|·(‖W2_k‖₁ + |b2_k|) + |o'|`: the largest `|y_k|` the net can produce (since
/// `|h| ≤ 1`), the scale the error is measured against.
fn output_magnitude(net: &ReferenceMlp, k: usize) -> f64 {
    let w2_l1: f64 = net.w2.row(k).iter().map(|w| w.abs()).sum();
    let b2 = if net.output_bias {
        net.b2[k].abs()
    } else {
        0.0
    };
    let s = net.output_denorm[k];
    s.scale.abs() * (w2_l1 + b2) + s.offset.abs()
}

/// Maximum normalised and plain relative errors of `got` against `reference` per output.
struct Errors {
    normalised: Vec<f64>,
    relative: Vec<f64>,
}

fn errors(
    net: &ReferenceMlp,
    inputs: &[Vec<f32>],
    got: &[Vec<f32>],
    reference: &ReferenceMlp,
) -> Errors {
    let o = net.outputs();
    let mut e = Errors {
        normalised: vec![0.0; o],
        relative: vec![0.0; o],
    };
    for (x, y32) in inputs.iter().zip(got) {
        let x64: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        let y64 = reference.predict(&x64);
        for k in 0..o {
            let diff = (f64::from(y32[k]) - y64[k]).abs();
            let magnitude = output_magnitude(net, k);
            e.normalised[k] = e.normalised[k].max(diff / magnitude);
            // Plain relative error only where the output is not near a zero crossing
            // (at least 1% of its possible magnitude); near zero it is unbounded.
            if y64[k].abs() >= 0.01 * magnitude {
                e.relative[k] = e.relative[k].max(diff / y64[k].abs());
            }
        }
    }
    e
}

/// The firmware's f32 `Mlp` against the host's f64 `ReferenceMlp` on 10,000 random inputs
/// inside the training envelope, for both golden nets (trained-like weights).
///
/// The error is measured relative to the output's magnitude scale `|s'|·(‖W2_k‖₁ + |b2_k|) +
/// |o'|` (the largest output the net can give), not to `|y|`: an output that crosses zero
/// has an unbounded plain relative error although its absolute error stays tiny, so the
/// plain figure is reported only away from zero crossings. The bound is the first-order
/// worst case of [`normalised_error_bound`]: rounding the f64 weights to f32 once, the
/// (I+1)- and (H+1)-term f32 sums, the normalisation and tanhf; conditioning enters through
/// `‖W1_j‖₁` (how much a hidden unit amplifies input errors) and `‖W2_k‖₁`. The worst case
/// assumes every rounding goes the same way; the measured error is typically ~√n smaller.
#[test]
fn f32_firmware_matches_the_f64_reference() {
    for net in golden_nets() {
        let file = net.reference.to_model_file(net.name, net.provenance);
        let model = file.to_bytes().unwrap();
        // The same f32 weights evaluated in f64: isolates the f32 arithmetic.
        let rounded = ReferenceMlp::from_model_file(&file).unwrap();
        let mut rng = rng(0x70 + net.input_seed);
        let inputs: Vec<Vec<f32>> = (0..10_000)
            .map(|_| inside_envelope(&mut rng, &net.reference.envelope))
            .collect();
        let kernels = [
            (
                "exact",
                2.0 * U,
                outputs_with::<Exact>(&net, &model, &inputs),
            ),
            (
                "minimax",
                MINIMAX_TANH_ERROR,
                outputs_with::<Minimax>(&net, &model, &inputs),
            ),
        ];
        for (kernel, tanh_error, got) in kernels {
            let against_trained = errors(&net.reference, &inputs, &got, &net.reference);
            let arithmetic_only = errors(&net.reference, &inputs, &got, &rounded);
            for k in 0..net.reference.outputs() {
                let bound = normalised_error_bound(&net.reference, k, tanh_error);
                println!(
                    "{} output {k}, {kernel} kernel: max normalised error {:.3e} (arithmetic \
                     only {:.3e}), bound {bound:.3e} = {:.0} U; max plain relative error away \
                     from zero {:.3e}",
                    net.stem,
                    against_trained.normalised[k],
                    arithmetic_only.normalised[k],
                    bound / U,
                    against_trained.relative[k],
                );
                assert!(
                    against_trained.normalised[k] <= bound,
                    "{} output {k} ({kernel}): error {} above the bound {bound}",
                    net.stem,
                    against_trained.normalised[k]
                );
                assert!(arithmetic_only.normalised[k] <= bound);
                // Where |y| is at least 1% of the magnitude scale, the plain relative error
                // is at most 100 times the normalised one.
                assert!(against_trained.relative[k] <= 100.0 * bound);
                // The bound itself is small: a few hundred roundings at most.
                assert!(bound < 500.0 * U, "{}: bound {bound}", net.stem);
            }
        }
    }
}

/// The bound of the default kernel's tanh against the true tanh, from the exhaustive test
/// `minimax_tanh_is_within_its_bound_for_every_f32` in `firmware/src/nn/activation.rs`.
const MINIMAX_TANH_ERROR: f64 = 3.5e-7;

/// Measured bound of the fast activations (`firmware/src/nn/activation.rs`): maximum
/// `|tanh_fast - tanh_exact|` over all inputs is 1.06e-3 (near |z| = 0.35).
const FAST_TANH_ERROR: f64 = 1.2e-3;
/// The same for the rational kernel: 9.6e-5 (near the clamp at |z| = 4.97).
const RATIONAL_TANH_ERROR: f64 = 1e-4;

/// What the fast (and the rational, and the minimax) kernel costs in accuracy on a whole net: each hidden unit is off by at most
/// `FAST_TANH_ERROR`, so output `k` is off by at most `|s'|·‖W2_k‖₁·FAST_TANH_ERROR` (plus
/// f32 noise), i.e. at most `FAST_TANH_ERROR` of the output's magnitude scale.
#[test]
fn fast_kernel_error_on_the_golden_nets() {
    for net in golden_nets() {
        let model = net
            .reference
            .to_model_file(net.name, net.provenance)
            .to_bytes()
            .unwrap();
        let view = decode(&model).unwrap();
        let mut rng = rng(0x80 + net.input_seed);
        let inputs: Vec<Vec<f32>> = (0..10_000)
            .map(|_| inside_envelope(&mut rng, &net.reference.envelope))
            .collect();
        let outputs = net.reference.outputs();
        let mut worst = vec![0.0f64; outputs];
        let mut worst_rational = vec![0.0f64; outputs];
        let mut worst_minimax = vec![0.0f64; outputs];
        macro_rules! measure {
            ($i:literal, $h:literal, $o:literal) => {{
                let mlp = Mlp::<$i, $h, $o>::from_model(&view).unwrap();
                for x in &inputs {
                    let x = SVector::<f32, $i>::from_column_slice(x);
                    let exact = mlp.forward_with::<Exact>(&x).output;
                    let fast = mlp.forward_with::<Fast>(&x).output;
                    let rational = mlp.forward_with::<Rational>(&x).output;
                    let minimax = mlp.forward_with::<Minimax>(&x).output;
                    for k in 0..$o {
                        let magnitude = output_magnitude(&net.reference, k);
                        let diff = f64::from((fast[k] - exact[k]).abs());
                        worst[k] = worst[k].max(diff / magnitude);
                        let diff = f64::from((rational[k] - exact[k]).abs());
                        worst_rational[k] = worst_rational[k].max(diff / magnitude);
                        let diff = f64::from((minimax[k] - exact[k]).abs());
                        worst_minimax[k] = worst_minimax[k].max(diff / magnitude);
                    }
                }
            }};
        }
        match (net.reference.hidden(), outputs) {
            (40, 2) => measure!(5, 40, 2),
            (20, 1) => measure!(5, 20, 1),
            sizes => panic!("no net of sizes {sizes:?}"),
        }
        for (k, worst) in worst.iter().enumerate() {
            println!(
                "{} output {k}: fast kernel max normalised error {worst:.3e} (bound {:.1e})",
                net.stem, FAST_TANH_ERROR
            );
            assert!(*worst <= FAST_TANH_ERROR + 1e-6, "{}: {worst}", net.stem);
            println!(
                "{} output {k}: rational kernel max normalised error {:.3e} (bound {:.1e})",
                net.stem, worst_rational[k], RATIONAL_TANH_ERROR
            );
            assert!(worst_rational[k] <= RATIONAL_TANH_ERROR + 1e-6);
            println!(
                "{} output {k}: minimax kernel max normalised error {:.3e} (bound {:.1e} + \
                 the exact kernel's 2 U)",
                net.stem, worst_minimax[k], MINIMAX_TANH_ERROR
            );
            assert!(worst_minimax[k] <= MINIMAX_TANH_ERROR + 2.0 * U + 1e-7);
        }
    }
}
