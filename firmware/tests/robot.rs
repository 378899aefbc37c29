//! The firmware's robot parts on the host: the `Mlp` learning step, the movement-primitive
//! rollout and its online feedback, the differential inverse-kinematics loop.
//!
//! Numeric checks name the kernel (`*_with::<Exact>`): the default kernel follows the
//! `fast-math` feature, which a workspace build could unify in.

use nalgebra::{SVector, Vector2, Vector3};
use neurocan_firmware::nn::{Exact, Mlp, Trainable};
use neurocan_firmware::robot::differential_ik::{self, Adaptation, CirclePath, DifferentialIk};
use neurocan_firmware::robot::dmp::{DmpState, Feedback, MovementPrimitive, Phase};
use neurocan_shared::kinematics::planar::ThreeLink;
use neurocan_shared::model::movement_primitive::MovementPrimitiveError;
use neurocan_shared::model::{
    decode, Activation, Affine, DecodeError, Field, Interval, Layer, ModelFile, NetworkKind,
};

/// A 2-4-2 net with non-trivial normalisation.
fn small_net() -> Mlp<2, 4, 2> {
    let weights: Vec<f32> = (0..(2 * 4 + 4 + 4 * 2 + 2))
        .map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.1)
        .collect();
    let mut file = ModelFile::mlp("small", 2, 4, 2, Activation::Tanh, true, weights);
    file.input_norm = vec![
        Affine {
            offset: 0.5,
            scale: 2.0,
        };
        2
    ];
    file.output_denorm = vec![
        Affine {
            offset: 1.0,
            scale: 0.5,
        };
        2
    ];
    let bytes = file.to_bytes().unwrap();
    Mlp::from_model(&decode(&bytes).unwrap()).unwrap()
}

fn normalised_loss(net: &Mlp<2, 4, 2>, x: &SVector<f32, 2>, t: &SVector<f32, 2>) -> f32 {
    // Outputs are de-normalised by scale 0.5: the normalised error is twice the raw one.
    let e = (net.forward_with::<Exact>(x).output - t) / 0.5;
    0.5 * e.norm_squared()
}

#[test]
fn a_learning_step_reports_the_loss_before_it_and_lowers_it() {
    let x = SVector::from([0.7f32, 0.2]);
    let t = SVector::from([1.3f32, 0.6]);
    for trainable in [Trainable::OutputLayer, Trainable::AllLayers] {
        let mut net = small_net();
        let before = normalised_loss(&net, &x, &t);
        let reported = net
            .learn_step_with::<Exact>(&x, &t, 0.05, trainable)
            .unwrap();
        assert!((reported - before).abs() <= 1e-6 * before.max(1.0));
        let after = normalised_loss(&net, &x, &t);
        assert!(after < before, "{trainable:?}: {before} -> {after}");
        // Repeated steps fit the single sample.
        for _ in 0..2000 {
            net.learn_step_with::<Exact>(&x, &t, 0.05, trainable);
        }
        assert!(normalised_loss(&net, &x, &t) < 1e-8, "{trainable:?}");
    }
}

#[test]
fn a_small_step_lowers_the_loss_by_rate_times_gradient_squared() {
    // First order: E(w − η∇E) = E − η‖∇E‖² + O(η²). The gradient norm is measured by the
    // loss drop of two step sizes, so the check needs no second gradient implementation:
    // the drop per unit rate must agree between η and η/2 (to O(η)).
    let x = SVector::from([0.3f32, -0.4]);
    let t = SVector::from([0.2f32, 1.9]);
    let drop = |rate: f32| {
        let mut net = small_net();
        let before = normalised_loss(&net, &x, &t);
        net.learn_step_with::<Exact>(&x, &t, rate, Trainable::AllLayers);
        (before - normalised_loss(&net, &x, &t)) / rate
    };
    let (coarse, fine) = (drop(2e-3), drop(1e-3));
    assert!(coarse > 0.0);
    assert!((coarse - fine).abs() < 0.02 * fine, "{coarse} vs {fine}");
}

#[test]
fn output_layer_steps_leave_the_hidden_layer_alone() {
    let mut net = small_net();
    let x = SVector::from([0.1f32, 0.9]);
    let hidden = net.forward_with::<Exact>(&x).hidden;
    net.learn_step_with::<Exact>(&x, &SVector::from([3.0, -1.0]), 0.1, Trainable::OutputLayer);
    assert_eq!(net.forward_with::<Exact>(&x).hidden, hidden);
}

