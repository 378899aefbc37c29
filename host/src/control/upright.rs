//! Identification of the pendulum around upright, for the controller design.
//!
//! The main identification (`crate::pipeline`) excites the pendulum from hanging, as the
//! thesis does; its records need not come near the upright region the controllers work in,
//! and a net knows nothing outside its data (the thesis' own finding, and its advice to
//! compose the training data "of several data sets … each exciting the system in different
//! areas in state space"). That second data set is drop records: short open-loop records
//! from near-upright states under a driven input (what a rig gives when the pendulum is let
//! go near the top while the motor is driven), each cut when the pendulum has fallen past
//! the region. A simulated run simulates them from the data's plant
//! ([`simulated_drop_records`], deterministic for a seed); a recorded run reads the rig's
//! own (`[data.recorded] upright`). [`identify_upright_from`] trains an identifier
//! `[α̈, β̈] = n(u, α, β, α̇, β̇)` on either with the same LM trainer.

use nalgebra::DMatrix;
use neurocan_shared::plant::{FurutaPendulum, Integrator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::{simulate_plant, Trajectory};
use crate::identify::new_identifier;
use crate::reference::ReferenceMlp;
use crate::train::{train, Samples, TrainError, TrainOptions, TrainReport};

/// How to record and train.
#[derive(Clone, Debug, PartialEq)]
pub struct UprightSettings {
    /// Number of records.
    pub records: usize,
    /// Samples per record at most.
    pub max_samples: usize,
    /// A record stops when `|β|` exceeds this (rad).
    pub beta_limit: f64,
    /// Initial `|β|` at most (rad).
    pub start_beta: f64,
    /// Initial `|α̇|`, `|β̇|` at most (rad/s).
    pub start_rates: [f64; 2],
    /// Input amplitude (N·m, or V for a voltage drive), uniform, held for `hold` samples.
    pub torque: f64,
    /// Samples a torque value is held.
    pub hold: usize,
    /// Hidden units of the identifier.
    pub hidden: usize,
    /// Trainer options.
    pub training: TrainOptions,
    /// Seed of the records.
    pub seed: u64,
}

impl Default for UprightSettings {
    fn default() -> Self {
        Self {
            records: 80,
            max_samples: 60,
            beta_limit: 70f64.to_radians(),
            start_beta: 30f64.to_radians(),
            start_rates: [15.0, 6.0],
            torque: 10.0,
            hold: 4,
            hidden: 40,
            training: TrainOptions {
                max_epochs: 150,
                restarts: 1,
                seed: 21,
                ..TrainOptions::default()
            },
            seed: 17,
        }
    }
}

impl UprightSettings {
    /// The defaults with the start rates scaled to `plant` and the input amplitude at its
    /// input limit (see `super::stage::rate_scale`).
    pub fn for_plant(plant: &FurutaPendulum) -> Self {
        let d = Self::default();
        let k = super::stage::rate_scale(plant);
        Self {
            start_rates: [d.start_rates[0] * k, d.start_rates[1] * k],
            torque: plant.input_limit(),
            ..d
        }
    }
}

/// The upright identifier and its data.
#[derive(Clone, Debug)]
pub struct UprightIdentification {
    /// The trained identifier (inputs `[u, α, β, α̇, β̇]`, outputs `[α̈, β̈]`).
    pub net: ReferenceMlp,
    /// Trainer report.
    pub report: TrainReport,
    /// Training samples (every record but each fifth).
    pub train_samples: usize,
    /// Validation samples (each fifth record).
    pub validation_samples: usize,
}

fn stack(parts: &[Samples]) -> Option<Samples> {
    let rows: usize = parts.iter().map(Samples::len).sum();
    let first = parts.first()?;
    let mut inputs = DMatrix::zeros(rows, first.inputs.ncols());
    let mut targets = DMatrix::zeros(rows, first.targets.ncols());
    let mut at = 0;
    for p in parts {
        inputs.rows_mut(at, p.len()).copy_from(&p.inputs);
        targets.rows_mut(at, p.len()).copy_from(&p.targets);
        at += p.len();
    }
    Samples::new(inputs, targets).ok()
}

/// Simulate the near-upright drop records from `plant` (the data a rig gives when the
/// pendulum is let go near the top while the motor is driven; see the module doc). This is
/// the *data source* of a simulated run only: a recorded run reads its drop records from
/// the rig's logs instead ([`identify_upright_from`] takes either).
pub fn simulated_drop_records(
    plant: &FurutaPendulum,
    integrator: &Integrator,
    settings: &UprightSettings,
) -> Vec<Trajectory> {
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let mut records = Vec::with_capacity(settings.records);
    for _ in 0..settings.records {
        let x0 = [
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            rng.random_range(-settings.start_beta..=settings.start_beta),
            rng.random_range(-settings.start_rates[0]..=settings.start_rates[0]),
            rng.random_range(-settings.start_rates[1]..=settings.start_rates[1]),
        ];
        let mut inputs = Vec::with_capacity(settings.max_samples);
        let mut u = 0.0;
        for k in 0..settings.max_samples {
            if k % settings.hold.max(1) == 0 {
                u = rng.random_range(-settings.torque..=settings.torque);
            }
            inputs.push(u);
        }
        records.push(simulate_plant(plant, integrator, x0, &inputs));
    }
    records
}

/// Train the upright identifier on drop records (simulated or recorded): each record is cut
/// where the pendulum has fallen past `settings.beta_limit` (or its state is not finite),
/// every fifth record is held out for validation. `None` when the cut records leave no
/// training or no validation samples (fewer than five usable records).
pub fn identify_upright_from(
    records: &[Trajectory],
    settings: &UprightSettings,
) -> Result<Option<UprightIdentification>, TrainError> {
    let mut train_parts = Vec::new();
    let mut validation_parts = Vec::new();
    for (record, t) in records.iter().enumerate() {
        let keep =
            t.q.iter()
                .position(|q| !q[1].is_finite() || q[1].abs() > settings.beta_limit)
                .unwrap_or(t.len());
        if keep < 2 {
            continue;
        }
        let part = t.slice(0, keep).identifier_samples();
        if record % 5 == 4 {
            validation_parts.push(part);
        } else {
            train_parts.push(part);
        }
    }
    let (Some(train_set), Some(validation)) = (stack(&train_parts), stack(&validation_parts))
    else {
        return Ok(None);
    };
    let mut net = new_identifier(settings.hidden, false);
    let report = train(&mut net, &train_set, Some(&validation), &settings.training)?;
    Ok(Some(UprightIdentification {
        net,
        report,
        train_samples: train_set.len(),
        validation_samples: validation.len(),
    }))
}
