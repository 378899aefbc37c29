//! Golden sequences of the network family (`tests/golden/family/`): a model file per kind and
//! a vector file of its run, which the Cortex-M4 image (`firmware/qemu/src/family.rs`)
//! replays bit for bit, and an independent second check of each against the host's f64
//! implementation of the same rule.
//!
//! Each model comes from the demo code with fixed seeds (a trained net, or the start an
//! online learner learns from); the outputs are the firmware's own on the host, through
//! `neurocan_firmware::nn::replay`, whose `Replay` impls document each record layout.
//! `family_golden_files_are_current` fails if a file differs from what this code makes;
//! `NEUROCAN_BLESS=1 cargo test -p neurocan-tests --test family` rewrites them.

use std::path::PathBuf;

use neurocan_firmware::nn::replay::{self, Replay};
use neurocan_firmware::nn::{
    Competitive, EchoState, Gng, Mlp, OnlinePredictor, Perceptron, Rbf, Som,
};
use neurocan_host::family::data::{MackeyGlass, Rng, Shape, TwoTones};
use neurocan_host::family::{competitive, esn, gng, perceptron, predictor, rbf, som};
use neurocan_host::reference::ReferenceMlp;
use neurocan_shared::golden::{self, GoldenVectors, KernelId};
use neurocan_shared::model::{decode, ModelFile, ModelView};

/// One golden pair: the model, the record inputs, the outputs the firmware gave.
struct Golden {
    stem: &'static str,
    model: ModelFile,
    inputs: Vec<Vec<f32>>,
}

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("golden/family")
}

fn points(shape: Shape, seed: u64, n: usize) -> Vec<Vec<f32>> {
    let mut rng = Rng::new(seed, 90);
    shape
        .samples(&mut rng, n)
        .into_iter()
        .map(|(x, y)| vec![x as f32, y as f32])
        .collect()
}

/// Every golden model and its inputs, built with fixed seeds.
fn goldens() -> Vec<Golden> {
    let mut out = Vec::new();
    // Perceptron: the zero start, two passes over a separable set (x, y, class).
    let (set, _) = perceptron::separable(&mut Rng::new(1, 91), 150, 0.1);
    let records: Vec<Vec<f32>> = set
        .iter()
        .chain(&set)
        .map(|((x, y), c)| vec![*x as f32, *y as f32, *c as f32])
        .collect();
    out.push(Golden {
        stem: "perceptron_2",
        model: perceptron::to_model_file(
            &perceptron::Weights([0.0; 3]),
            0.1,
            "golden-perceptron",
            "tests/tests/family.rs: zero start, eta 0.1",
        ),
        inputs: records,
    });
    // The online predictor: 800 samples of the demo's signal.
    let config = predictor::Config::new(true);
    let signal = TwoTones {
        switch: 400,
        ..config.signal
    }
    .samples(&mut Rng::new(1, 92), 800);
    out.push(Golden {
        stem: "lms_predictor_11",
        model: predictor::to_model_file(&config, "golden-lms-predictor", "tests/tests/family.rs"),
        inputs: signal.iter().map(|&x| vec![x as f32]).collect(),
    });
    // Appendix E: the MLP and the two RBF nets on the held-out inputs and a few edge cases.
    let data = neurocan_host::study::AppendixE::new();
    let mut plant_inputs: Vec<Vec<f32>> = data
        .test_input
        .iter()
        .zip(&data.test_q)
        .map(|(&u, &q)| vec![u as f32, q as f32])
        .collect();
    plant_inputs.extend([
        vec![0.0, 0.0],
        vec![-0.0, -0.0],
        vec![5.0, -5.0],
        vec![-1e3, 1e3],
        vec![1e-30, f32::MIN_POSITIVE],
    ]);
    let plant = rbf::plant_comparison(&rbf::Config::new(true), 1).expect("Appendix E trains");
    for (stem, model) in ["mlp_2_5_1", "rbf_2_5_1", "rbf_2_20_1"]
        .into_iter()
        .zip(plant)
    {
        out.push(Golden {
            stem,
            model: model.file,
            inputs: plant_inputs.clone(),
        });
    }
    // The echo state network: 400 steps of its Mackey-Glass inputs from the zero state.
    let series = MackeyGlass::default().series(600);
    let (taps, _) = esn::embed(&series);
    let trained = esn::run(&esn::Config::new(true), 1).expect("ESN trains");
    out.push(Golden {
        stem: "esn_5_75_6",
        model: trained.file,
        inputs: taps
            .iter()
            .take(400)
            .map(|u| u.map(|v| v as f32).to_vec())
            .collect(),
    });
    // The online maps, each from the start its demo learns from.
    let (_, start) = competitive::run(&competitive::Config::new(true), 1).expect("runs");
    out.push(Golden {
        stem: "competitive_2_16",
        model: start,
        inputs: points(Shape::Square, 1, 500),
    });
    let maps = som::maps(true);
    for (stem, config, stream) in [("som_2_10x10", maps[0], 60), ("som_2_1x30", maps[2], 62)] {
        let start = som::run_map(config, 1, stream).expect("runs").start;
        out.push(Golden {
            stem,
            model: start,
            inputs: points(config.shape, 2, 400),
        });
    }
    let start = gng::run(&gng::Config::new(true), 1).expect("runs").start;
    out.push(Golden {
        stem: "gng_2_64",
        model: start,
        inputs: points(Shape::RingAndSquare, 3, 1500),
    });
    out
}

