//! The robot demos' figures against bounds stated here, each with where it comes from (not
//! against the demos' own output), on the quick configurations `cargo xtask train` runs.
//!
//! | figure | bound | source of the bound |
//! |---|---|---|
//! | kinematics identities | per check, 1e-12 … 1e-9 m | `robot::kinematics` module table (rounding, finite differences, the FK∘IK < 1e-9 m) |
//! | learned IK mean tip error | < 5.5 mm | 1 % of the arm's 0.55 m reach; the lecture's soft 6-DOF arm reached 5.58 mm, a rigid 2-DOF arm with exact data must not do worse |
//! | adaptive IK, adapted | < 1.05 mm and < a third of before | a tenth of the 10.5 mm between targets; adaptation must remove most of the change's error |
//! | adaptive IK, before | > 2 × nominal | the 10 % longer link must show, or the test shows nothing |
//! | head peak-to-peak after learning | < 2° on every axis | the lecture's result on the SABIAN robot |
//! | head peak-to-peak before learning | > 2° in pitch | feedback alone must not meet it, or learning is not what does |
//! | primitive reproduction (max) | < 10 mm | the planner's clearance margin: within it, the reproduced path stays collision-free |
//! | `f32` firmware rollout against `f64` reference | < 0.01 mm | 300 steps of `f32` rounding (ulp 3e-8 m at 0.5 m) |
//! | chain tracking (max) | < 10 mm, clearance > 0 | the same margin; the executed path must not touch an obstacle |
//! | the firmware's learning step | = the `f64` gradient step to f32 rounding | back-propagation is the exact gradient (`train::jacobian`) |

use nalgebra::{DMatrix, SVector, Vector2};
use neurocan_firmware::nn::{Exact, Mlp, Trainable};
use neurocan_host::reference::ReferenceMlp;
use neurocan_host::robot::config::{AdaptiveIkConfig, HeadConfig, LearnedIkConfig, PlanConfig};
use neurocan_host::robot::dmp::{self, Demonstration, DmpError};
use neurocan_host::robot::plan::{self, World};
use neurocan_host::robot::{adaptive_ik, chain, firmware_mlp, head, kinematics, learned_ik};
use neurocan_host::train::{jacobian, Samples};
use neurocan_shared::model::Activation;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The planner's clearance margin (m): the tolerance of every executed path.
const MARGIN: f64 = 0.01;

#[test]
fn the_margin_here_is_the_planners() {
    assert_eq!(PlanConfig::new(true).margin, MARGIN);
}

#[test]
fn every_kinematics_identity_holds() {
    for check in kinematics::run(300, 7) {
        assert!(
            check.passed(),
            "{}: {:e} >= {:e}",
            check.name,
            check.worst,
            check.bound
        );
    }
}

#[test]
fn learned_inverse_kinematics_is_within_one_percent_of_the_reach() {
    let result = learned_ik::run(&LearnedIkConfig::new(true), 1).unwrap();
    let reach = 0.30 + 0.25;
    assert!(
        result.spread.mean < 0.01 * reach,
        "mean tip error {} mm",
        result.spread.mean * 1e3
    );
    // The test grid covers the learned workspace, not a corner of it: the annular sector
    // is about half of its bounding box.
    let tested = result.map.tested().len();
    assert!(
        tested > result.map.cells * result.map.cells / 3,
        "{tested} points"
    );
}

#[test]
fn adaptation_recovers_the_tracking_after_the_link_change() {
    let result = adaptive_ik::run(&AdaptiveIkConfig::new(true), 1).unwrap();
    let spacing = neurocan_host::robot::config::TRACK_PATH.radius * std::f64::consts::TAU
        / f64::from(neurocan_host::robot::config::TRACK_PATH.points);
    assert!(
        result.before.mean > 2.0 * result.nominal.mean,
        "before {:?}, nominal {:?}",
        result.before,
        result.nominal
    );
    assert!(
        result.after.mean < 0.1 * spacing,
        "after {:?}",
        result.after
    );
    assert!(
        result.after.mean < result.before.mean / 3.0,
        "after {:?}, before {:?}",
        result.after,
        result.before
    );
}

#[test]
fn the_differential_samples_obey_the_joint_step_limit_and_the_direct_model() {
    let config = AdaptiveIkConfig::new(true);
    let arm = adaptive_ik::nominal_arm();
    let envelope = adaptive_ik::joint_envelope(&config).unwrap();
    let rest = adaptive_ik::rest_posture().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = adaptive_ik::samples(&arm, &envelope, &rest, &config, &mut rng);
    for k in 0..s.len() {
        let q = nalgebra::Vector3::from_fn(|i, _| s.inputs[(k, i)]);
        let next = nalgebra::Vector3::from_fn(|i, _| s.targets[(k, i)]);
        assert!((next - q).amax() < config.max_joint_step);
        let x = Vector2::new(s.inputs[(k, 3)], s.inputs[(k, 4)]);
        let x_next = Vector2::new(s.inputs[(k, 5)], s.inputs[(k, 6)]);
        assert!((arm.forward(&q) - x).norm() < 1e-15);
        assert!((arm.forward(&next) - x_next).norm() < 1e-15);
        assert!((x_next - x).norm() < config.max_tip_step * 1.05);
    }
}

