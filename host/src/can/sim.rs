//! Deployed controllers over a bus: upload and commit the files of a deployment, run one of
//! its experiments with the plant node in lockstep, and turn the run into the report's
//! metrics. The same code runs on vcan in the QEMU guest and on the in-process bus in
//! `cargo test` and `neurocan scenario`, so their torques and metrics can be compared bit for
//! bit with each other and with the report.
//!
//! A run can carry an identification excitation ([`run_scenario`]): the node adds it
//! to its law's output, and [`regenerate_applied`] recomputes on the host, from the sensor
//! frames the plant sent and the spec as the command frame carried it, every input the
//! node applied, so a test (or `neurocan scenario --excite`) checks the node's actuator
//! frames bit for bit.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use neurocan_firmware::control::excitation::Generator;
use neurocan_firmware::control::{saturate, AnyController, Controller, StepFlags};
use neurocan_firmware::node::sensor::SensorDecoder;
use neurocan_firmware::node::{Node, NodeConfig, NodeError};
use neurocan_firmware::twin::{reference_through_frame, Scenario};
use neurocan_shared::can::{
    ControllerId, ExcitationCommand, ExcitationSpec, ExcitationStatus, Message, ModeCommand,
    ModelRole, NodeId, RawFrame, SensorState,
};
use neurocan_shared::plant::{Dynamics, Integrator};

use super::bus::Endpoint;
use super::tools::{self, PlantOptions, PlantRun, ToolError, UploadReport};
use super::{CanLink, StdClock};
use crate::control::deploy::DeployedController;
use crate::control::experiment::{Case, Experiment, ExperimentSettings};
use crate::control::metrics::metrics;
use crate::control::sim::Trace;
use crate::control::stage::{caught_and_held, largest_caught};

/// The firmware node running on its own thread, polling an in-process endpoint.
pub struct NodeThread {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<Node<Endpoint, StdClock>>,
}

/// Start `config`'s node on `endpoint`.
pub fn spawn_node(endpoint: Endpoint, config: NodeConfig) -> Result<NodeThread, NodeError> {
    let mut node = Node::new(endpoint, StdClock::default(), config)?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let handle = std::thread::spawn(move || {
        while !flag.load(Ordering::Relaxed) {
            node.poll();
            node.can_mut().wait(Duration::from_micros(200));
        }
        node
    });
    Ok(NodeThread { stop, handle })
}

