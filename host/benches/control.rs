//! One NCTC control step on the host: the law, `n_CR` and `n_u` (both `Mlp<5, 20, 1>`), the
//! envelope checks and the saturation, with the default activation kernel of the host build
//! (the `fast-math` feature is on for benches) and the exact one.
//!
//! Both nets are the golden 5-20-1 model of `tests/golden/` (trained-like weights). States
//! cycle through 64 points inside its envelope, so every step runs the nominal law (the
//! setup checks that no step falls back). Multiply-adds per step:
//! `Nctc::<20>::MULTIPLY_ADDS` = 2 · (5·20 + 20·1) + 9 = 249, plus 40 `tanh` (`nctc_step`,
//! NCTC with integral action); with arm feedback a third `n_CR` pass generates the arm
//! reference: `MULTIPLY_ADDS_WITH_ARM` = 377, plus 60 `tanh` (`nctc_arm_step`).
//!
//! `cargo bench -p neurocan-host --bench control -- --warm-up-time 1 --measurement-time 3`
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use neurocan_firmware::control::{
    Controller, EnvelopePolicy, InverseNet, LqrConfig, Nctc, NctcConfig, PendulumState, Reference,
    SafeLaw,
};
use neurocan_shared::model::decode;

static NET: &[u8] = include_bytes!("../../tests/golden/mlp_5_20_1.ncan");

fn states() -> Vec<PendulumState> {
    (0..64)
        .map(|k| {
            let s = |i: usize, half: f32| {
                let phase = (k * 7 + i * 13) % 64;
                0.8 * half * (phase as f32 / 32.0 - 1.0)
            };
            PendulumState {
                alpha: s(1, 0.5),
                beta: s(2, 0.5),
                alpha_rate: s(3, 19.0),
                beta_rate: s(4, 6.0),
            }
        })
        .collect()
}

fn bench_step(c: &mut Criterion) {
    bench_config(c, "nctc_step", [0.0, 0.0]);
    bench_config(c, "nctc_arm_step", [0.1, 0.5]);
}

fn bench_config(c: &mut Criterion, name: &str, arm_gains: [f32; 2]) {
    let view = decode(NET).expect("golden model decodes");
    let net = InverseNet::from_model(&view).expect("golden model is 5-20-1");
    let config = NctcConfig {
        l0: 100.0,
        l1: 20.0,
        ki: 5.0,
        integral_limit: 0.5,
        arm_gains,
        // Inside the golden model's first-input envelope (±2.4).
        pendulum_accel_limit: 2.0,
        arm_accel_limit: 2.0,
        period: 0.01,
        torque_limit: 30.0,
        fallback: SafeLaw::Lqr(LqrConfig {
            gains: [-1.0, -40.0, -4.0, -7.0],
            period: 0.01,
            torque_limit: 30.0,
        }),
        envelope_policy: EnvelopePolicy::Fallback,
    };
    let mut nctc: Nctc = Nctc::new(config, net.clone(), net).expect("valid config");
    let xs = states();
    let reference = Reference::default();
    for x in &xs {
        let out = nctc.step(x, &reference);
        assert!(
            !out.flags.fallback,
            "bench state {x:?} is outside the envelope"
        );
    }
    println!(
        "{name}: {} multiply-adds",
        if arm_gains == [0.0, 0.0] {
            Nctc::<20>::MULTIPLY_ADDS
        } else {
            Nctc::<20>::MULTIPLY_ADDS_WITH_ARM
        }
    );
    let mut k = 0;
    c.bench_function(name, |b| {
        b.iter(|| {
            k = (k + 1) & 63;
            nctc.step(black_box(&xs[k]), black_box(&reference))
        })
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
