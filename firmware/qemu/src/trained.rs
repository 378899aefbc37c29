//! The controllers of a `neurocan train` run on the target: every controller file with its
//! nets, through the firmware's closed loop against the run's plant, for each experiment.
//!
//! The files, the plant and the scenarios are embedded at build time from the Rust module
//! that `neurocan twin --dir DIR --emit-rust FILE` writes (`cargo xtask qemu` writes it and
//! points `NEUROCAN_TRAINED_RS` at it; see `build.rs`). Each run prints a `## compare
//! trained-LAW-EXPERIMENT` section that `cargo xtask qemu` compares line by line with
//! `neurocan twin`'s run of the same files on the host: the same code, so the same bits.

use neurocan_firmware::control::{AnyController, ModelNet, NctcNets};
use neurocan_firmware::twin::{self, Header};
use neurocan_shared::model::{self, controller::decode_controller};
use neurocan_shared::plant::{FurutaPendulum, Integrator};

use crate::console::Console;
use crate::outln;

/// The embedded run (see the module doc).
#[allow(dead_code)]
mod files {
    use neurocan_firmware::twin::ReferenceSignal::{Hold, Sine};
    use neurocan_firmware::twin::Scenario;
    // The generated module names `DcMotor` only when the trained plant is motor-driven.
    #[allow(unused_imports)]
    use neurocan_shared::plant::furuta::{Actuation, DcMotor, FurutaParams};
    include!(env!("NEUROCAN_TRAINED_RS"));
}

/// Run every embedded controller through every embedded scenario and print the traces.
pub fn run(console: &mut Console) {
    outln!(console, "## report trained");
    outln!(
        console,
        "{} controller files, {} scenarios",
        files::CONTROLLERS.len(),
        files::SCENARIOS.len()
    );
    let (plant, integrator) = match (
        FurutaPendulum::with_actuation(files::PLANT, files::ACTUATION),
        Integrator::new(files::SAMPLE_PERIOD, files::SUBSTEPS),
    ) {
        (Ok(plant), Ok(integrator)) => (plant, integrator),
        _ => {
            outln!(
                console,
                "trained: the embedded plant or integrator is refused"
            );
            console.fail();
            return;
        }
    };
    for (law, bytes) in files::CONTROLLERS {
        let built = decode_controller(bytes)
            .map_err(|_| "controller file")
            .and_then(|view| {
                let nets = if view.header.law.id().needs_nets() {
                    let n_u = twin::inverse_net(files::N_U).map_err(|_| "n_u")?;
                    let n_cr = twin::inverse_net(files::N_CR).map_err(|_| "n_cr")?;
                    Some(NctcNets { n_cr, n_u })
                } else {
                    None
                };
                let model = if view.header.predictor.is_some() {
                    let view = model::decode(files::MODEL).map_err(|_| "model")?;
                    Some(ModelNet::from_model(&view).map_err(|_| "model")?)
                } else {
                    None
                };
                AnyController::from_file(&view, nets, model).map_err(|_| "controller and nets")
            });
        let mut controller = match built {
            Ok(c) => c,
            Err(what) => {
                outln!(console, "## report trained-{law}\n{what} refused");
                console.fail();
                continue;
            }
        };
        for scenario in &files::SCENARIOS {
            outln!(console, "## compare trained-{law}-{}", scenario.name);
            outln!(console, "{}", Header(scenario));
            let run = twin::run(&plant, &integrator, &mut controller, scenario, |row| {
                outln!(console, "{row}");
            });
            if run.is_err() {
                console.fail();
            }
        }
    }
}
