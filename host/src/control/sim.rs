//! Closed-loop simulation: a firmware controller (the very struct the MCU runs) in the
//! loop with a plant, at the controller's fixed period.
//!
//! The plant is anything that advances the state `[α, β, α̇, β̇]` (f64) by one control
//! period under a constant torque (zero-order hold); [`crate::control::experiment`] plugs
//! in the shared Furuta plant with its RK4 at its internal step. Each period the harness
//! measures the state (optionally adding Gaussian noise and delaying the measurement by
//! one sample), rounds it to f32 as the firmware sees it, calls `step`, and applies the
//! torque it returns.

use neurocan_firmware::control::{Controller, Reference, StepFlags};
use neurocan_firmware::twin;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The state `[α, β, α̇, β̇]` in f64.
pub type State = [f64; 4];

/// How to run a closed loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    /// Control period (s); the plant is advanced by this much per step.
    pub period: f64,
    /// Run length (s).
    pub duration: f64,
    /// Standard deviation of the Gaussian measurement noise per state component
    /// (rad, rad, rad/s, rad/s); zeros for none.
    pub noise_std: State,
    /// Whether the controller sees the previous sample's measurement (one sample of delay).
    pub delay: bool,
    /// Seed of the noise.
    pub seed: u64,
}

/// What a reference generator returns at time `t`, in f64.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReferencePoint {
    /// `β_d` (rad).
    pub beta: f64,
    /// `β̇_d` (rad/s).
    pub beta_rate: f64,
    /// `β̈_d` (rad/s²).
    pub beta_accel: f64,
}

/// The recorded closed-loop run: one entry per control period.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// Time of each sample (s).
    pub time: Vec<f64>,
    /// True plant state at each sample.
    pub state: Vec<State>,
    /// Reference at each sample.
    pub reference: Vec<ReferencePoint>,
    /// Torque applied over the following period (N·m).
    pub torque: Vec<f64>,
    /// Controller flags of each step.
    pub flags: Vec<StepFlags>,
    /// Whether the plant state stayed finite for the whole run.
    pub finite: bool,
}

impl Trace {
    /// The sample spacing (s), zero for fewer than two samples.
    pub fn period(&self) -> f64 {
        match self.time.as_slice() {
            [a, b, ..] => b - a,
            _ => 0.0,
        }
    }
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Run `controller` against `advance(state, torque, period) -> next state` from `x0`,
/// tracking `reference(t)`. Stops early if the plant state becomes non-finite.
pub fn run_closed_loop<C: Controller>(
    controller: &mut C,
    mut advance: impl FnMut(&State, f64, f64) -> State,
    x0: State,
    reference: impl Fn(f64) -> ReferencePoint,
    config: &SimConfig,
) -> Trace {
    controller.reset();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let steps = (config.duration / config.period).round() as usize;
    let mut trace = Trace {
        finite: true,
        ..Trace::default()
    };
    let mut x = x0;
    let mut previous_measurement: Option<State> = None;
    for k in 0..steps {
        let t = k as f64 * config.period;
        let mut measured = x;
        for (m, s) in measured.iter_mut().zip(config.noise_std) {
            if s > 0.0 {
                *m += s * gaussian(&mut rng);
            }
        }
        let seen = if config.delay {
            previous_measurement.replace(measured).unwrap_or(measured)
        } else {
            measured
        };
        let r = reference(t);
        let out = controller.step(
            &twin::measure(&seen),
            &Reference {
                beta: r.beta as f32,
                beta_rate: r.beta_rate as f32,
                beta_accel: r.beta_accel as f32,
            },
        );
        let torque = f64::from(out.torque);
        trace.time.push(t);
        trace.state.push(x);
        trace.reference.push(r);
        trace.torque.push(torque);
        trace.flags.push(out.flags);
        x = advance(&x, torque, config.period);
        if !x.iter().all(|v| v.is_finite()) {
            trace.finite = false;
            break;
        }
    }
    trace
}

#[cfg(test)]
mod tests {
    use neurocan_firmware::control::{Pd, PdConfig};

    use super::*;

    /// A linear toy plant `β̈ = β + u` (unstable), Euler-integrated.
    fn toy(x: &State, u: f64, dt: f64) -> State {
        let acc = x[1] + u;
        [x[0], x[1] + dt * x[3], x[2], x[3] + dt * acc]
    }

    fn config(delay: bool) -> SimConfig {
        SimConfig {
            period: 0.01,
            duration: 3.0,
            noise_std: [0.0; 4],
            delay,
            seed: 1,
        }
    }

    #[test]
    fn pd_in_the_loop_stabilises_a_toy_plant_and_records_everything() {
        let mut pd = Pd::new(PdConfig {
            kp: 10.0,
            kd: 4.0,
            period: 0.01,
            torque_limit: 100.0,
        })
        .unwrap();
        let trace = run_closed_loop(
            &mut pd,
            toy,
            [0.0, 0.3, 0.0, 0.0],
            |_| ReferencePoint::default(),
            &config(false),
        );
        assert_eq!(trace.time.len(), 300);
        assert!(trace.finite);
        assert!(trace.state.last().unwrap()[1].abs() < 5e-3);
        // The first torque is the PD law on the true state: 10·(−0.3).
        assert!((trace.torque[0] + 3.0).abs() < 1e-6);
    }

    #[test]
    fn delay_shows_the_previous_sample() {
        let mut pd = Pd::new(PdConfig {
            kp: 10.0,
            kd: 0.0,
            period: 0.01,
            torque_limit: 100.0,
        })
        .unwrap();
        let trace = run_closed_loop(
            &mut pd,
            toy,
            [0.0, 0.3, 0.0, 0.0],
            |_| ReferencePoint::default(),
            &config(true),
        );
        // Step 2 uses the state measured at step 1.
        assert!((trace.torque[2] + 10.0 * trace.state[1][1]).abs() < 1e-6);
    }
}