#[test]
fn non_finite_samples_and_rates_change_nothing() {
    let net = small_net();
    let x = SVector::from([0.1f32, 0.9]);
    let t = SVector::from([1.0f32, 1.0]);
    let cases = [
        (SVector::from([f32::NAN, 0.0]), t, 0.1),
        (x, SVector::from([0.0, f32::INFINITY]), 0.1),
        (x, t, f32::NAN),
        (x, t, 0.0),
        (x, t, -0.1),
        // Overflowing gradient: the step would make the weights infinite.
        (x, SVector::from([3e38, 0.0]), 1e30),
    ];
    for (x, t, rate) in cases {
        let mut copy = net.clone();
        assert_eq!(
            copy.learn_step_with::<Exact>(&x, &t, rate, Trainable::AllLayers),
            None
        );
        assert_eq!(copy, net);
    }
}

/// A discrete primitive for two degrees of freedom from (0.1, 0.2) to (0.4, 0.0), with
/// every forcing weight `w`.
fn discrete_file(w: f32) -> ModelFile {
    let n = 5usize;
    let centres: Vec<f32> = (0..n).map(|i| libm::expf(-6.9 * i as f32 / 4.0)).collect();
    let mut weights = centres;
    weights.extend([0.1f32; 5]);
    weights.extend(vec![w; 2 * n]);
    ModelFile {
        format_version: neurocan_shared::model::FORMAT_VERSION,
        kind: NetworkKind::MovementPrimitive,
        name: "test-discrete".into(),
        provenance: "firmware tests".into(),
        layers: vec![
            Layer {
                inputs: 1,
                outputs: n as u16,
                activation: Activation::Gaussian,
                bias: true,
            },
            Layer {
                inputs: n as u16,
                outputs: 2,
                activation: Activation::Linear,
                bias: false,
            },
        ],
        input_norm: vec![Affine::IDENTITY],
        output_denorm: vec![
            Affine {
                offset: 0.1,
                scale: 0.3,
            },
            Affine {
                offset: 0.2,
                scale: -0.2,
            },
        ],
        envelope: vec![Interval { min: 0.0, max: 1.0 }],
        params: vec![0.0, 1.0, 25.0, 6.25, 6.9],
        input_signals: String::new(),
        output_signals: String::new(),
        weights,
    }
}

fn primitive<const D: usize, const N: usize>(
    file: &ModelFile,
) -> Result<MovementPrimitive<D, N>, MovementPrimitiveError> {
    let bytes = file.to_bytes().unwrap();
    MovementPrimitive::from_model(&decode(&bytes).unwrap())
}

#[test]
fn primitives_of_other_sizes_or_kinds_are_refused_by_name() {
    let file = discrete_file(0.0);
    assert!(primitive::<2, 5>(&file).is_ok());
    assert_eq!(
        primitive::<3, 5>(&file).unwrap_err(),
        MovementPrimitiveError::Model(DecodeError::ShapeMismatch {
            field: Field::Outputs,
            expected: 3,
            found: 2
        })
    );
    assert_eq!(
        primitive::<2, 6>(&file).unwrap_err().to_string(),
        "movement primitive: shape mismatch in hidden units: expected 6, found 5"
    );
    let mlp = ModelFile::mlp("m", 1, 5, 2, Activation::Tanh, false, vec![0.0; 20]);
    assert!(matches!(
        primitive::<2, 5>(&mlp).unwrap_err(),
        MovementPrimitiveError::Model(DecodeError::WrongKind { .. })
    ));
}

fn rollout<const N: usize>(
    primitive: &MovementPrimitive<2, N>,
    state: &mut DmpState<2>,
    feedback: &Feedback,
    steps: usize,
) -> Vec<SVector<f32, 2>> {
    (0..steps)
        .map(|_| primitive.step_with::<Exact>(state, feedback, None).position)
        .collect()
}

#[test]
fn without_forcing_a_discrete_primitive_is_a_critically_damped_spring_to_the_goal() {
    let p = primitive::<2, 5>(&discrete_file(0.0)).unwrap();
    let goal = p.goal();
    assert_eq!(goal, SVector::from([0.4f32, 0.0]));
    let mut state = p.start_at(p.offset());
    let path = rollout(&p, &mut state, &Feedback::open_loop(0.001), 3000);
    // β_z = α_z / 4: critically damped, so each coordinate moves monotonically to the goal.
    for k in 0..2 {
        let direction = (goal[k] - p.offset()[k]).signum();
        for pair in path.windows(2) {
            assert!((pair[1][k] - pair[0][k]) * direction >= -1e-7);
        }
    }
    assert!((path[2999] - goal).norm() < 1e-4);
    // The phase decays as exp(−α_u t / τ): after τ = 1 s it is e^(−6.9) ≈ 1e-3.
    let Phase::Discrete { u } = state.phase else {
        panic!("discrete state")
    };
    assert!((u - libm::expf(-6.9 * 3.0)).abs() < 1e-5, "{u}");
}

