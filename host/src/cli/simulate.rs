//! `neurocan simulate`: run a plant open loop and write its trajectory as CSV (the format
//! of `host::data`), so a user can check the model against a rig or another simulator.
use std::io::BufReader;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use neurocan_shared::plant::{Dynamics, Integrator};

use crate::data;
use crate::plant::{self, Plant};
use crate::signals::Signal;

/// Arguments of `neurocan simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Plant: thesis-lab, qube-servo-2 or first-order.
    #[arg(long, default_value = neurocan_shared::plant::DEFAULT_PLANT)]
    pub plant: String,
    /// Parameter file (TOML) overriding fields of the plant's set.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Initial state, comma separated: `alpha,beta,alpha_rate,beta_rate` (rad, beta = 0
    /// upright) for a pendulum, `q` for first-order. Default: hanging at rest / 0.
    #[arg(long)]
    pub x0: Option<String>,
    /// Input: a CSV with `time[s]` and `u[N*m]` (or `u[V]`) columns, held between samples,
    /// or a signal `KIND:field=value,…` (e.g. `thesis:amplitude=6`, `chirp:amplitude=1,f_start=0.1,f_end=3`).
    #[arg(long)]
    pub input: String,
    /// Duration (s).
    #[arg(long)]
    pub duration: f64,
    /// Sample period (s).
    #[arg(long, default_value_t = neurocan_shared::plant::SAMPLE_PERIOD)]
    pub dt: f64,
    /// RK4 steps per sample.
    #[arg(long, default_value_t = 10)]
    pub substeps: u32,
    /// Output CSV.
    #[arg(short, long)]
    pub out: PathBuf,
    /// Round the angles to an encoder of this many counts per revolution.
    #[arg(long)]
    pub encoder_counts: Option<u32>,
    /// Gaussian noise on the angles after quantisation (rad, standard deviation).
    #[arg(long, default_value_t = 0.0)]
    pub angle_noise: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write time, input and angles only, as a rig logs them (a reader derives the rates).
    #[arg(long)]
    pub angles_only: bool,
}

/// Largest magnitude of an initial-state component (rad, rad/s or the first-order state).
const MAX_X0: f64 = 1e6;

fn parse_x0(text: &str, n: usize) -> Result<Vec<f64>> {
    let values: Vec<f64> = text
        .split(',')
        .enumerate()
        .map(|(i, v)| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && x.abs() <= MAX_X0)
                .with_context(|| {
                    format!(
                        "--x0: component {} `{}` is not a number in [-{MAX_X0:e}, {MAX_X0:e}]",
                        i + 1,
                        v.trim()
                    )
                })
        })
        .collect::<Result<_>>()?;
    if values.len() != n {
        bail!(
            "--x0: {} components given, this plant has {n} states",
            values.len()
        );
    }
    Ok(values)
}

fn input_samples(spec: &str, n: usize, dt: f64) -> Result<Vec<f64>> {
    let path = Path::new(spec);
    if spec.ends_with(".csv") || path.is_file() {
        let file =
            std::fs::File::open(path).with_context(|| format!("--input {spec}: cannot open"))?;
        let (time, u, _) = data::read_input_csv(BufReader::new(file))
            .map_err(|e| anyhow::anyhow!("{spec}: {e}"))?;
        return Ok(data::hold_input(&time, &u, n, dt));
    }
    let signal = Signal::parse(spec).map_err(|e| anyhow::anyhow!("--input: {e}"))?;
    Ok(signal.sample(n, dt)?)
}

/// Most samples one run writes (about 100 MB of CSV); a longer run is refused before
/// anything is allocated.
pub const MAX_SAMPLES: usize = 1_000_000;

/// The number of samples of a run of `duration` s at `dt` s, or an error naming the
/// option, before anything is allocated.
fn sample_count(duration: f64, dt: f64) -> Result<usize> {
    let n = (duration / dt + 1e-9).floor() + 1.0;
    if !(n.is_finite() && n <= MAX_SAMPLES as f64) {
        bail!(
            "--duration {duration:e} s at --dt {dt:e} s is {n:e} samples; at most \
             {MAX_SAMPLES} are written"
        );
    }
    Ok(n as usize)
}