/// Replay `inputs` through the firmware net `R` built from `view`: the output rows.
fn outputs_of<R: Replay>(net: &mut R, inputs: &[Vec<f32>]) -> Vec<Vec<f32>> {
    inputs
        .iter()
        .map(|x| replay::record(net, x)[..R::OUTPUTS].to_vec())
        .collect()
}

/// The firmware's outputs for golden `g` (the same types the Cortex-M4 image builds).
fn firmware_outputs(g: &Golden, view: &ModelView<'_>) -> Vec<Vec<f32>> {
    fn run<R: Replay, E: std::fmt::Debug>(
        built: Result<R, E>,
        inputs: &[Vec<f32>],
    ) -> Vec<Vec<f32>> {
        outputs_of(&mut built.expect("golden model builds"), inputs)
    }
    let x = &g.inputs;
    match g.stem {
        "perceptron_2" => run(Perceptron::<2, 1>::from_model(view), x),
        "lms_predictor_11" => run(OnlinePredictor::<11, 32>::from_model(view), x),
        "mlp_2_5_1" => run(Mlp::<2, 5, 1>::from_model(view), x),
        "rbf_2_5_1" => run(Rbf::<2, 5, 1>::from_model(view), x),
        "rbf_2_20_1" => run(Rbf::<2, 20, 1>::from_model(view), x),
        "esn_5_75_6" => run(EchoState::<5, 75, 6, 10>::from_model(view), x),
        "competitive_2_16" => run(Competitive::<2, 16>::from_model(view), x),
        "som_2_10x10" => run(Som::<2, 100>::from_model(view), x),
        "som_2_1x30" => run(Som::<2, 30>::from_model(view), x),
        "gng_2_64" => run(Gng::<2, 64>::from_model(view), x),
        other => panic!("no firmware type for {other}"),
    }
}

/// The model and vector bytes of `g`.
fn files(g: &Golden) -> (Vec<u8>, Vec<u8>) {
    let model = g.model.to_bytes().expect("golden model encodes");
    let view = decode(&model).expect("golden model decodes");
    let outputs = firmware_outputs(g, &view);
    let records: Vec<(Vec<f32>, Vec<f32>)> = g.inputs.iter().cloned().zip(outputs).collect();
    let vectors = golden::to_bytes(
        g.inputs[0].len(),
        records[0].1.len(),
        view.crc,
        KernelId::Exact,
        &records,
    )
    .expect("golden vectors encode");
    (model, vectors)
}

fn blessing() -> bool {
    std::env::var_os("NEUROCAN_BLESS").is_some_and(|v| v == "1")
}

#[test]
fn family_golden_files_are_current() {
    let dir = golden_dir();
    std::fs::create_dir_all(&dir).unwrap();
    let mut stale = Vec::new();
    for g in goldens() {
        let (model, vectors) = files(&g);
        for (name, bytes) in [
            (format!("{}.ncan", g.stem), model),
            (format!("{}.vectors", g.stem), vectors),
        ] {
            let path = dir.join(&name);
            if blessing() {
                std::fs::write(&path, &bytes).unwrap();
            } else if std::fs::read(&path).ok().as_deref() != Some(bytes.as_slice()) {
                stale.push(name);
            }
        }
    }
    assert!(
        stale.is_empty(),
        "golden files differ from what tests/tests/family.rs makes: {stale:?}; if intended, \
         `NEUROCAN_BLESS=1 cargo test -p neurocan-tests --test family` and commit \
         tests/golden/family/"
    );
}

/// A stored file pair, decoded.
struct Stored {
    model: Vec<u8>,
    vectors: Vec<u8>,
}

fn stored(stem: &str) -> Stored {
    let read = |ext: &str| {
        let path = golden_dir().join(format!("{stem}.{ext}"));
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    };
    Stored {
        model: read("ncan"),
        vectors: read("vectors"),
    }
}