impl NodeThread {
    /// Stop the thread and hand the node back for inspection.
    pub fn stop(self) -> Node<Endpoint, StdClock> {
        self.stop.store(true, Ordering::Relaxed);
        match self.handle.join() {
            Ok(node) => node,
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }
}

/// Upload the files of `controller` (its model and nets first, if it runs them) and commit
/// them.
pub fn deploy(
    link: &mut impl CanLink,
    node: NodeId,
    controller: &DeployedController,
) -> Result<Vec<UploadReport>, ToolError> {
    let mut uploads = Vec::new();
    if let Some(model) = &controller.model {
        uploads.push(tools::upload(
            link,
            node,
            ModelRole::PlantModel,
            model,
            |_, _| {},
        )?);
    }
    if let Some((n_u, n_cr)) = &controller.nets {
        uploads.push(tools::upload(
            link,
            node,
            ModelRole::InverseDynamics,
            n_u,
            |_, _| {},
        )?);
        uploads.push(tools::upload(
            link,
            node,
            ModelRole::ComputedReference,
            n_cr,
            |_, _| {},
        )?);
    }
    uploads.push(tools::upload(
        link,
        node,
        ModelRole::Controller,
        &controller.controller,
        |_, _| {},
    )?);
    tools::commit(link, node)?;
    Ok(uploads)
}

/// Arm the node, run `law`, start `excitation` if there is one (refused unless the node
/// answers that it runs), run the plant through `scenario` in lockstep, stop the node. The
/// node adds the excitation from the first sensor frame on, until it ends (see
/// `neurocan_firmware::node`). Returns the run and, with an excitation, its state after the
/// stop command ended it (or after it ended by itself: the state says which).
#[allow(clippy::too_many_arguments)]
pub fn run_scenario<D: Dynamics<4>>(
    link: &mut impl CanLink,
    node: NodeId,
    law: ControllerId,
    plant: &D,
    integrator: &Integrator,
    scenario: &Scenario,
    excitation: Option<&ExcitationSpec>,
    reply_timeout: Duration,
) -> Result<(PlantRun, Option<ExcitationStatus>), ToolError> {
    tools::mode(link, node, ModeCommand::Arm)?;
    tools::mode(link, node, ModeCommand::Run(law))?;
    if let Some(spec) = excitation {
        tools::excite(link, node, ExcitationCommand::Start(*spec))?;
    }
    let options = PlantOptions {
        reply_timeout,
        ..PlantOptions::for_scenario(scenario)
    };
    let run = tools::run_plant(link, node, plant, integrator, &options, |_, _, _| {});
    let ended = match (&run, excitation) {
        (Ok(_), Some(_)) => Some(tools::excite(link, node, ExcitationCommand::Stop)),
        _ => None,
    };
    tools::mode(link, node, ModeCommand::Stop)?;
    Ok((run?, ended.transpose()?))
}

/// The largest recoverable angle (deg) of `law`, deployed on `node`, on `plant`: the
/// report's definition and scan ([`largest_caught`] with [`caught_and_held`]), each angle one
/// setpoint run of `settings` from that angle over `link` (with `delay` samples of sensor
/// delay instead of the settings' own, if given). `None` if not even 5° is caught.
#[allow(clippy::too_many_arguments)]
pub fn recoverable_angle<D: Dynamics<4>>(
    link: &mut impl CanLink,
    node: NodeId,
    law: ControllerId,
    plant: &D,
    integrator: &Integrator,
    settings: &ExperimentSettings,
    delay: Option<u8>,
    reply_timeout: Duration,
) -> Result<Option<f64>, ToolError> {
    largest_caught(|deg| {
        let settings = ExperimentSettings {
            start_deg: deg,
            ..*settings
        };
        let mut scenario = Experiment::Setpoint.scenario(&settings, &Case::nominal());
        if let Some(delay) = delay {
            scenario.delay = delay;
        }
        let (run, _) = run_scenario(
            link,
            node,
            law,
            plant,
            integrator,
            &scenario,
            None,
            reply_timeout,
        )?;
        let trace = trace_of(&run, &scenario, integrator.sample_period());
        Ok(caught_and_held(&metrics(&trace)))
    })
}

/// The host's regeneration of an excited run (see [`regenerate_applied`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Regeneration {
    /// The input the host computes for each step: the law's output, plus the excitation
    /// sample (saturated) in the steps the node's frame says it was added.
    pub applied: Vec<f32>,
    /// The law's output for each step (before the excitation).
    pub law: Vec<f32>,
    /// Steps whose frame says an excitation sample was added.
    pub excited: usize,
    /// Steps whose frame's input differs from the host's in any bit: (step, node, host).
    pub mismatches: Vec<(usize, f32, f32)>,
    /// Whether the excited steps are one run from step 0 (the node starts it before the
    /// first sensor frame and never resumes one that ended).
    pub contiguous: bool,
}

