//! Inference across the crates: the firmware's f32 `Mlp` against the host's f64
//! `ReferenceMlp`, and the golden vectors in `tests/golden/` that the Cortex-M4 image
//! compares bit for bit (see `tests/golden/README.md`).
//!
//! The golden files are generated here from fixed seeds. `golden_files_are_current` fails if
//! a file on disk differs from what this code generates; `NEUROCAN_BLESS=1 cargo test -p
//! neurocan-tests --test inference` rewrites them, which is the deliberate way to change them.

use std::path::PathBuf;

use nalgebra::SVector;
use neurocan_firmware::nn::{Exact, Mlp};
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

/// Everything that goes into `tests/golden/` for one net.
struct GoldenSet {
    model: Vec<u8>,
    vectors: Vec<u8>,
    text: String,
}

/// The firmware's outputs with the exact kernel: what the target must reproduce.
fn firmware_outputs<const I: usize, const H: usize, const O: usize>(
    model_bytes: &[u8],
    inputs: &[Vec<f32>],
) -> Vec<Vec<f32>> {
    let view = decode(model_bytes).expect("golden model decodes");
    let mlp = Mlp::<I, H, O>::from_model(&view).expect("golden model fits");
    inputs
        .iter()
        .map(|x| {
            let x = SVector::<f32, I>::from_column_slice(x);
            mlp.forward_with::<Exact>(&x)
                .output
                .iter()
                .copied()
                .collect()
        })
        .collect()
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
    let outputs = match (net.reference.hidden(), net.reference.outputs()) {
        (40, 2) => firmware_outputs::<5, 40, 2>(&model, &inputs),
        (20, 1) => firmware_outputs::<5, 20, 1>(&model, &inputs),
        sizes => panic!("no golden net of sizes {sizes:?}"),
    };
    let records: Vec<(Vec<f32>, Vec<f32>)> = inputs.into_iter().zip(outputs).collect();
    let vectors = golden::to_bytes(
        net.reference.inputs(),
        net.reference.outputs(),
        crc,
        KernelId::Exact,
        &records,
    )
    .expect("golden vectors encode");
    let mut text = format!(
        "# {stem}.vectors as text: {n} vectors, {i} inputs, {o} outputs, kernel exact,\n\
         # model {stem}.ncan (CRC-32 {crc:#010x}). Each line: input bits | output bits | the\n\
         # same as decimals. Generated by tests/tests/inference.rs; do not edit.\n",
        stem = net.stem,
        n = records.len(),
        i = net.reference.inputs(),
        o = net.reference.outputs(),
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
    GoldenSet {
        model,
        vectors,
        text,
    }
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
        let files = [
            (format!("{}.ncan", net.stem), set.model),
            (format!("{}.vectors", net.stem), set.vectors),
            (format!("{}.vectors.txt", net.stem), set.text.into_bytes()),
        ];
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
/// firmware net, run every stored input and compare the output bits with the stored ones.
fn check_stored_bits<const I: usize, const H: usize, const O: usize>(stem: &str) -> usize {
    let model = read_golden(&format!("{stem}.ncan"));
    let vectors = read_golden(&format!("{stem}.vectors"));
    let view = decode(&model).unwrap_or_else(|e| panic!("{stem}.ncan: {e}"));
    let mlp = Mlp::<I, H, O>::from_model(&view).unwrap_or_else(|e| panic!("{stem}.ncan: {e}"));
    let golden = GoldenVectors::parse(&vectors).unwrap_or_else(|e| panic!("{stem}.vectors: {e}"));
    assert_eq!(
        golden.model_crc(),
        view.crc,
        "{stem}: vectors of another model"
    );
    assert_eq!(golden.kernel(), KernelId::Exact);
    let mut checked = 0;
    for (index, record) in golden.records::<I, O>().unwrap().enumerate() {
        let y = mlp
            .forward_with::<Exact>(&SVector::from(record.inputs))
            .output;
        let y: [f32; O] = y.into();
        assert_eq!(
            record.first_mismatch(&y),
            None,
            "{stem} vector {index}: inputs {:?} gave {y:?}, stored {:?}",
            record.inputs,
            record.outputs()
        );
        checked += 1;
    }
    checked
}

#[test]
fn firmware_reproduces_the_stored_output_bits() {
    assert_eq!(check_stored_bits::<5, 40, 2>("mlp_5_40_2"), 520);
    assert_eq!(check_stored_bits::<5, 20, 1>("mlp_5_20_1"), 520);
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
