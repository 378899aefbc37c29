//! The network family on the firmware: each type built from a file of its own kind and
//! refusing any other, each rule checked against a step worked out by hand from the
//! published formula, and no panic on any input.

use nalgebra::SVector;
use neurocan_firmware::nn::gng::NO_EDGE;
use neurocan_firmware::nn::{
    Competitive, EchoState, Exact, Gng, LinearNeuron, OnlinePredictor, Perceptron, Rbf, Som,
};
use neurocan_shared::model::kinds::{
    CompetitiveParams, Decay, EchoStateParams, GngParams, KindError, LinearNeuronParams,
    PerceptronParams, SomParams,
};
use neurocan_shared::model::{
    decode, Activation, Affine, DecodeError, Field, Interval, Layer, ModelFile, NetworkKind,
    FORMAT_VERSION,
};
use proptest::prelude::*;

fn layer(inputs: u16, outputs: u16, activation: Activation, bias: bool) -> Layer {
    Layer {
        inputs,
        outputs,
        activation,
        bias,
    }
}

/// A file with identity maps and an unbounded envelope.
fn file(kind: NetworkKind, layers: Vec<Layer>, params: &[f32], weights: Vec<f32>) -> ModelFile {
    let inputs = layers[0].inputs as usize;
    let outputs = layers.last().unwrap().outputs as usize;
    ModelFile {
        format_version: FORMAT_VERSION,
        kind,
        name: kind.name().to_owned(),
        provenance: "firmware/tests/family.rs".to_owned(),
        layers,
        input_norm: vec![Affine::IDENTITY; inputs],
        output_denorm: vec![Affine::IDENTITY; outputs],
        envelope: vec![
            Interval {
                min: -1e6,
                max: 1e6
            };
            inputs
        ],
        params: params.to_vec(),
        input_signals: String::new(),
        output_signals: String::new(),
        weights,
    }
}

