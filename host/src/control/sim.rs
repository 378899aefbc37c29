//! Closed-loop runs recorded for metrics and plots: the firmware's one closed loop
//! (`neurocan_firmware::twin::run`, the very loop the Cortex-M4 image runs), with every row
//! kept in a [`Trace`].
//!
//! Nothing here steps a plant or a controller itself: noise, delay, the CAN sensor and
//! reference frames and the time-varying reference are the twin loop's, so a run here and
//! the same controller on a node over CAN give the same torques bit for bit.

use neurocan_firmware::control::{Controller, StepFlags};
use neurocan_firmware::twin::{self, LoopError, Scenario};
use neurocan_shared::plant::{Dynamics, Integrator};

pub use neurocan_firmware::twin::{ReferencePoint, ReferenceSignal};

/// The state `[α, β, α̇, β̇]` in f64.
pub type State = [f64; 4];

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

    /// Append one row at time `time`.
    pub fn push(&mut self, time: f64, row: &twin::TraceRow) {
        self.time.push(time);
        self.state.push(row.state);
        self.reference.push(row.reference);
        self.torque.push(f64::from(row.torque));
        self.flags.push(row.flags);
    }
}

/// Run `controller` on `plant` through the twin loop for `scenario` and record every row.
pub fn run_closed_loop<C: Controller + ?Sized>(
    controller: &mut C,
    plant: &impl Dynamics<4>,
    integrator: &Integrator,
    scenario: &Scenario,
) -> Result<Trace, LoopError> {
    let period = integrator.sample_period();
    let mut trace = Trace::default();
    let outcome = twin::run(plant, integrator, controller, scenario, |row| {
        trace.push(f64::from(row.step) * period, row);
    })?;
    trace.finite = outcome.finite;
    Ok(trace)
}

#[cfg(test)]
mod tests {
    use neurocan_firmware::control::{Pd, PdConfig};
    use neurocan_firmware::twin::Scenario;

    use super::*;

    /// A linear toy plant `β̈ = β + u` (unstable).
    struct Toy;

    impl Dynamics<4> for Toy {
        fn derivative(&self, x: &[f64; 4], u: f64) -> [f64; 4] {
            [x[2], x[3], 0.0, x[1] + u]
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
        let scenario = Scenario::clean(
            "toy",
            [0.0, 0.3, 0.0, 0.0],
            ReferenceSignal::Hold { beta: 0.0 },
            300,
        );
        let trace = run_closed_loop(&mut pd, &Toy, &Integrator::DEFAULT, &scenario).unwrap();
        assert_eq!(trace.time.len(), 300);
        assert!(trace.finite);
        assert!(trace.state.last().unwrap()[1].abs() < 5e-3);
        // The first torque is the PD law on the measured state: 10·(−0.3) on the sensor
        // frame's 0.0005 rad grid.
        assert!((trace.torque[0] + 3.0).abs() < 10.0 * 0.00025 + 1e-6);
        assert!((trace.time[299] - 2.99).abs() < 1e-9);
    }
}