#[test]
fn forcing_shapes_the_path_and_the_goal_is_still_reached() {
    let plain = primitive::<2, 5>(&discrete_file(0.0)).unwrap();
    let forced = primitive::<2, 5>(&discrete_file(40.0)).unwrap();
    let feedback = Feedback::open_loop(0.002);
    let mut a = plain.start_at(plain.offset());
    let mut b = forced.start_at(forced.offset());
    let pa = rollout(&plain, &mut a, &feedback, 2500);
    let pb = rollout(&forced, &mut b, &feedback, 2500);
    let widest = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (x - y).norm())
        .fold(0.0f32, f32::max);
    assert!(widest > 0.01, "forcing changed the path by {widest}");
    assert!((pb[2499] - forced.goal()).norm() < 1e-3);
}

#[test]
fn holding_the_arm_stops_the_phase_until_it_is_released() {
    let p = primitive::<2, 5>(&discrete_file(20.0)).unwrap();
    let feedback = Feedback {
        dt: 0.01,
        phase_stop_gain: 200.0,
        position_coupling: 10.0,
        goal_rate: 0.0,
    };
    let phase_after = |hold: bool| {
        let mut state = p.start_at(p.offset());
        let mut arm = state.position;
        let mut slowest = 1.0f32;
        for step in 0..60 {
            let out = p.step_with::<Exact>(&mut state, &feedback, Some(&arm));
            slowest = slowest.min(out.phase_rate);
            if !(hold && (10..50).contains(&step)) {
                arm = out.position;
            }
        }
        let Phase::Discrete { u } = state.phase else {
            panic!("discrete state")
        };
        (u, slowest)
    };
    let (free, free_rate) = phase_after(false);
    let (held, held_rate) = phase_after(true);
    assert_eq!(
        free_rate, 1.0,
        "an arm that follows exactly never slows the phase"
    );
    assert!(held_rate < 0.5, "{held_rate}");
    assert!(held > 2.0 * free, "held {held}, free {free}");
}

#[test]
fn a_filtered_goal_change_keeps_the_acceleration_continuous() {
    let p = primitive::<2, 5>(&discrete_file(10.0)).unwrap();
    let jump = |goal_rate: f32| {
        let feedback = Feedback {
            goal_rate,
            ..Feedback::open_loop(0.01)
        };
        let mut state = p.start_at(p.offset());
        let mut previous = SVector::zeros();
        let mut jump_at_change = 0.0f32;
        for step in 0..200 {
            if step == 80 {
                state.set_goal(SVector::from([0.5, 0.1]));
            }
            let out = p.step_with::<Exact>(&mut state, &feedback, None);
            if (80..=81).contains(&step) {
                jump_at_change = jump_at_change.max((out.acceleration - previous).norm());
            }
            previous = out.acceleration;
        }
        (jump_at_change, state.goal)
    };
    let (unfiltered, goal) = jump(0.0);
    let (filtered, filtered_goal) = jump(10.0);
    assert_eq!(goal, SVector::from([0.5, 0.1]));
    assert!((filtered_goal - goal).norm() < 1e-3);
    // Unfiltered, the acceleration jumps by α_z β_z Δg / τ² (156 × 0.14 ≈ 22 m/s²) in one
    // step; filtered, the goal moves λ dt = 10 % of the way per step, so the jump is at
    // most about a tenth of that.
    assert!(unfiltered > 20.0, "{unfiltered}");
    assert!(
        filtered < 0.15 * unfiltered,
        "acceleration change at the goal change: filtered {filtered}, unfiltered {unfiltered}"
    );
}

#[test]
fn a_rhythmic_primitive_spirals_onto_its_cycle() {
    let mut file = discrete_file(0.0);
    file.layers[0].inputs = 2;
    file.input_norm = vec![Affine::IDENTITY; 2];
    file.envelope = vec![
        Interval {
            min: -1.0,
            max: 1.0
        };
        2
    ];
    file.params = vec![1.0, 2.0, 25.0, 6.25, 3.0, 0.05];
    let mut weights: Vec<f32> = (0..5)
        .flat_map(|i| {
            let a = core::f32::consts::TAU * i as f32 / 5.0;
            [libm::cosf(a), libm::sinf(a)]
        })
        .collect();
    weights.extend([0.6f32; 5]);
    weights.extend((0..10).map(|i| if i % 5 == 0 { 30.0 } else { -5.0 }));
    file.weights = weights;
    let p = primitive::<2, 5>(&file).unwrap();
    let mut state = p.start_at(SVector::from([0.0, 0.0]));
    let feedback = Feedback::open_loop(0.005);
    let path = rollout(&p, &mut state, &feedback, 4000);
    let Phase::Rhythmic { angle, radius } = state.phase else {
        panic!("rhythmic state")
    };
    assert!((radius - 1.0).abs() < 1e-3, "{radius}");
    assert!((0.0..core::f32::consts::TAU).contains(&angle));
    // Periodic: after the transient, one period (2 s = 400 steps) later it repeats.
    let drift = (path[3999] - path[3599]).norm();
    assert!(drift < 1e-3, "{drift}");
    let swing = path[3600..]
        .iter()
        .map(|y| (y - path[3600]).norm())
        .fold(0.0f32, f32::max);
    assert!(swing > 0.01, "the cycle has an amplitude ({swing})");
}