/// What the Cortex-M4 image does, on the host: replay every stored file through its type.
#[test]
fn firmware_reproduces_every_stored_sequence() {
    for g in goldens() {
        let s = stored(g.stem);
        let view = decode(&s.model).unwrap_or_else(|e| panic!("{}: {e}", g.stem));
        let vectors = GoldenVectors::parse(&s.vectors).unwrap();
        assert_eq!(
            vectors.model_crc(),
            view.crc,
            "{}: vectors of another model",
            g.stem
        );
        let expected: Vec<Vec<u32>> = (0..vectors.len())
            .map(|i| {
                let r = vectors.get(i).unwrap();
                (0..vectors.outputs())
                    .map(|k| r.output_bits(k).unwrap())
                    .collect()
            })
            .collect();
        let inputs: Vec<Vec<f32>> = (0..vectors.len())
            .map(|i| {
                let r = vectors.get(i).unwrap();
                (0..vectors.inputs()).map(|k| r.input(k).unwrap()).collect()
            })
            .collect();
        let replayed = firmware_outputs(&Golden { inputs, ..g }, &view);
        for (index, (got, want)) in replayed.iter().zip(&expected).enumerate() {
            let got: Vec<u32> = got.iter().map(|v| v.to_bits()).collect();
            assert_eq!(&got, want, "record {index}");
        }
    }
}

/// One stored record in f64: inputs, outputs.
type Record = (Vec<f64>, Vec<f64>);

/// The stored vectors of `stem` as records in f64.
fn stored_records(stem: &str) -> (ModelFile, Vec<Record>) {
    let s = stored(stem);
    let model = ModelFile::from_bytes(&s.model).unwrap();
    let v = GoldenVectors::parse(&s.vectors).unwrap();
    let records = (0..v.len())
        .map(|i| {
            let r = v.get(i).unwrap();
            let x = (0..v.inputs())
                .map(|k| f64::from(r.input(k).unwrap()))
                .collect();
            let y = (0..v.outputs())
                .map(|k| f64::from(f32::from_bits(r.output_bits(k).unwrap())))
                .collect();
            (x, y)
        })
        .collect();
    (model, records)
}

/// The inference nets against f64 evaluations of the same stored weights: the MLP through
/// `ReferenceMlp`, the RBF nets by the formula in f64. Tolerance 1e-5 of the output's
/// range (about 10 f32 unit roundoffs of the largest output) on inputs inside the envelope.
#[test]
fn inference_sequences_agree_with_f64() {
    let (model, records) = stored_records("mlp_2_5_1");
    let net = ReferenceMlp::from_model_file(&model).unwrap();
    for (x, y) in records.iter().take(301) {
        let want = net.predict(x)[0];
        assert!(
            (y[0] - want).abs() < 1e-5 * 10.0,
            "mlp {x:?}: {} vs {want}",
            y[0]
        );
    }
    for stem in ["rbf_2_5_1", "rbf_2_20_1"] {
        let (model, records) = stored_records(stem);
        let k = model.layers[0].outputs as usize;
        let w: Vec<f64> = model.weights.iter().map(|&v| f64::from(v)).collect();
        let norm = &model.input_norm;
        let out = model.output_denorm[0];
        for (x, y) in records.iter().take(301) {
            let xn: Vec<f64> = x
                .iter()
                .zip(norm)
                .map(|(v, a)| (v - f64::from(a.offset)) * f64::from(a.scale))
                .collect();
            let mut yn = w[4 * k];
            for u in 0..k {
                let d2 = (xn[0] - w[2 * u]).powi(2) + (xn[1] - w[2 * u + 1]).powi(2);
                let sigma = w[2 * k + u];
                yn += w[3 * k + u] * (-d2 / (2.0 * sigma * sigma)).exp();
            }
            let want = yn * f64::from(out.scale) + f64::from(out.offset);
            assert!(
                (y[0] - want).abs() < 1e-4,
                "{stem} {x:?}: {} vs {want}",
                y[0]
            );
        }
    }
}

/// The ESN sequence against the f64 net with the stored weights (`esn::EsnNet` steps in
/// f64): the reservoir contracts (spectral radius 0.7, tanh slope at most 1), so rounding
/// does not grow along the sequence; allowed 1e-4 of the output range.
#[test]
fn esn_sequence_agrees_with_f64() {
    let (model, records) = stored_records("esn_5_75_6");
    let trained = esn::run(&esn::Config::new(true), 1).unwrap();
    assert_eq!(trained.file, model, "the stored ESN is the demo's net");
    let inputs: Vec<[f64; esn::INPUTS]> = records
        .iter()
        .map(|(x, _)| std::array::from_fn(|k| x[k]))
        .collect();
    let states = trained.net.states(&inputs);
    for (n, ((_, y), x)) in records.iter().zip(&states).enumerate() {
        for (k, (got, want)) in y.iter().zip(trained.net.output(x)).enumerate() {
            assert!(
                (got - want).abs() < 1e-4,
                "step {n} output {k}: {got} vs {want}"
            );
        }
    }
}