#[test]
fn the_head_stays_within_two_degrees_after_learning() {
    let result = head::run(&HeadConfig::new(true), 1).unwrap();
    let two_degrees = 2f64.to_radians();
    for axis in 0..3 {
        assert!(
            result.after[axis] < two_degrees,
            "axis {axis}: {}° after learning",
            result.after[axis].to_degrees()
        );
    }
    assert!(
        result.before[1] > two_degrees,
        "pitch before learning {}°",
        result.before[1].to_degrees()
    );
}

fn assert_collision_free(world: &World, waypoints: &[Vector2<f64>], config: &PlanConfig) {
    assert_eq!(waypoints.first(), Some(&config.start));
    assert_eq!(waypoints.last(), Some(&config.goal));
    // Independently of the planners' edge checks: every point 2 mrad apart keeps the margin.
    for q in plan::densify(waypoints, 0.002) {
        assert!(world.joints.contains(&q), "{q:?} leaves the joint box");
        assert!(world.clearance(&q) >= config.margin, "{q:?} is too close");
    }
}

#[test]
fn both_planners_find_collision_free_reproducible_paths() {
    let config = PlanConfig::new(true);
    let world = World::new(&config);
    let plans = plan::run(&config, 1).unwrap();
    for p in [&plans.rrt, &plans.prm] {
        assert_collision_free(&world, &p.waypoints, &config);
        // Shortcuts never lengthen; nothing is shorter than the straight line.
        assert!(p.length <= p.raw_length + 1e-12);
        assert!(p.length >= (config.goal - config.start).norm());
        // The straight line collides, so the path must go round.
        assert!(p.waypoints.len() > 2);
    }
    let mut checks = 0;
    assert!(!world.edge_free(&config.start, &config.goal, config.resolution, &mut checks));
    let again = plan::run(&config, 1).unwrap();
    assert_eq!(again.rrt.waypoints, plans.rrt.waypoints);
    assert_eq!(again.prm.waypoints, plans.prm.waypoints);
}

#[test]
fn a_star_finds_the_shortest_route_of_a_small_graph() {
    // A square with a diagonal shortcut that is longer than going round one side is not.
    let points = [
        Vector2::new(0.0, 0.0),
        Vector2::new(1.0, 0.0),
        Vector2::new(1.0, 1.0),
        Vector2::new(0.0, 1.0),
        Vector2::new(0.5, 0.5),
    ];
    let mut edges = vec![Vec::new(); 5];
    let mut join = |a: usize, b: usize, cost: f64| {
        edges[a].push((b, cost));
        edges[b].push((a, cost));
    };
    join(0, 1, 1.0);
    join(1, 2, 1.0);
    join(0, 3, 1.0);
    join(3, 2, 1.0);
    join(0, 4, 0.8);
    join(4, 2, 0.8);
    assert_eq!(plan::a_star(&points, &edges, 0, 2), Some(vec![0, 4, 2]));
    edges[4].clear();
    edges[0].retain(|&(n, _)| n != 4);
    let route = plan::a_star(&points, &edges, 0, 2).unwrap();
    assert_eq!(route.len(), 3);
    edges[1].clear();
    edges[3].clear();
    edges[0].clear();
    assert_eq!(plan::a_star(&points, &edges, 0, 2), None);
}

#[test]
fn primitives_reproduce_their_demonstrations_within_the_margin() {
    let config = neurocan_host::robot::config::DmpConfig::new(true);
    let fig = dmp::run(&config, &PlanConfig::new(true), 1).unwrap();
    assert!(fig.discrete.max < MARGIN, "discrete {:?}", fig.discrete);
    assert!(
        fig.rhythmic_cycle.max < MARGIN && fig.rhythmic_transient.max < MARGIN,
        "rhythmic {:?} {:?}",
        fig.rhythmic_transient,
        fig.rhythmic_cycle
    );
    assert!(
        fig.firmware_vs_reference < 1e-5,
        "{}",
        fig.firmware_vs_reference
    );
    let (free, held) = fig.phase_free_and_held;
    assert!(held > 2.0 * free, "phase held {held}, free {free}");
    let (jump, filtered) = fig.goal_jump;
    // λ dt = 0.1: the filter moves the goal a tenth of the way in the first step.
    assert!(
        filtered < 0.2 * jump,
        "filtered {filtered}, unfiltered {jump}"
    );
}