/// The first non-finite value of `rows` (time, then the row's values named by `columns`),
/// as an error naming the sample, its time and the column.
fn check_finite(columns: &[&str], rows: impl Iterator<Item = (f64, Vec<f64>)>) -> Result<()> {
    for (k, (t, row)) in rows.enumerate() {
        if let Some(c) = row.iter().position(|v| !v.is_finite()) {
            bail!(
                "the simulation is not finite: {} = {} at sample {k} (t = {t} s); \
                 nothing was written",
                columns.get(c).copied().unwrap_or("a value"),
                row[c]
            );
        }
    }
    Ok(())
}

/// Run `neurocan simulate`. Every check (options, initial state, input, a finite result)
/// runs before the output is replaced, and the output is written atomically.
pub fn run(args: SimulateArgs) -> Result<()> {
    if !(args.duration.is_finite() && args.duration > 0.0) {
        bail!(
            "--duration: {} s must be positive and finite",
            args.duration
        );
    }
    let integrator = Integrator::new(args.dt, args.substeps).map_err(|e| match e {
        neurocan_shared::plant::StepError::SamplePeriod => {
            anyhow::anyhow!("--dt: {} s must be positive and finite", args.dt)
        }
        _ => anyhow::anyhow!("--substeps: must be at least 1"),
    })?;
    let n = sample_count(args.duration, args.dt)?;
    let plant = plant::by_name(&args.plant, args.params.as_deref())?;
    let inputs = input_samples(&args.input, n, args.dt)?;
    if let Some(k) = inputs.iter().position(|u| !u.is_finite()) {
        bail!(
            "--input {}: sample {k} (t = {} s) is not finite",
            args.input,
            k as f64 * args.dt
        );
    }
    let mut out = Vec::new();
    match plant {
        Plant::Furuta(p) => {
            let x0 = match &args.x0 {
                Some(t) => {
                    let v = parse_x0(t, 4)?;
                    [v[0], v[1], v[2], v[3]]
                }
                None => [0.0, std::f64::consts::PI, 0.0, 0.0],
            };
            let clean = data::simulate_plant(&p, &integrator, x0, &inputs);
            check_finite(
                &[
                    "alpha",
                    "beta",
                    "alpha_rate",
                    "beta_rate",
                    "alpha_accel",
                    "beta_accel",
                ],
                (0..clean.len()).map(|k| {
                    let row = vec![
                        clean.q[k][0],
                        clean.q[k][1],
                        clean.qd[k][0],
                        clean.qd[k][1],
                        clean.qdd[k][0],
                        clean.qdd[k][1],
                    ];
                    (clean.time[k], row)
                }),
            )?;
            let measurement = data::Measurement {
                encoder_counts_per_rev: args.encoder_counts,
                angle_noise: args.angle_noise,
                seed: args.seed,
                ..data::Measurement::default()
            };
            measurement
                .validate()
                .map_err(|e| anyhow::anyhow!("--encoder-counts/--angle-noise: {e}"))?;
            let t = measurement.apply(&clean);
            data::csv_file::write_csv_columns(&t, &mut out, args.angles_only)
                .with_context(|| format!("{}: cannot write", args.out.display()))?;
        }
        Plant::FirstOrder(p) => {
            let mut x = [match &args.x0 {
                Some(t) => parse_x0(t, 1)?[0],
                None => 0.0,
            }];
            use std::io::Write;
            writeln!(out, "# NeuroCAN first-order plant (thesis Appendix E): q' = 5u - q - pi(atan 2q - atan q/2)")?;
            writeln!(out, "time[s],u[1],q[1],q_rate[1/s]")?;
            for (k, &u) in inputs.iter().enumerate() {
                let rate = p.derivative(&x, u)[0];
                let t = k as f64 * args.dt;
                for (name, v) in [("q", x[0]), ("q_rate", rate)] {
                    if !v.is_finite() {
                        bail!(
                            "the simulation is not finite: {name} = {v} at sample {k} \
                             (t = {t} s); nothing was written"
                        );
                    }
                }
                writeln!(out, "{t},{u},{},{rate}", x[0])?;
                x = integrator.step(&p, &x, u);
            }
        }
    }
    crate::fs::write_atomic(&args.out, &out)
        .with_context(|| format!("{}: cannot write", args.out.display()))?;
    eprintln!("{} samples written to {}", n, args.out.display());
    Ok(())
}
