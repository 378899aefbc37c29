//! Study 7: what deriving rates and accelerations from measured angles costs.
//!
//! A rig measures angles only; a recorded data set's `q̇, q̈` come from a
//! [`DerivativeFilter`]. On a simulated record of the default plant (the thesis torque at
//! `T0` = 4), with an encoder's quantisation and white angle noise, each filter's estimates
//! are compared with the plant's true derivatives, and a one-cycle identification from the
//! filtered record is compared with one from the true derivatives (the pipeline's recorded-data
//! path, `[data.recorded]`, on CSVs the study writes).

use std::path::Path;

use super::{variant_rows, Variant, PENDULUM_HEADER};
use crate::data::recorded::{DeriveConfig, RecordedConfig, RecordedFormat};
use neurocan_shared::plant::FurutaPendulum;

use crate::data::{self, csv_file, DerivativeFilter, Measurement, Trajectory};
use crate::pipeline::{Context, ExperimentConfig, PipelineError};
use crate::report::{num, Section};

/// The measurement of the study: a 4096-count encoder (1.53 mrad steps) and 0.5 mrad of
/// white noise on both angles.
pub const RIG: Measurement = Measurement {
    encoder_counts_per_rev: Some(4096),
    angle_noise: 0.0005,
    rate_noise: 0.0,
    accel_noise: 0.0,
    seed: 11,
};

/// The filters compared, the default first.
pub fn filters() -> Vec<DerivativeFilter> {
    let sg = |half_window, order| DerivativeFilter::SavitzkyGolay { half_window, order };
    vec![
        DerivativeFilter::default(),
        DerivativeFilter::CentralDifference,
        sg(5, 2),
        sg(10, 2),
        sg(10, 4),
        sg(20, 4),
        sg(15, 6),
    ]
}

/// A filter as the report names it.
pub fn describe(filter: &DerivativeFilter) -> String {
    match filter {
        DerivativeFilter::CentralDifference => "central differences".into(),
        DerivativeFilter::SavitzkyGolay { half_window, order } => format!(
            "Savitzky–Golay, degree {order}, {} samples",
            2 * half_window + 1
        ),
    }
}

/// RMS error of each derived channel `[α̇, β̇, α̈, β̈]` over the record, in percent of the
/// true channel's RMS (the ends, where the window is one-sided, included). Accelerations
/// are compared with what the identifier pairs them with, the plant's `f(x_k, ū_k)` at the
/// mean input (`crate::data::derivative`), rates with the plant's rates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterCost {
    /// The RMS errors (%).
    pub relative_rms: [f64; 4],
}

/// The plant's accelerations at each sample of `truth` under the mean of the inputs before
/// and after it: the target of a derived acceleration.
pub fn paired_targets(plant: &FurutaPendulum, truth: &Trajectory) -> Vec<[f64; 2]> {
    (0..truth.len())
        .map(|k| {
            let u = if k > 0 {
                0.5 * (truth.input[k - 1] + truth.input[k])
            } else {
                truth.input[k]
            };
            plant.accelerations(&truth.state(k), u)
        })
        .collect()
}

/// The cost of `filter` on `measured` against the truth's rates and `targets` (from
/// [`paired_targets`]).
pub fn cost(
    filter: &DerivativeFilter,
    truth: &Trajectory,
    targets: &[[f64; 2]],
    measured: &Trajectory,
) -> FilterCost {
    let mut relative_rms = [f64::NAN; 4];
    let relative = |estimate: &[f64], reference: &dyn Fn(usize) -> f64| {
        let (mut err, mut power) = (0.0, 0.0);
        for (k, e) in estimate.iter().enumerate() {
            err += (e - reference(k)).powi(2);
            power += reference(k).powi(2);
        }
        100.0 * (err / power.max(f64::MIN_POSITIVE)).sqrt()
    };
    for c in 0..2 {
        let q: Vec<f64> = measured.q.iter().map(|q| q[c]).collect();
        let Some((rate, accel)) = filter.apply(&measured.time, &q) else {
            continue;
        };
        relative_rms[c] = relative(&rate, &|k| truth.qd[k][c]);
        relative_rms[2 + c] = relative(&accel, &|k| targets[k][c]);
    }
    FilterCost { relative_rms }
}

/// The study's record: the plant, the truth and the rig's measurement of it, `samples` long.
pub fn record(
    base: &ExperimentConfig,
    samples: usize,
) -> Result<(FurutaPendulum, Trajectory, Trajectory), PipelineError> {
    let plant = crate::plant::furuta(Some(&base.plant.name), None)?.0;
    let input = base
        .excitation
        .signal
        .with_amplitude(4.0)
        .with_seed(base.seed.wrapping_add(1))
        .sample(samples, base.data.sample_period)
        .map_err(|e| PipelineError::Stage {
            stage: "study",
            message: e.to_string(),
        })?;
    let truth = data::simulate_plant(&plant, &base.integrator(), base.data.x0, &input);
    let measured = RIG.apply(&truth);
    Ok((plant, truth, measured))
}

fn write(path: &Path, t: &Trajectory, angles_only: bool) -> Result<(), PipelineError> {
    let mut bytes = Vec::new();
    csv_file::write_csv_columns(t, &mut bytes, angles_only).map_err(|source| {
        PipelineError::Io {
            path: path.to_owned(),
            source,
        }
    })?;
    crate::fs::write_atomic(path, &bytes).map_err(|source| PipelineError::Io {
        path: path.to_owned(),
        source,
    })
}