/// Recompute every input the node applied in `run` (a run of [`run_scenario`]):
/// the sensor frame the plant sent at each step (the state `scenario.delay` steps back, as
/// [`tools::run_plant`] picks it) through the frame codec and the node's sensor decoder,
/// the reference through its frame, `law` (built fresh, as the node builds it on the run
/// command) on them, and for the steps whose frame has `Excited` set the next sample of
/// the excitation regenerated from `excitation` as the command frame carried it
/// ([`ExcitationSpec::as_sent`]), the sum saturated at `torque_limit`.
pub fn regenerate_applied(
    run: &PlantRun,
    scenario: &Scenario,
    period: f64,
    mut law: AnyController,
    torque_limit: f32,
    excitation: &ExcitationSpec,
) -> Result<Regeneration, String> {
    let sent = excitation
        .as_sent()
        .map_err(|e| format!("excitation: {e}"))?;
    let mut samples = Generator::new(&sent).map_err(|e| format!("excitation: {e}"))?;
    let node = NodeId::new(1).ok_or("node 1")?;
    let mut decoder = SensorDecoder::new();
    let mut out = Regeneration {
        contiguous: true,
        ..Regeneration::default()
    };
    let mut ended = false;
    for (k, (state, command)) in run.states.iter().zip(&run.commands).enumerate() {
        let seen = match usize::from(scenario.delay) {
            0 => *state,
            delay => k
                .checked_sub(delay)
                .and_then(|j| run.states.get(j))
                .or(run.states.first())
                .copied()
                .unwrap_or(*state),
        };
        let (sensor, _) = SensorState::from_plant_state(&seen, k as u8);
        let frame: RawFrame = Message::Sensor(sensor)
            .encode(node)
            .map_err(|e| format!("step {k}: sensor frame: {e}"))?;
        let Ok((_, Message::Sensor(received))) = Message::decode_frame(&frame) else {
            return Err(format!("step {k}: the sensor frame does not decode"));
        };
        let reference =
            reference_through_frame(&scenario.reference.at(k as f64 * period)).unwrap_or_default();
        let mut input = law.step(&decoder.state(&received), &reference).torque;
        if !input.is_finite() {
            input = 0.0;
        }
        out.law.push(input);
        if command.flags.excited {
            out.contiguous &= !ended && out.excited == k;
            out.excited += 1;
            let e = samples
                .next_sample()
                .ok_or_else(|| format!("step {k}: excited after the excitation's last sample"))?;
            input = saturate(input + e, torque_limit).0;
        } else {
            ended = out.excited > 0;
        }
        if input.to_bits() != command.torque.to_bits() {
            out.mismatches.push((k, command.torque, input));
        }
        out.applied.push(input);
    }
    Ok(out)
}

/// The run as the report's [`Trace`] (time, true state, the scenario's reference, torque and
/// the flags the actuator frames carried), for [`crate::control::metrics::metrics`].
pub fn trace_of(run: &PlantRun, scenario: &Scenario, period: f64) -> Trace {
    let mut trace = Trace {
        finite: run.states.iter().flatten().all(|v| v.is_finite()),
        ..Trace::default()
    };
    for (k, ((state, torque), command)) in run
        .states
        .iter()
        .zip(&run.torques)
        .zip(&run.commands)
        .enumerate()
    {
        let t = k as f64 * period;
        trace.time.push(t);
        trace.state.push(*state);
        trace.reference.push(scenario.reference.at(t));
        trace.torque.push(f64::from(*torque));
        trace.flags.push(StepFlags {
            saturated: command.flags.saturated,
            envelope_violation: command.flags.envelope_violation,
            fallback: command.flags.fallback,
            non_finite_input: command.flags.non_finite_input,
        });
    }
    trace
}

#[cfg(test)]
mod tests {
    use neurocan_firmware::control::LawConfig;
    use neurocan_firmware::twin;
    use neurocan_shared::can::{ExcitationSignal, ExcitationState, NodeMode};
    use neurocan_shared::plant::FurutaPendulum;

    use super::*;
    use crate::can::bus::Bus;

    /// The factory LQR on the twin's plant over the in-process bus, from a small tilt, with
    /// `spec` added: the run, the node's last excitation state and the host's regeneration.
    fn excited_run(
        spec: &ExcitationSpec,
        steps: u32,
    ) -> (PlantRun, ExcitationStatus, Regeneration) {
        let bus = Bus::new(0);
        let node = NodeId::new(1).unwrap();
        let thread = spawn_node(bus.endpoint(), NodeConfig::new(node)).unwrap();
        let mut link = bus.endpoint();
        let plant = FurutaPendulum::new(twin::PLANT).unwrap();
        let scenario = Scenario {
            steps,
            initial: [0.0, 0.05, 0.0, 0.0],
            ..twin::tilt("excited")
        };
        let result = run_scenario(
            &mut link,
            node,
            ControllerId::Lqr,
            &plant,
            &Integrator::DEFAULT,
            &scenario,
            Some(spec),
            Duration::from_millis(100),
        );
        let stopped = thread.stop();
        let (run, status) = result.unwrap();
        let status = status.expect("an excited run reports its excitation");
        assert_eq!(stopped.mode(), NodeMode::Stopped);
        let law = AnyController::new(&LawConfig::Lqr(twin::LQR), None).unwrap();
        let regeneration = regenerate_applied(
            &run,
            &scenario,
            Integrator::DEFAULT.sample_period(),
            law,
            twin::TORQUE_LIMIT,
            spec,
        )
        .unwrap();
        (run, status, regeneration)
    }

