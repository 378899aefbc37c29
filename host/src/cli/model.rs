//! `neurocan model …`: inspect, export to JSON and import from JSON.
//!
//! Every error names the file it is about and what is wrong with it, in one line (the
//! decoder's and the JSON reader's messages name the field or check that failed).
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;
use neurocan_shared::control::{LawConfig, SafeLaw};
use neurocan_shared::model::controller::{decode_controller, ControllerFile, ControllerView};
use neurocan_shared::model::{decode, file_kind, ModelFile, NetworkKind};

/// Model file subcommands (network models and controller files alike).
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Print header, sizes, envelope, provenance and CRC status of a model file (for a
    /// controller file: its law, every gain and limit, and the nets it names).
    Inspect {
        /// The model file.
        file: PathBuf,
    },
    /// Write a model file as JSON (to stdout, or to --out).
    Export {
        /// The model file.
        file: PathBuf,
        /// Export as JSON (the only format for now; required so that a later format is a
        /// new flag, not a silent change).
        #[arg(long, required = true)]
        json: bool,
        /// Output path (default: standard output).
        #[arg(short, long)]
        out: Option<PathBuf>,
    },
    /// Verify a JSON model and write the binary model file.
    Import {
        /// The JSON model.
        json: PathBuf,
        /// Output model file.
        #[arg(short, long)]
        out: PathBuf,
    },
}

fn read(path: &PathBuf) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))
}

/// Run a model subcommand.
pub fn run(cmd: ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::Inspect { file } => {
            let bytes = read(&file)?;
            let fail = |e| anyhow::anyhow!("{}: {e}", file.display());
            if file_kind(&bytes).map_err(fail)? == NetworkKind::Controller {
                let view = decode_controller(&bytes).map_err(fail)?;
                print!("{}", describe_controller(&view, bytes.len()));
            } else {
                let view = decode(&bytes).map_err(fail)?;
                print!("{}", describe(&view, bytes.len()));
            }
            Ok(())
        }
        ModelCommand::Export { file, json: _, out } => {
            let bytes = read(&file)?;
            let fail = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: {e}", file.display());
            let text = if file_kind(&bytes).map_err(|e| fail(&e))? == NetworkKind::Controller {
                ControllerFile::from_bytes(&bytes)
                    .map_err(|e| fail(&e))?
                    .to_json()
            } else {
                ModelFile::from_bytes(&bytes)
                    .map_err(|e| fail(&e))?
                    .to_json()
            };
            match out {
                Some(path) => crate::fs::write_atomic(&path, (text + "\n").as_bytes())
                    .with_context(|| format!("{}: cannot write", path.display()))?,
                None => println!("{text}"),
            }
            Ok(())
        }
        ModelCommand::Import { json, out } => {
            let text = std::fs::read_to_string(&json)
                .with_context(|| format!("{}: cannot read", json.display()))?;
            let fail = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: {e}", json.display());
            let is_controller = serde_json::from_str::<serde_json::Value>(&text)
                .map(|v| v["kind"] == "controller")
                .unwrap_or(false);
            let (bytes, crc) = if is_controller {
                let file = ControllerFile::from_json(&text).map_err(|e| fail(&e))?;
                let bytes = file.to_bytes().map_err(|e| fail(&e))?;
                // to_bytes validated it; decoding again checks the bytes themselves.
                let crc = decode_controller(&bytes).map_err(|e| fail(&e))?.crc;
                (bytes, crc)
            } else {
                let model = ModelFile::from_json(&text).map_err(|e| fail(&e))?;
                let bytes = model.to_bytes().map_err(|e| fail(&e))?;
                let crc = decode(&bytes).map_err(|e| fail(&e))?.crc;
                (bytes, crc)
            };
            crate::fs::write_atomic(&out, &bytes)
                .with_context(|| format!("{}: cannot write", out.display()))?;
            println!("{}: {} bytes, CRC {crc:#010x}", out.display(), bytes.len());
            Ok(())
        }
    }
}