/// The section.
pub fn section(
    base: &ExperimentConfig,
    out: &Path,
    progress: bool,
) -> Result<Section, PipelineError> {
    let d = &base.data;
    let samples = d.train_samples + d.validation_samples + d.test_samples;
    let (plant, truth, measured) = record(base, samples)?;
    let targets = paired_targets(&plant, &truth);
    let mut jump = [0.0; 2];
    let mut power = [0.0; 2];
    for k in 1..truth.len() {
        let before = plant.accelerations(&truth.state(k), truth.input[k - 1]);
        for c in 0..2 {
            jump[c] += (truth.qdd[k][c] - before[c]).powi(2);
            power[c] += truth.qdd[k][c].powi(2);
        }
    }
    let clean_default = cost(&DerivativeFilter::default(), &truth, &targets, &truth);
    let mut s = Section::new("7. Derivatives from measured angles");
    s.paragraph(format!(
        "A rig logs angles only. One record of the default plant ({samples} samples, thesis \
         torque at T0 = 4) measured by a 4096-count encoder (1.53 mrad steps) with 0.5 mrad of \
         white noise; each filter derives α̇, β̇, α̈, β̈ from the measured angles. RMS error over \
         the whole record in % of the true channel's RMS (ends included, where the window is \
         one-sided). The input is held between samples, so the acceleration jumps at each \
         sample by {} % (α̈) and {} % (β̈) of its RMS here; a symmetric estimate sees the mean of \
         both sides, which for this input-affine plant is the acceleration at the mean input, and \
         that is what the identifier pairs it with (`data::derivative`), so accelerations are \
         compared with f(x_k, (u_k−1 + u_k)/2). On clean angles, the first row's error is {} \
         / {} / {} / {} %.",
        num(100.0 * (jump[0] / power[0]).sqrt()),
        num(100.0 * (jump[1] / power[1]).sqrt()),
        num(clean_default.relative_rms[0]),
        num(clean_default.relative_rms[1]),
        num(clean_default.relative_rms[2]),
        num(clean_default.relative_rms[3]),
    ));
    let rows: Vec<Vec<String>> = filters()
        .iter()
        .map(|f| {
            let c = cost(f, &truth, &targets, &measured);
            let mut row = vec![describe(f)];
            row.extend(c.relative_rms.iter().map(|v| num(*v)));
            row
        })
        .collect();
    s.table(&["filter", "α̇ (%)", "β̇ (%)", "α̈ (%)", "β̈ (%)"], &rows);

    // Identification from the true derivatives, from the rig's angles through the default
    // filter and through the best of the others, by the pipeline's recorded-data path.
    let dir = out.join("study").join("derivatives");
    std::fs::create_dir_all(&dir).map_err(|source| PipelineError::Io {
        path: dir.clone(),
        source,
    })?;
    write(&dir.join("true.csv"), &truth, false)?;
    write(&dir.join("rig.csv"), &measured, true)?;
    let variant = |label: String, file: &str, filter: DerivativeFilter| {
        let mut config = base.clone();
        config.excitation.amplitudes = vec![4.0];
        config.base_dir = dir.clone();
        config.data.recorded = Some(RecordedConfig {
            format: RecordedFormat::Csv,
            files: vec![file.into()],
            upright: Vec::new(),
            upright_format: None,
            upright_delay: 0,
            upright_filter: Default::default(),
            test: None,
            filter,
            derive: DeriveConfig::Missing,
            node: 1,
            period: None,
        });
        Variant { label, config }
    };
    let mut variants = vec![variant(
        "true derivatives (clean angles)".into(),
        "true.csv",
        DerivativeFilter::default(),
    )];
    for f in filters() {
        variants.push(variant(
            format!("rig angles, {}", describe(&f)),
            "rig.csv",
            f,
        ));
    }
    // Validate before any training: a study that stops half-way wastes the user's time.
    for v in &variants {
        Context::new(v.config.clone(), &dir, false)?;
    }
    s.paragraph(
        "The identifier trained on one cycle of each (the pipeline's `[data.recorded]` path, \
         files under `study/derivatives/`), evaluated on the held-out test input of the plant:",
    );
    s.table(
        &PENDULUM_HEADER,
        &variant_rows(out, "derivatives", &variants, progress)?,
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filtering_beats_raw_differences_and_clean_angles_give_the_paired_target() {
        let base = ExperimentConfig::default();
        let (plant, truth, measured) = record(&base, 801).unwrap();
        let targets = paired_targets(&plant, &truth);
        let raw = cost(
            &DerivativeFilter::CentralDifference,
            &truth,
            &targets,
            &measured,
        );
        let filtered = cost(&DerivativeFilter::default(), &truth, &targets, &measured);
        for c in 0..4 {
            assert!(
                filtered.relative_rms[c] < raw.relative_rms[c],
                "{filtered:?} vs {raw:?}"
            );
        }
        // On clean angles the default filter's own error is small: under 2 % of each
        // channel's RMS against the paired target (the jump alone is several times that).
        let clean = cost(&DerivativeFilter::default(), &truth, &targets, &truth);
        for v in clean.relative_rms {
            assert!(v < 2.0, "{clean:?}");
        }
    }
}