    #[test]
    fn the_applied_inputs_the_node_reports_are_the_host_s_regeneration_bit_for_bit() {
        let signals = [
            ExcitationSignal::Prbs { hold: 3 },
            ExcitationSignal::Aprbs {
                hold_min: 2,
                hold_max: 10,
            },
            ExcitationSignal::Multisine {
                lowest: 2,
                highest: 60,
            },
        ];
        for (i, signal) in signals.into_iter().enumerate() {
            for seed in [0u16, 7, 4000] {
                // An amplitude off the frame's grid: the host must regenerate from the
                // amplitude as sent, not as typed.
                let spec = ExcitationSpec {
                    signal,
                    amplitude: 0.012_34,
                    seed,
                    periods: 250,
                };
                let (run, status, regen) = excited_run(&spec, 300);
                assert_eq!(run.lost, 0, "{signal:?}");
                assert_eq!(regen.mismatches, vec![], "{signal:?} seed {seed}");
                assert!(regen.contiguous, "{signal:?}");
                // All 250 samples were added (the pendulum stays well inside the guard),
                // then the node reported the end.
                assert_eq!(regen.excited, 250, "{signal:?} seed {seed}");
                assert_eq!(status.state, ExcitationState::Finished, "{i}");
                assert_eq!(status.samples, 250);
                // The input is the law's plus a sample within the amplitude as sent; a
                // PRBS sample is ±A exactly, so each of its steps moved (nothing clipped
                // at this amplitude).
                let a = f64::from(spec.as_sent().unwrap().amplitude);
                for (k, (applied, law)) in regen.applied.iter().zip(&regen.law).enumerate() {
                    let e = f64::from(*applied) - f64::from(*law);
                    // Up to the rounding of the f32 sum (the law's output is below 2).
                    if k < 250 {
                        assert!(e.abs() <= a + 1e-6, "step {k}: {e}");
                        if i == 0 {
                            assert!(e.abs() >= a - 1e-6, "step {k}: {e}");
                        }
                    } else {
                        assert_eq!(e, 0.0, "step {k}: after the end");
                    }
                }
                let peak = run.states.iter().map(|s| s[1].abs()).fold(0.0, f64::max);
                assert!(
                    peak < f64::from(neurocan_shared::excitation::BETA_GUARD),
                    "{peak}"
                );
            }
        }
    }

    #[test]
    fn a_regeneration_from_another_seed_or_the_typed_amplitude_is_caught() {
        let spec = ExcitationSpec {
            signal: ExcitationSignal::Prbs { hold: 2 },
            amplitude: 0.012_34,
            seed: 5,
            periods: 0,
        };
        let (run, status, regen) = excited_run(&spec, 120);
        assert!(regen.mismatches.is_empty());
        // Until stopped: every step excited, the stop command ended it.
        assert_eq!(
            (regen.excited, status.state),
            (120, ExcitationState::Stopped)
        );
        let scenario = Scenario {
            steps: 120,
            initial: [0.0, 0.05, 0.0, 0.0],
            ..twin::tilt("excited")
        };
        let law = || AnyController::new(&LawConfig::Lqr(twin::LQR), None).unwrap();
        let other_seed = ExcitationSpec { seed: 6, ..spec };
        let wrong = regenerate_applied(
            &run,
            &scenario,
            0.01,
            law(),
            twin::TORQUE_LIMIT,
            &other_seed,
        )
        .unwrap();
        assert!(wrong.mismatches.len() > 30, "{}", wrong.mismatches.len());
        // 0.01234 is sent as 0.0125 (25 steps of 0.0005): regenerating with the typed
        // amplitude itself misses every step.
        let sent = spec.as_sent().unwrap();
        assert!((sent.amplitude - 0.0125).abs() < 1e-7);
        let mut typed = Generator::new(&spec).unwrap();
        let mut as_sent = Generator::new(&sent).unwrap();
        assert_ne!(typed.next_sample(), as_sent.next_sample());
    }
}