#[test]
fn demonstrations_that_cannot_be_learned_are_refused_by_name() {
    let config = neurocan_host::robot::config::DmpConfig::new(true);
    let still = Demonstration {
        dt: 0.01,
        positions: (0..50).map(|k| [0.1 + 0.001 * f64::from(k), 0.2]).collect(),
    };
    assert_eq!(
        dmp::learn_discrete(&still, 10, &config).unwrap_err(),
        DmpError::NoMovement {
            dof: 1,
            distance: 0.0
        }
    );
    let short = Demonstration {
        dt: 0.01,
        positions: vec![[0.0, 0.0]; 5],
    };
    assert_eq!(
        dmp::learn_discrete(&short, 10, &config)
            .unwrap_err()
            .to_string(),
        "the demonstration has 5 samples, at least 10 are needed"
    );
    assert!(matches!(
        dmp::learn_rhythmic(&still, 10, &config).unwrap_err(),
        DmpError::NoCycle { .. }
    ));
}

#[test]
fn the_chain_tracks_the_plan_within_the_margin_without_touching_an_obstacle() {
    let result = chain::run(true, 1).unwrap();
    assert!(result.tracking.max < MARGIN, "{:?}", result.tracking);
    assert!(result.clearance > 0.0, "clearance {}", result.clearance);
    assert_eq!(result.outside_envelope, 0);
    assert_eq!(result.tips.len(), result.demo.positions.len() - 1);
}

#[test]
fn the_firmware_learning_step_is_the_exact_gradient_step() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut net = ReferenceMlp::zeros(7, 5, 3, Activation::Tanh, true);
    let p: Vec<f64> = (0..net.parameter_count())
        .map(|_| rng.random_range(-0.8..0.8))
        .collect();
    net.set_parameters(&p);
    for (i, s) in net.input_norm.iter_mut().enumerate() {
        s.offset = 0.1 * i as f64;
        s.scale = 1.5;
    }
    for s in net.output_denorm.iter_mut() {
        s.offset = 0.3;
        s.scale = 0.7;
    }
    // Round to f32 once, as the model file does, so both sides start from the same weights.
    let file = net.to_model_file("grad", "test");
    let start = ReferenceMlp::from_model_file(&file).unwrap();
    let mut firmware: Mlp<7, 5, 3> = firmware_mlp(&file).unwrap();
    let x: Vec<f64> = (0..7).map(|_| rng.random_range(-1.0..1.0)).collect();
    let t: Vec<f64> = (0..3).map(|_| rng.random_range(-0.5..1.0)).collect();
    let rate = 0.05;
    let xs = SVector::<f32, 7>::from_iterator(x.iter().map(|&v| v as f32));
    let ts = SVector::<f32, 3>::from_iterator(t.iter().map(|&v| v as f32));
    firmware
        .learn_step_with::<Exact>(&xs, &ts, rate as f32, Trainable::AllLayers)
        .unwrap();
    // f64: w ← w − η Jᵀ(y_n − t_n), J = ∂y_n/∂w from the trainers' exact Jacobian; the
    // output bias stays (the firmware keeps it).
    let sample = Samples::new(
        DMatrix::from_row_slice(
            1,
            7,
            &x.iter().map(|&v| f64::from(v as f32)).collect::<Vec<_>>(),
        ),
        DMatrix::from_row_slice(
            1,
            3,
            &t.iter().map(|&v| f64::from(v as f32)).collect::<Vec<_>>(),
        ),
    )
    .unwrap();
    let j = jacobian::jacobian(&start, &sample);
    let y = start.predict(
        sample
            .inputs
            .row(0)
            .iter()
            .copied()
            .collect::<Vec<_>>()
            .as_slice(),
    );
    let residual: Vec<f64> = (0..3)
        .map(|o| (y[o] - sample.targets[(0, o)]) / start.output_denorm[o].scale)
        .collect();
    let mut stepped = start.parameters();
    let bias_from = stepped.len() - 3;
    for (k, w) in stepped.iter_mut().enumerate().take(bias_from) {
        let gradient: f64 = (0..3).map(|o| j[(o, k)] * residual[o]).sum();
        *w -= rate * gradient;
    }
    let mut expected = start.clone();
    expected.set_parameters(&stepped);
    for _ in 0..20 {
        let probe: Vec<f64> = (0..7).map(|_| rng.random_range(-1.0..1.0)).collect();
        let ps = SVector::<f32, 7>::from_iterator(probe.iter().map(|&v| v as f32));
        let got = firmware.forward_with::<Exact>(&ps).output;
        let want = expected.predict(
            &probe
                .iter()
                .map(|&v| f64::from(v as f32))
                .collect::<Vec<_>>(),
        );
        for o in 0..3 {
            assert!(
                (f64::from(got[o]) - want[o]).abs() < 1e-5,
                "output {o}: firmware {} vs f64 {}",
                got[o],
                want[o]
            );
        }
    }
    // And the step changed something measurable (a no-op would pass the loop above only
    // if the gradient were zero).
    let before = start.predict(&x);
    let after = expected.predict(&x);
    assert!((0..3).any(|o| (before[o] - after[o]).abs() > 1e-3));
}