/// Encode (which validates) and hand the bytes to `f` as a decoded view.
fn with_view<T>(
    model: &ModelFile,
    f: impl FnOnce(&neurocan_shared::model::ModelView<'_>) -> T,
) -> T {
    let bytes = model.to_bytes().expect("fixture is a valid file");
    f(&decode(&bytes).expect("fixture decodes"))
}

fn perceptron_file(weights: Vec<f32>) -> ModelFile {
    let params = PerceptronParams { learning_rate: 0.1 }.to_params();
    file(
        NetworkKind::Perceptron,
        vec![layer(2, 1, Activation::Sign, true)],
        &params,
        weights,
    )
}

#[test]
fn perceptron_applies_the_lectures_worked_example() {
    // The lecture: x_i = 0.8, eta = 0.1, c = 1, o = -1 gives dw_i = 0.1 (1 - (-1)) 0.8 = 0.16.
    let model = perceptron_file(vec![-1.0, 0.0, 0.0]);
    let mut p: Perceptron<2, 1> = with_view(&model, Perceptron::from_model).unwrap();
    let x = SVector::from([0.8, 0.5]);
    assert_eq!(p.predict(&x).x, -1.0);
    let o = p.learn(&x, &SVector::from([1.0]));
    assert_eq!(o.x, -1.0, "learn returns the output before the update");
    let (w, b) = p.weights();
    assert!((w[(0, 0)] - (-1.0 + 0.16)).abs() < 1e-6);
    assert!((w[(0, 1)] - 0.1).abs() < 1e-6);
    assert!((b.x - 0.2).abs() < 1e-6);
    // A right answer changes nothing.
    let before = p.clone();
    p.learn(&SVector::from([5.0, 0.0]), &SVector::from([-1.0]));
    assert_eq!(p, before);
    // Neither does a sample that is not finite.
    p.learn(&SVector::from([f32::NAN, 0.0]), &SVector::from([1.0]));
    p.learn(&SVector::from([1.0, 0.0]), &SVector::from([f32::INFINITY]));
    assert_eq!(p, before);
}

#[test]
fn every_type_refuses_another_kind_naming_both() {
    let perceptron = perceptron_file(vec![0.0; 3]);
    let found = NetworkKind::Perceptron;
    let errors = with_view(&perceptron, |v| {
        [
            LinearNeuron::<2, 1>::from_model(v).err(),
            Rbf::<2, 1, 1>::from_model(v).err(),
            EchoState::<2, 1, 1, 1>::from_model(v).err(),
            Competitive::<2, 1>::from_model(v).err(),
            Som::<2, 1>::from_model(v).err(),
            Gng::<2, 2>::from_model(v).err(),
        ]
    });
    let expected = [
        NetworkKind::LinearNeuron,
        NetworkKind::Rbf,
        NetworkKind::EchoState,
        NetworkKind::Competitive,
        NetworkKind::Som,
        NetworkKind::GrowingNeuralGas,
    ];
    for (err, expected) in errors.into_iter().zip(expected) {
        assert_eq!(err, Some(DecodeError::WrongKind { expected, found }));
    }
    let mlp = ModelFile::mlp("m", 2, 3, 1, Activation::Tanh, true, vec![0.0; 13]);
    let err = with_view(&mlp, |v| Perceptron::<2, 1>::from_model(v).err());
    assert_eq!(
        err.unwrap().to_string(),
        "wrong network kind: expected perceptron, found mlp"
    );
}

#[test]
fn other_sizes_are_refused_naming_both() {
    let model = perceptron_file(vec![0.0; 3]);
    let err = with_view(&model, |v| Perceptron::<3, 1>::from_model(v).err());
    assert_eq!(
        err,
        Some(DecodeError::ShapeMismatch {
            field: Field::Inputs,
            expected: 3,
            found: 2
        })
    );
}

fn lms_file(params: LinearNeuronParams, taps: u16) -> ModelFile {
    file(
        NetworkKind::LinearNeuron,
        vec![layer(taps, 1, Activation::Linear, true)],
        &params.to_params(),
        vec![0.0; taps as usize + 1],
    )
}

#[test]
fn lms_and_nlms_take_the_widrow_hoff_step() {
    let mut params = LinearNeuronParams {
        learning_rate: 0.5,
        normalised: false,
        regularisation: 0.0,
        horizon: 0,
    };
    let mut model = lms_file(params, 2);
    model.output_denorm = vec![Affine {
        offset: 1.0,
        scale: 2.0,
    }];
    let mut n: LinearNeuron<2, 1> = with_view(&model, LinearNeuron::from_model).unwrap();
    // Target 5 is 2 in normalised units; y_n = 0, so e = 2 and w += 0.5 * 2 * x.
    let y = n.learn(&SVector::from([1.0, -2.0]), &SVector::from([5.0]));
    assert_eq!(y.x, 1.0, "the output before the step, de-normalised");
    let (w, b) = n.weights();
    assert_eq!((w[(0, 0)], w[(0, 1)], b.x), (1.0, -2.0, 1.0));
    params.normalised = true;
    params.regularisation = 4.0;
    let model = lms_file(params, 2);
    let mut n: LinearNeuron<2, 1> = with_view(&model, LinearNeuron::from_model).unwrap();
    // NLMS: step 0.5 / (eps 4 + bias 1 + |x|^2 5) = 0.05 times e = 2.
    n.learn(&SVector::from([1.0, -2.0]), &SVector::from([2.0]));
    let (w, b) = n.weights();
    for (got, want) in [(w[(0, 0)], 0.1), (w[(0, 1)], -0.2), (b.x, 0.1)] {
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }
}

#[test]
fn the_predictor_forecasts_after_its_taps_and_learns_when_the_target_arrives() {
    let params = LinearNeuronParams {
        learning_rate: 0.5,
        normalised: true,
        regularisation: 1e-3,
        horizon: 3,
    };
    let model = lms_file(params, 2);
    let mut p: OnlinePredictor<2, 5> = with_view(&model, OnlinePredictor::from_model).unwrap();
    let mut forecasts = Vec::new();
    for t in 0..8 {
        let f = p.step(t as f32);
        assert_eq!(f.value.is_some(), t >= 1, "t = {t}");
        // The first forecast (made at t = 1) matures at t = 1 + 3.
        assert_eq!(f.matured.is_some(), t >= 4, "t = {t}");
        if let Some((made, error)) = f.matured {
            assert_eq!(made, forecasts[t - 3]);
            assert_eq!(error, t as f32 - made);
        }
        forecasts.push(f.value.unwrap_or(f32::NAN));
    }
    // A horizon that does not fit the history is refused with the range that would.
    let err = with_view(&model, |v| OnlinePredictor::<2, 4>::from_model(v).err()).unwrap();
    assert_eq!(
        err.to_string(),
        "linear-neuron param horizon = 3 must be an integer in [1, 2]"
    );
}

#[test]
fn rbf_computes_the_gaussian_sum() {
    // Two units in 2-D: centres (0, 0) and (1, 2), widths 0.5 and 2; one output.
    let weights = vec![0.0, 0.0, 1.0, 2.0, 0.5, 2.0, 3.0, -1.0, 0.25];
    let model = file(
        NetworkKind::Rbf,
        vec![
            layer(2, 2, Activation::Gaussian, true),
            layer(2, 1, Activation::Linear, true),
        ],
        &[],
        weights,
    );
    let rbf: Rbf<2, 2, 1> = with_view(&model, Rbf::from_model).unwrap();
    let x = [0.5f64, 1.0];
    let phi0 = (-(0.25 + 1.0) / (2.0 * 0.25f64)).exp();
    let phi1 = (-(0.25 + 1.0) / (2.0 * 4.0f64)).exp();
    let expected = 3.0 * phi0 - phi1 + 0.25;
    let got = rbf
        .forward_with::<Exact>(&SVector::from([0.5, 1.0]))
        .output
        .x;
    assert!(
        (f64::from(got) - expected).abs() < 1e-6,
        "{got} vs {expected} at {x:?}"
    );
    let mut zero_width = model.clone();
    zero_width.weights[5] = 0.0;
    assert_eq!(
        zero_width.to_bytes().unwrap_err().to_string(),
        "invalid model: rbf unit 1: the width must be positive and 1/(2 width^2) finite"
    );
}

fn esn_file(leak_rate: f32) -> ModelFile {
    let params = EchoStateParams {
        spectral_radius: 0.5,
        leak_rate,
        input_scaling: 1.0,
        connectivity: 2,
        washout: 2,
    };
    // 1 input, 3 units, 1 output; reservoir rows with 1, 2 and 0 connections.
    let weights = vec![
        0.5, -1.0, 0.25, // W_in
        0.0, 0.1, -0.1, // b_in
        0.0, 0.4, 0.0, // W row 0
        -0.3, 0.0, 0.2, // row 1
        0.0, 0.0, 0.0, // row 2
        1.0, 2.0, -1.0, // W_out
        0.5,  // b_out
    ];
    file(
        NetworkKind::EchoState,
        vec![
            layer(1, 3, Activation::Linear, true),
            layer(3, 3, Activation::Tanh, false),
            layer(3, 1, Activation::Linear, true),
        ],
        &params.to_params(),
        weights,
    )
}

#[test]
fn esn_follows_the_leaky_update_with_sparse_rows() {
    let a = 0.5f64;
    let model = esn_file(a as f32);
    let mut esn: EchoState<1, 3, 1, 2> = with_view(&model, EchoState::from_model).unwrap();
    assert_eq!(esn.connections(), 3);
    let w = &model.weights;
    let mut x = [0.0f64; 3];
    for (n, u) in [1.0f64, -0.5, 0.25].into_iter().enumerate() {
        let pre: Vec<f64> = (0..3)
            .map(|r| {
                f64::from(w[r]) * u
                    + f64::from(w[3 + r])
                    + (0..3)
                        .map(|c| f64::from(w[6 + 3 * r + c]) * x[c])
                        .sum::<f64>()
            })
            .collect();
        for r in 0..3 {
            x[r] = (1.0 - a) * x[r] + a * pre[r].tanh();
        }
        let y = 0.5 + x[0] + 2.0 * x[1] - x[2];
        let got = esn.step_with::<Exact>(&SVector::from([u as f32])).x;
        assert_eq!(
            esn.warmed_up(),
            n >= 1,
            "washout of 2: warm after the second step"
        );
        assert!((f64::from(got) - y).abs() < 1e-6, "step {n}: {got} vs {y}");
    }
    esn.reset();
    assert_eq!(esn.state().iter().copied().sum::<f32>(), 0.0);
    let err = with_view(&model, |v| EchoState::<1, 3, 1, 1>::from_model(v).err());
    assert_eq!(
        err,
        Some(DecodeError::Kind(KindError::Capacity {
            what: "reservoir connections per row",
            limit: 1,
            found: 2
        }))
    );
}

fn competitive_file(prototypes: Vec<f32>, units: u16) -> ModelFile {
    let params = CompetitiveParams {
        learning_rate: Decay {
            initial: 0.5,
            final_value: 0.05,
        },
        steps: 4,
        step: 0,
    };
    file(
        NetworkKind::Competitive,
        vec![layer(2, units, Activation::Linear, false)],
        &params.to_params(),
        prototypes,
    )
}

#[test]
fn the_winner_takes_all_with_a_decaying_rate() {
    let model = competitive_file(vec![0.0, 0.0, 1.0, 1.0, 0.0, 1.0], 3);
    let mut c: Competitive<2, 3> = with_view(&model, Competitive::from_model).unwrap();
    let x = SVector::from([0.9, 0.8]);
    let winner = c.learn(&x).unwrap();
    assert_eq!(winner.unit, 1);
    assert!((winner.distance_sq - (0.01 + 0.04)).abs() < 1e-6);
    // eta(0) = 0.5: (1, 1) moves half-way to (0.9, 0.8).
    assert!((c.prototypes()[1] - SVector::from([0.95, 0.9])).norm() < 1e-6);
    assert_eq!(c.prototypes()[0], SVector::<f32, 2>::zeros(), "losers stay");
    // eta(2) = 0.5 * 0.1^(2/4); from step 4 on it is 0.05.
    c.learn(&SVector::from([0.0, 0.0]));
    let before = c.prototypes()[2];
    c.learn(&SVector::from([0.0, 2.0]));
    let eta = 0.5 * 0.1f32.powf(0.5);
    let moved = before + (SVector::from([0.0, 2.0]) - before) * eta;
    assert!((c.prototypes()[2] - moved).norm() < 1e-6);
    assert!(c.learn(&SVector::from([f32::NAN, 0.0])).is_none());
    assert_eq!(c.step(), 3, "a sample with no winner is not a step");
}

fn som_file(rows: u16, cols: u16, prototypes: Vec<f32>) -> ModelFile {
    let params = SomParams {
        rows,
        cols,
        learning_rate: Decay {
            initial: 0.5,
            final_value: 0.5,
        },
        radius: Decay {
            initial: 1.0,
            final_value: 1.0,
        },
        steps: 10,
        step: 0,
    };
    let units = rows * cols;
    let dims = params.lattice_dims() as u16;
    let mut weights = prototypes;
    if dims == 2 {
        weights.extend((0..units as usize).map(|j| params.position(j).0));
    }
    weights.extend((0..units as usize).map(|j| params.position(j).1));
    file(
        NetworkKind::Som,
        vec![
            layer(1, units, Activation::Linear, false),
            layer(units, dims, Activation::Linear, false),
        ],
        &params.to_params(),
        weights,
    )
}

#[test]
fn som_moves_each_unit_by_its_gaussian_neighbourhood() {
    let model = som_file(1, 3, vec![0.0, 1.0, 2.0]);
    let mut som: Som<1, 3> = with_view(&model, Som::from_model).unwrap();
    let bmu = som.learn(&SVector::from([0.2])).unwrap();
    assert_eq!((bmu.unit, bmu.second), (0, Some(1)));
    assert_eq!(bmu.position, (0.0, 0.0));
    // eta = 0.5, sigma = 1: h = exp(-d^2 / 2) for lattice distance d = 0, 1, 2.
    for (j, start) in [0.0f64, 1.0, 2.0].into_iter().enumerate() {
        let h = (-(j as f64).powi(2) / 2.0).exp();
        let want = start + 0.5 * h * (0.2 - start);
        let got = f64::from(som.prototypes()[j].x);
        assert!((got - want).abs() < 1e-6, "unit {j}: {got} vs {want}");
    }
    // The lattice layer must hold the grid positions.
    let mut shuffled = som_file(2, 2, vec![0.0; 4]);
    shuffled.weights.swap(4, 6);
    assert_eq!(
        shuffled.to_bytes().unwrap_err().to_string(),
        "invalid model: som unit 0: lattice coordinates differ from its grid position"
    );
}

/// A growing neural gas with capacity 4 in 1-D, `nodes` active, the given edges (age 0).
fn gng_file(
    prototypes: [f32; 4],
    nodes: u16,
    edges: &[(usize, usize)],
    interval: u32,
) -> ModelFile {
    let params = GngParams {
        winner_rate: 0.5,
        neighbour_rate: 0.25,
        max_age: 2,
        insertion_interval: interval,
        error_reduction: 0.5,
        error_decay: 0.9,
        nodes,
        phase: 0,
    };
    let mut weights = prototypes.to_vec();
    weights.extend([0.0; 4]);
    let mut ages = vec![-1.0f32; 16];
    for &(a, b) in edges {
        ages[a * 4 + b] = 0.0;
        ages[b * 4 + a] = 0.0;
    }
    weights.extend(ages);
    file(
        NetworkKind::GrowingNeuralGas,
        vec![
            layer(1, 4, Activation::Linear, true),
            layer(4, 4, Activation::Linear, false),
        ],
        &params.to_params(),
        weights,
    )
}

#[test]
fn gng_connects_moves_ages_and_inserts_as_fritzke_says() {
    let model = gng_file([0.0, 1.0, 0.0, 0.0], 2, &[], 2);
    let mut g: Gng<1, 4> = with_view(&model, Gng::from_model).unwrap();
    // Signal 1 at 0.2: s1 = 0, s2 = 1; no edges yet, so only s1 moves (by 0.5).
    let step = g.learn(&SVector::from([0.2])).unwrap();
    assert_eq!((step.winner, step.second, step.inserted), (0, 1, None));
    assert!((g.prototypes()[0].x - 0.1).abs() < 1e-7);
    assert_eq!(g.edges().collect::<Vec<_>>(), [(0, 1, 0)]);
    // error(0) = 0.04, then decayed by d = 0.9.
    assert!((g.errors()[0] - 0.036).abs() < 1e-7);
    // Signal 2 at 0.9: s1 = 1 (moves 0.5), neighbour 0 moves 0.25; edge aged then reset.
    let step = g.learn(&SVector::from([0.9])).unwrap();
    assert_eq!((step.winner, step.second), (1, 0));
    assert!((g.prototypes()[1].x - 0.95).abs() < 1e-7);
    assert!((g.prototypes()[0].x - 0.3).abs() < 1e-7);
    // lambda = 2: the second signal inserts r between q (largest error) and f.
    assert_eq!(step.inserted, Some(2));
    assert_eq!(g.nodes(), 3);
    let e = g.errors();
    // Before the insertion: error(0) = 0.036, error(1) = 0.01; q = 0, f = 1.
    // After: e_q = e_f... times alpha = 0.5, e_r = e_q, then all times d = 0.9.
    for (got, want) in [
        (e[0], 0.018 * 0.9),
        (e[1], 0.005 * 0.9),
        (e[2], 0.018 * 0.9),
    ] {
        assert!((got - want).abs() < 1e-7, "{got} vs {want}");
    }
    assert!((g.prototypes()[2].x - 0.625).abs() < 1e-7);
    let mut edges: Vec<_> = g.edges().map(|(a, b, _)| (a, b)).collect();
    edges.sort_unstable();
    assert_eq!(edges, [(0, 2), (1, 2)], "q-r and r-f replace q-f");
}

#[test]
fn gng_removes_old_edges_and_the_nodes_they_leave_alone() {
    // Nodes at 0, 1, 10; edges 0-1 and 0-2. Signals near 0 age 0-2 past max_age = 2.
    let model = gng_file([0.0, 1.0, 10.0, 0.0], 3, &[(0, 1), (0, 2)], 1000);
    let mut g: Gng<1, 4> = with_view(&model, Gng::from_model).unwrap();
    let mut removed = 0;
    for _ in 0..3 {
        removed += g.learn(&SVector::from([0.0])).unwrap().removed;
    }
    assert_eq!(removed, 1);
    assert_eq!(g.nodes(), 2);
    assert_eq!(
        g.edges().map(|(a, b, _)| (a, b)).collect::<Vec<_>>(),
        [(0, 1)]
    );
    assert!(
        g.prototypes().iter().all(|p| p.x < 5.0),
        "the node at 10 went"
    );
    // An inactive node with an edge is refused by the decoder.
    let bad = gng_file([0.0; 4], 2, &[(0, 3)], 10);
    assert_eq!(
        bad.to_bytes().unwrap_err().to_string(),
        "invalid model: growing-neural-gas node 3: negative error, or an inactive node with \
         an error or an edge"
    );
    assert_eq!(NO_EDGE, u16::MAX);
}

#[test]
fn gng_stops_growing_at_its_capacity() {
    let model = gng_file([0.0, 1.0, 0.0, 0.0], 2, &[], 1);
    let mut g: Gng<1, 4> = with_view(&model, Gng::from_model).unwrap();
    for k in 0..50 {
        g.learn(&SVector::from([(k % 7) as f32 / 7.0]));
        assert!(g.nodes() <= 4);
    }
    assert_eq!(g.nodes(), 4);
}

#[test]
fn infinite_inputs_move_no_prototype() {
    let model = competitive_file(vec![0.0, 0.0, 1.0, 1.0, 0.0, 1.0], 3);
    let mut c: Competitive<2, 3> = with_view(&model, Competitive::from_model).unwrap();
    let mut som: Som<1, 3> =
        with_view(&som_file(1, 3, vec![0.0, 1.0, 2.0]), Som::from_model).unwrap();
    let mut g: Gng<1, 4> =
        with_view(&gng_file([0.0, 1.0, 0.0, 0.0], 2, &[], 3), Gng::from_model).unwrap();
    let (c0, som0, g0) = (c.clone(), som.clone(), g.clone());
    for bad in [f32::INFINITY, f32::NEG_INFINITY, f32::NAN] {
        assert!(c.learn(&SVector::from([bad, 0.0])).is_none());
        assert!(som.learn(&SVector::from([bad])).is_none());
        assert!(g.learn(&SVector::from([bad])).is_none());
    }
    assert_eq!((c, som, g), (c0, som0, g0));
}

proptest! {
    #[test]
    fn no_input_makes_any_type_panic(
        values in proptest::collection::vec(
            prop_oneof![any::<f32>(), -10.0f32..10.0, Just(f32::NAN), Just(f32::INFINITY)],
            1..40,
        ),
    ) {
        let mut p: Perceptron<2, 1> =
            with_view(&perceptron_file(vec![0.0; 3]), Perceptron::from_model).unwrap();
        let params = LinearNeuronParams {
            learning_rate: 0.5,
            normalised: true,
            regularisation: 0.0,
            horizon: 2,
        };
        let mut predictor: OnlinePredictor<2, 4> =
            with_view(&lms_file(params, 2), OnlinePredictor::from_model).unwrap();
        let mut esn: EchoState<1, 3, 1, 2> =
            with_view(&esn_file(1.0), EchoState::from_model).unwrap();
        let mut c: Competitive<2, 3> = with_view(
            &competitive_file(vec![0.0, 0.0, 1.0, 1.0, 0.0, 1.0], 3),
            Competitive::from_model,
        )
        .unwrap();
        let mut som: Som<1, 3> =
            with_view(&som_file(1, 3, vec![0.0, 1.0, 2.0]), Som::from_model).unwrap();
        let mut g: Gng<1, 4> =
            with_view(&gng_file([0.0, 1.0, 0.0, 0.0], 2, &[], 3), Gng::from_model).unwrap();
        for pair in values.windows(2) {
            let x2 = SVector::from([pair[0], pair[1]]);
            let x1 = SVector::from([pair[0]]);
            p.learn(&x2, &SVector::from([pair[1]]));
            predictor.step(pair[0]);
            esn.step_with::<Exact>(&x1);
            c.learn(&x2);
            som.learn(&x1);
            g.learn(&x1);
            prop_assert!(g.nodes() >= 2 && g.nodes() <= 4);
        }
        // Whatever came in, the prototypes stay finite (non-finite inputs are skipped).
        prop_assert!(c.prototypes().iter().all(|p| p.iter().all(|v| v.is_finite())));
        prop_assert!(som.prototypes().iter().all(|p| p.x.is_finite()));
        prop_assert!(g.prototypes().iter().all(|p| p.x.is_finite()));
    }
}
