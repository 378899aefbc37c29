//! `neurocan model …`: inspect, export to JSON and import from JSON.
//!
//! Every error names the file it is about and what is wrong with it, in one line (the
//! decoder's and the JSON reader's messages name the field or check that failed).
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;
use neurocan_shared::model::{decode, ModelFile};

/// Model file subcommands.
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Print header, sizes, envelope, provenance and CRC status of a model file.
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
            let view = decode(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            print!("{}", describe(&view, bytes.len()));
            Ok(())
        }
        ModelCommand::Export { file, json: _, out } => {
            let bytes = read(&file)?;
            let model = ModelFile::from_bytes(&bytes)
                .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            let text = model.to_json();
            match out {
                Some(path) => std::fs::write(&path, text + "\n")
                    .with_context(|| format!("{}: cannot write", path.display()))?,
                None => println!("{text}"),
            }
            Ok(())
        }
        ModelCommand::Import { json, out } => {
            let text = std::fs::read_to_string(&json)
                .with_context(|| format!("{}: cannot read", json.display()))?;
            let model = ModelFile::from_json(&text)
                .map_err(|e| anyhow::anyhow!("{}: {e}", json.display()))?;
            let bytes = model
                .to_bytes()
                .map_err(|e| anyhow::anyhow!("{}: {e}", json.display()))?;
            // to_bytes validated the model; decoding again checks the bytes themselves.
            let crc = decode(&bytes)
                .map_err(|e| {
                    anyhow::anyhow!("{}: written model does not decode: {e}", json.display())
                })?
                .crc;
            std::fs::write(&out, &bytes)
                .with_context(|| format!("{}: cannot write", out.display()))?;
            println!("{}: {} bytes, CRC {crc:#010x}", out.display(), bytes.len());
            Ok(())
        }
    }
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
    for (i, (n, r)) in h.input_norm.iter().zip(&h.envelope).enumerate() {
        let _ = writeln!(
            s,
            "input {i}:     offset {:+.6e} scale {:.6e}  envelope [{:+.6e}, {:+.6e}]",
            n.offset, n.scale, r.min, r.max
        );
    }
    for (i, n) in h.output_denorm.iter().enumerate() {
        let _ = writeln!(
            s,
            "output {i}:    offset {:+.6e} scale {:.6e}",
            n.offset, n.scale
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