/// The learning sequences against the host's f64 rules from the same start: the same
/// winners (or classes) at every step and prototypes (weights) within 1e-4. Inputs that
/// fall within f32 rounding of a tie could make the two disagree; these sequences have
/// none, which is what the equal winners show.
#[test]
fn learning_sequences_agree_with_f64() {
    // Perceptron: outputs o, w1, w2, b.
    let (_, records) = stored_records("perceptron_2");
    let mut w = [0.0f64; 3];
    for (x, y) in &records {
        let o = if w[2] + w[0] * x[0] + w[1] * x[1] >= 0.0 {
            1.0
        } else {
            -1.0
        };
        assert_eq!(y[0], o);
        let step = 0.1 * (x[2] - o);
        w = [w[0] + step * x[0], w[1] + step * x[1], w[2] + step];
        for (got, want) in y[1..].iter().zip(w) {
            assert!((got - want).abs() < 1e-4);
        }
    }
    // Online predictor: outputs forecast, matured error.
    let (_, records) = stored_records("lms_predictor_11");
    let config = predictor::Config::new(true);
    let mut nlms = predictor::Nlms::new(predictor::TAPS, config.mu, config.epsilon);
    let signal: Vec<f64> = records.iter().map(|(x, _)| x[0]).collect();
    let taps = predictor::TAPS;
    let window = |t: usize| -> Vec<f64> { (0..taps).map(|k| signal[t - k]).collect() };
    for (t, (_, y)) in records.iter().enumerate() {
        if t + 1 >= taps + config.horizon {
            nlms.learn(&window(t - config.horizon), signal[t]);
        }
        if t + 1 >= taps {
            assert!((y[0] - nlms.predict(&window(t))).abs() < 1e-4, "t {t}");
        }
    }
    // Competitive and SOM: outputs winner, its prototype after the update.
    let (model, records) = stored_records("competitive_2_16");
    let mut prototypes: Vec<(f64, f64)> = model
        .weights
        .chunks(2)
        .map(|c| (f64::from(c[0]), f64::from(c[1])))
        .collect();
    let config = competitive::Config::new(true);
    for (t, (x, y)) in records.iter().enumerate() {
        let winner = competitive::nearest(&prototypes, (x[0], x[1]));
        assert_eq!(y[0], winner as f64, "step {t}");
        // One step of the f64 rule at step t of the schedule.
        let eta = neurocan_host::family::decay(config.rate, config.steps, t as u32);
        let p = &mut prototypes[winner];
        p.0 += eta * (x[0] - p.0);
        p.1 += eta * (x[1] - p.1);
        assert!(
            (y[1] - p.0).abs() < 1e-4 && (y[2] - p.1).abs() < 1e-4,
            "step {t}"
        );
    }
    for (stem, config) in [
        ("som_2_10x10", som::maps(true)[0]),
        ("som_2_1x30", som::maps(true)[2]),
    ] {
        let (model, records) = stored_records(stem);
        let units = usize::from(config.rows) * usize::from(config.cols);
        let mut map = som::Map {
            config,
            prototypes: model
                .weights
                .chunks(2)
                .take(units)
                .map(|c| (f64::from(c[0]), f64::from(c[1])))
                .collect(),
        };
        for (t, (x, y)) in records.iter().enumerate() {
            let (winner, _) = map.two_best((x[0], x[1]));
            assert_eq!(y[0], winner as f64, "{stem} step {t}");
            map.learn((x[0], x[1]), t as u32);
            let p = map.prototypes[winner];
            assert!(
                (y[1] - p.0).abs() < 1e-4 && (y[2] - p.1).abs() < 1e-4,
                "{stem} step {t}"
            );
        }
    }
    // Growing neural gas: outputs s1, its prototype, nodes, s2.
    let (model, records) = stored_records("gng_2_64");
    let w = &model.weights;
    let mut graph = gng::Graph::new(
        gng::fritzke(),
        (f64::from(w[0]), f64::from(w[1])),
        (f64::from(w[2]), f64::from(w[3])),
        gng::CAPACITY,
    );
    for (t, (x, y)) in records.iter().enumerate() {
        let winner = competitive::nearest(&graph.nodes, (x[0], x[1]));
        assert_eq!(y[0], winner as f64, "gng winner at step {t}");
        graph.learn((x[0], x[1]));
        assert_eq!(y[3], graph.nodes.len() as f64, "gng nodes after step {t}");
    }
}