#[test]
fn a_nan_measurement_propagates_without_a_panic() {
    let p = primitive::<2, 5>(&discrete_file(1.0)).unwrap();
    let mut state = p.start_at(p.offset());
    let feedback = Feedback {
        phase_stop_gain: 10.0,
        ..Feedback::open_loop(0.01)
    };
    let nan = SVector::from([f32::NAN, 0.0]);
    let out = p.step_with::<Exact>(&mut state, &feedback, Some(&nan));
    assert!(out.phase_rate.is_nan());
    // The forcing guards its division: a NaN phase gives no forcing, not a panic.
    assert_eq!(
        p.forcing_with::<Exact>(&Phase::Discrete { u: f32::NAN }),
        SVector::<f32, 2>::zeros()
    );
}

#[test]
fn feedback_settings_are_checked_by_name() {
    assert!(Feedback::open_loop(0.01).validate().is_ok());
    assert!(Feedback::open_loop(0.0).validate().is_err());
    let bad = Feedback {
        goal_rate: -1.0,
        ..Feedback::open_loop(0.01)
    };
    assert_eq!(
        bad.validate().unwrap_err().to_string(),
        "dmp feedback: goal_rate must be finite and >= 0"
    );
}

#[test]
fn the_circle_path_repeats_every_lap() {
    let path = CirclePath {
        centre: Vector2::new(0.4, 0.1),
        radius: 0.05,
        points: 12,
    };
    assert!((path.target(0) - Vector2::new(0.45, 0.1)).norm() < 1e-15);
    assert_eq!(path.target(3), path.target(15));
    assert!((path.target(3) - Vector2::new(0.4, 0.15)).norm() < 1e-15);
}

#[test]
fn tracking_adapts_the_net_from_every_move() {
    // An untrained net: the loop runs and reports every move; adaptation learns from each
    // move (its loss is how far the net's answer for the reached tip is from what it
    // commanded for the target) and changes the weights; without it they stay.
    let weights: Vec<f32> = (0..(7 * 4 + 4 + 4 * 3 + 3))
        .map(|i| ((i * 5 % 13) as f32 - 6.0) * 0.05)
        .collect();
    let file = ModelFile::mlp("untrained", 7, 4, 3, Activation::Tanh, true, weights);
    let bytes = file.to_bytes().unwrap();
    let net: Mlp<7, 4, 3> = Mlp::from_model(&decode(&bytes).unwrap()).unwrap();
    let adaptation = Adaptation {
        rate: 0.1,
        trainable: Trainable::AllLayers,
    };
    let arm = ThreeLink::new(0.3, 0.25, 0.15).unwrap();
    let path = CirclePath {
        centre: Vector2::new(0.4, 0.1),
        radius: 0.05,
        points: 12,
    };
    let mut frozen = DifferentialIk::new(net.clone(), adaptation);
    let mut steps = Vec::new();
    differential_ik::track(
        &mut frozen,
        &arm,
        &path,
        Vector3::new(0.1, 0.5, 0.2),
        12,
        false,
        |s| steps.push(*s),
    );
    assert_eq!(steps.len(), 12);
    assert!(steps.iter().all(|s| s.loss.is_none()));
    assert_eq!(frozen.net(), &net);
    for s in &steps {
        let exact = arm.forward(&s.joints.map(f64::from));
        assert!(((exact - s.target).norm() - s.error).abs() < 1e-12);
    }
    let mut learning = DifferentialIk::new(net.clone(), adaptation);
    let mut losses = Vec::new();
    differential_ik::track(
        &mut learning,
        &arm,
        &path,
        Vector3::new(0.1, 0.5, 0.2),
        12,
        true,
        |s| losses.push(s.loss),
    );
    assert!(losses.iter().all(|l| l.is_some_and(|l| l > 0.0)));
    assert_ne!(learning.net(), &net);
}
