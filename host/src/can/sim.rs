//! The closed-loop setpoint scenario over a bus, and the firmware node on a thread of the
//! in-process bus: the same scenario code runs on vcan in the QEMU guest and in-process in
//! `cargo test`, so their metrics can be compared.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use neurocan_firmware::node::{Node, NodeConfig, NodeError};
use neurocan_shared::can::{ControllerId, ModeCommand, ModelRole, NodeId};
use neurocan_shared::plant::{FurutaPendulum, Integrator};

use super::bus::Endpoint;
use super::tools::{self, PlantOptions, PlantRun, ToolError, UploadReport};
use super::{CanLink, StdClock};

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

/// The nets a scenario uploads before it runs NCTC.
#[derive(Clone, Debug)]
pub struct NetFiles {
    /// Inverse dynamics net file.
    pub n_u: Vec<u8>,
    /// Computed reference net file.
    pub n_cr: Vec<u8>,
}

/// What a scenario did.
#[derive(Clone, Debug)]
pub struct ScenarioRun {
    /// The uploads (n_u, n_cr), if nets were given.
    pub uploads: Vec<UploadReport>,
    /// The closed-loop run.
    pub run: PlantRun,
}

/// Arm the node, upload and commit `nets` if given, run `controller` against the plant in
/// lockstep from `options.initial`, then stop the node.
pub fn setpoint_scenario(
    link: &mut impl CanLink,
    node: NodeId,
    plant: &FurutaPendulum,
    controller: ControllerId,
    nets: Option<&NetFiles>,
    options: &PlantOptions,
) -> Result<ScenarioRun, ToolError> {
    let mut uploads = Vec::new();
    if let Some(nets) = nets {
        uploads.push(tools::upload(
            link,
            node,
            ModelRole::InverseDynamics,
            &nets.n_u,
            |_, _| {},
        )?);
        uploads.push(tools::upload(
            link,
            node,
            ModelRole::ComputedReference,
            &nets.n_cr,
            |_, _| {},
        )?);
        tools::commit(link, node)?;
    }
    tools::mode(link, node, ModeCommand::Arm)?;
    tools::mode(link, node, ModeCommand::Run(controller))?;
    let run = tools::run_plant(
        link,
        node,
        plant,
        &Integrator::DEFAULT,
        options,
        |_, _, _| {},
    )?;
    tools::mode(link, node, ModeCommand::Stop)?;
    Ok(ScenarioRun { uploads, run })
}