/// A human-readable description of a decoded controller file.
pub fn describe_controller(view: &ControllerView<'_>, len: usize) -> String {
    use std::fmt::Write;
    let h = &view.header;
    let mut s = String::new();
    let _ = writeln!(s, "name:        {}", h.name);
    let _ = writeln!(s, "kind:        {}", h.kind);
    let _ = writeln!(
        s,
        "format:      version {}",
        neurocan_shared::model::FORMAT_VERSION
    );
    let _ = writeln!(s, "size:        {len} bytes");
    let _ = writeln!(s, "crc:         {:#010x} (ok)", view.crc);
    let _ = writeln!(
        s,
        "law:         {} ({})",
        h.law.id().name(),
        h.law.id().label()
    );
    let _ = writeln!(s, "period:      {} s", h.law.period());
    let _ = writeln!(s, "torque:      ±{} N·m", h.law.torque_limit());
    match &h.law {
        LawConfig::Pd(c) => {
            let _ = writeln!(s, "gains:       kp {} kd {}", c.kp, c.kd);
        }
        LawConfig::Lqr(c) => {
            let _ = writeln!(
                s,
                "gains:       K {:?} on [alpha, beta, alpha_rate, beta_rate]",
                c.gains
            );
        }
        LawConfig::Nctc(c) | LawConfig::NctcIntegral(c) | LawConfig::NctcArm(c) => {
            let _ = writeln!(
                s,
                "gains:       l0 {} l1 {} ki {} (|integral| <= {}) arm {:?}",
                c.l0, c.l1, c.ki, c.integral_limit, c.arm_gains
            );
            let _ = writeln!(
                s,
                "limits:      |pendulum accel| <= {} |arm accel| <= {} rad/s^2",
                c.pendulum_accel_limit, c.arm_accel_limit
            );
            let safe = match c.fallback {
                SafeLaw::ZeroTorque => "zero torque".to_owned(),
                SafeLaw::Lqr(l) => format!("LQR K {:?}", l.gains),
            };
            let _ = writeln!(
                s,
                "safe law:    {safe} (envelope policy {:?})",
                c.envelope_policy
            );
        }
    }
    let crc = |c: Option<u32>| c.map_or("-".to_owned(), |c| format!("{c:#010x}"));
    let _ = writeln!(
        s,
        "nets:        n_u {} n_cr {}",
        crc(h.nets.n_u),
        crc(h.nets.n_cr)
    );
    let _ = writeln!(s, "provenance:  {}", h.provenance);
    s
}

/// A human-readable description of a decoded model.
pub fn describe(view: &neurocan_shared::model::ModelView<'_>, len: usize) -> String {
    use std::fmt::Write;
    let h = &view.header;
    let mut s = String::new();
    let _ = writeln!(s, "name:        {}", h.name);
    let _ = writeln!(s, "kind:        {}", h.kind);
    let _ = writeln!(
        s,
        "format:      version {}",
        neurocan_shared::model::FORMAT_VERSION
    );
    let _ = writeln!(
        s,
        "size:        {len} bytes, {} weights",
        view.weights.len()
    );
    let _ = writeln!(s, "crc:         {:#010x} (ok)", view.crc);
    let (lo, hi) = view
        .weights
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), w| {
            (lo.min(w), hi.max(w))
        });
    if !view.weights.is_empty() {
        let _ = writeln!(s, "weights:     min {lo:+.6e} max {hi:+.6e}");
    }
    for (i, l) in h.layers.iter().enumerate() {
        let _ = writeln!(
            s,
            "layer {i}:     {} -> {} {}{}",
            l.inputs,
            l.outputs,
            l.activation,
            if l.bias { " +bias" } else { " (no bias)" }
        );
    }
    // `beta (rad)` after the index when the file names its signals.
    let named = |list: neurocan_shared::model::SignalList<'_>, i: usize| {
        list.iter().nth(i).map_or(String::new(), |sig| {
            if sig.unit.is_empty() {
                format!(" {}", sig.name)
            } else {
                format!(" {} ({})", sig.name, sig.unit)
            }
        })
    };
    for (i, (n, r)) in h.input_norm.iter().zip(&h.envelope).enumerate() {
        let _ = writeln!(
            s,
            "input {i}:     offset {:+.6e} scale {:.6e}  envelope [{:+.6e}, {:+.6e}]{}",
            n.offset,
            n.scale,
            r.min,
            r.max,
            named(h.input_signals, i)
        );
    }
    for (i, n) in h.output_denorm.iter().enumerate() {
        let _ = writeln!(
            s,
            "output {i}:    offset {:+.6e} scale {:.6e}{}",
            n.offset,
            n.scale,
            named(h.output_signals, i)
        );
    }
    let specs = neurocan_shared::model::param_specs(h.kind);
    if specs.len() == h.params.len() && !specs.is_empty() {
        for (spec, value) in specs.iter().zip(&h.params) {
            let _ = writeln!(
                s,
                "param:       {} = {value}  ({}; {})",
                spec.name, spec.range, spec.doc
            );
        }
    } else if !h.params.is_empty() {
        let _ = writeln!(s, "params:      {:?}", h.params.as_slice());
    }
    if let Some(more) = crate::family::describe(view) {
        s.push_str(&more);
    }
    let _ = writeln!(
        s,
        "provenance:  {}",
        h.provenance.replace('\n', "\n             ")
    );
    s
}
