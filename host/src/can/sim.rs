//! Deployed controllers over a bus: upload and commit the files of a deployment, run one of
//! its experiments with the plant node in lockstep, and turn the run into the report's
//! metrics. The same code runs on vcan in the QEMU guest and on the in-process bus in
//! `cargo test` and `neurocan scenario`, so their torques and metrics can be compared bit for
//! bit with each other and with the report.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use neurocan_firmware::control::StepFlags;
use neurocan_firmware::node::{Node, NodeConfig, NodeError};
use neurocan_firmware::twin::Scenario;
use neurocan_shared::can::{ControllerId, ModeCommand, ModelRole, NodeId};
use neurocan_shared::plant::{Dynamics, Integrator};

use super::bus::Endpoint;
use super::tools::{self, PlantOptions, PlantRun, ToolError, UploadReport};
use super::{CanLink, StdClock};
use crate::control::deploy::DeployedController;
use crate::control::sim::Trace;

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

/// Arm the node, run `law`, run the plant through `scenario` in lockstep, stop the node.
pub fn run_scenario<D: Dynamics<4>>(
    link: &mut impl CanLink,
    node: NodeId,
    law: ControllerId,
    plant: &D,
    integrator: &Integrator,
    scenario: &Scenario,
    reply_timeout: Duration,
) -> Result<PlantRun, ToolError> {
    tools::mode(link, node, ModeCommand::Arm)?;
    tools::mode(link, node, ModeCommand::Run(law))?;
    let options = PlantOptions {
        reply_timeout,
        ..PlantOptions::for_scenario(scenario)
    };
    let run = tools::run_plant(link, node, plant, integrator, &options, |_, _, _| {});
    tools::mode(link, node, ModeCommand::Stop)?;
    run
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
