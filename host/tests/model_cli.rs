//! `neurocan model inspect|export|import`, run as the real binary: good files give the
//! documented output, bad ones exactly one line on stderr naming the file and what is
//! wrong, and a non-zero exit.

use std::path::{Path, PathBuf};
use std::process::Output;

use neurocan_shared::model::{decode, Activation, Affine, Interval, ModelFile};

mod common;

use common::{neurocan, scratch};

const SUITE: &str = "model_cli";

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A 2-4-1 model with a provenance and a real envelope.
fn model() -> ModelFile {
    let weights = (0..(2 * 4 + 4 + 4))
        .map(|i| i as f32 * 0.125 - 1.0)
        .collect();
    let mut m = ModelFile::mlp("cli-test", 2, 4, 1, Activation::Tanh, false, weights);
    m.provenance = "plant: furuta\ndata: cli test".to_owned();
    m.input_norm[1] = Affine {
        offset: 0.5,
        scale: 2.0,
    };
    m.envelope = vec![
        Interval {
            min: -1.5,
            max: 1.5,
        },
        Interval { min: 0.0, max: 1.0 },
    ];
    // The first input and the output named; the second input dimensionless.
    m.with_signals(&[("x", "m"), ("gain", "")], &[("force", "N")])
}

fn write_model(dir: &Path) -> (PathBuf, Vec<u8>) {
    let bytes = model().to_bytes().unwrap();
    let path = dir.join("net.ncan");
    std::fs::write(&path, &bytes).unwrap();
    (path, bytes)
}

/// Asserts a failed run: non-zero exit, nothing on stdout, exactly one line on stderr that
/// names `path` and contains `what`.
fn assert_one_line_error(out: &Output, path: &Path, what: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "must fail: {stderr}");
    assert_eq!(out.status.code(), Some(1));
    assert!(out.stdout.is_empty(), "stdout: {}", stdout(out));
    assert_eq!(stderr.lines().count(), 1, "one line: {stderr:?}");
    assert!(stderr.ends_with('\n'));
    assert!(
        stderr.starts_with(&format!("neurocan: {}: ", path.display())),
        "names the file: {stderr}"
    );
    assert!(stderr.contains(what), "says {what:?}: {stderr}");
}

#[test]
fn inspect_prints_header_sizes_envelope_provenance_and_crc() {
    let dir = scratch(SUITE, "inspect");
    let (path, bytes) = write_model(&dir);
    let crc = decode(&bytes).unwrap().crc;
    let out = neurocan(&["model", "inspect", path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = stdout(&out);
    for line in [
        "name:        cli-test".to_owned(),
        "kind:        mlp".to_owned(),
        format!(
            "format:      version {}",
            neurocan_shared::model::FORMAT_VERSION
        ),
        format!("size:        {} bytes, 16 weights", bytes.len()),
        format!("crc:         {crc:#010x} (ok)"),
        "weights:     min -1.000000e0 max +8.750000e-1".to_owned(),
        "layer 0:     2 -> 4 tanh +bias".to_owned(),
        "layer 1:     4 -> 1 linear (no bias)".to_owned(),
        "input 0:     offset +0.000000e0 scale 1.000000e0  envelope [-1.500000e0, +1.500000e0] \
         x (m)"
            .to_owned(),
        "input 1:     offset +5.000000e-1 scale 2.000000e0  envelope [+0.000000e0, +1.000000e0] \
         gain"
            .to_owned(),
        "output 0:    offset +0.000000e0 scale 1.000000e0 force (N)".to_owned(),
        "provenance:  plant: furuta".to_owned(),
        "             data: cli test".to_owned(),
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "missing {line:?} in\n{text}"
        );
    }
}

#[test]
fn export_then_import_gives_the_same_bytes() {
    let dir = scratch(SUITE, "round-trip");
    let (path, bytes) = write_model(&dir);
    let out = neurocan(&["model", "export", path.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json_text = stdout(&out);
    assert_eq!(ModelFile::from_json(&json_text).unwrap(), model());

    let json = dir.join("net.json");
    let out = neurocan(&[
        "model",
        "export",
        path.to_str().unwrap(),
        "--json",
        "-o",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    assert_eq!(std::fs::read_to_string(&json).unwrap(), json_text);

    let back = dir.join("back.ncan");
    let out = neurocan(&[
        "model",
        "import",
        json.to_str().unwrap(),
        "-o",
        back.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let crc = decode(&bytes).unwrap().crc;
    assert_eq!(
        stdout(&out),
        format!(
            "{}: {} bytes, CRC {crc:#010x}\n",
            back.display(),
            bytes.len()
        )
    );
    assert_eq!(std::fs::read(&back).unwrap(), bytes);
}

#[test]
fn bad_model_files_give_one_line_naming_the_file() {
    let dir = scratch(SUITE, "bad-files");
    let (_, bytes) = write_model(&dir);
    let flipped = dir.join("flipped.ncan");
    let mut damaged = bytes.clone();
    damaged[30] ^= 0x04;
    std::fs::write(&flipped, &damaged).unwrap();
    let truncated = dir.join("truncated.ncan");
    std::fs::write(&truncated, &bytes[..bytes.len() - 5]).unwrap();
    let text = dir.join("notes.txt");
    std::fs::write(&text, "these are not weights\n").unwrap();
    let missing = dir.join("missing.ncan");
    let cases = [
        (&flipped, "bad CRC: file says"),
        (
            &truncated,
            &*format!(
                "truncated: needs {} bytes, has {}",
                bytes.len(),
                bytes.len() - 5
            ),
        ),
        (&text, "bad magic: not a NeuroCAN model file"),
        (&missing, "cannot read: No such file or directory"),
    ];
    for (path, what) in cases {
        let p = path.to_str().unwrap();
        assert_one_line_error(&neurocan(&["model", "inspect", p]), path, what);
        assert_one_line_error(&neurocan(&["model", "export", p, "--json"]), path, what);
    }
}

#[test]
fn bad_json_gives_one_line_naming_the_file_and_the_field() {
    let dir = scratch(SUITE, "bad-json");
    let good = model().to_json();
    let out_path = dir.join("out.ncan");
    let out = out_path.to_str().unwrap();
    let cases = [
        (
            "wrong-type.json",
            good.replacen("-1.0", "\"heavy\"", 1),
            "field weights[0]: invalid type: string \"heavy\", expected f32",
        ),
        (
            "bad-activation.json",
            good.replace("\"tanh\"", "\"relu\""),
            "field layers[0].activation: unknown variant `relu`",
        ),
        (
            "zero-scale.json",
            good.replace("\"scale\": 2.0", "\"scale\": 0.0"),
            "invalid model: input normalisation entry 1 is not finite or has zero scale",
        ),
        (
            "short-weights.json",
            good.replacen("-1.0,", "", 1),
            "invalid model: shape mismatch in weights: expected 16, found 15",
        ),
        (
            "not-json.json",
            "NCAN\u{1}".to_owned(),
            ": expected value at line 1 column 1",
        ),
    ];
    for (name, text, what) in cases {
        assert_ne!(text, good, "{name}: the edit must apply");
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let result = neurocan(&["model", "import", path.to_str().unwrap(), "-o", out]);
        assert_one_line_error(&result, &path, what);
        assert!(!out_path.exists(), "{name}: nothing written");
        if name == "not-json.json" {
            let stderr = String::from_utf8_lossy(&result.stderr);
            assert!(!stderr.contains("field"), "no field to name: {stderr}");
        }
    }
    let missing = dir.join("missing.json");
    let result = neurocan(&["model", "import", missing.to_str().unwrap(), "-o", out]);
    assert_one_line_error(&result, &missing, "cannot read");
}

#[test]
fn controller_files_inspect_export_and_import_like_models() {
    use neurocan_shared::control::{LawConfig, LqrConfig};
    use neurocan_shared::model::controller::{ControllerFile, NetCrcs};
    let dir = scratch(SUITE, "controller");
    let file = ControllerFile::new(
        "controller-lqr",
        "cli test",
        LawConfig::Lqr(LqrConfig {
            gains: [-1.0, -40.0, -4.0, -7.5],
            period: 0.01,
            torque_limit: 30.0,
        }),
        NetCrcs::default(),
    );
    let bytes = file.to_bytes().unwrap();
    let path = dir.join("controller-lqr.ncan");
    std::fs::write(&path, &bytes).unwrap();
    let p = path.to_str().unwrap();
    let out = neurocan(&["model", "inspect", p]);
    assert!(out.status.success(), "{out:?}");
    let text = stdout(&out);
    assert!(text.contains("kind:        controller"), "{text}");
    assert!(text.contains("law:         lqr (LQR)"), "{text}");
    assert!(text.contains("-40.0") || text.contains("-40,"), "{text}");
    let json = dir.join("controller.json");
    let out = neurocan(&["model", "export", "--json", p, "-o", json.to_str().unwrap()]);
    assert!(out.status.success(), "{out:?}");
    let back = dir.join("back.ncan");
    let out = neurocan(&[
        "model",
        "import",
        json.to_str().unwrap(),
        "-o",
        back.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{out:?}");
    assert_eq!(
        std::fs::read(&back).unwrap(),
        bytes,
        "export then import is the identity"
    );
    // JSON that makes an invalid controller is refused with the decoder's reason.
    let text = std::fs::read_to_string(&json)
        .unwrap()
        .replace("\"period\": 0.01", "\"period\": -1.0");
    std::fs::write(&json, text).unwrap();
    let out = neurocan(&[
        "model",
        "import",
        json.to_str().unwrap(),
        "-o",
        back.to_str().unwrap(),
    ]);
    assert_one_line_error(&out, &json, "control period");
}

/// A family kind: `inspect` names each parameter with its range, `export` writes them as a
/// named object, `import` refuses a misspelt name naming it, and round-trips the rest.
#[test]
fn family_parameters_are_shown_and_read_by_name() {
    use neurocan_host::family::som;
    let dir = scratch(SUITE, "family-params");
    let config = som::maps(true)[2];
    let map = som::Map {
        config,
        prototypes: (0..30).map(|j| (f64::from(j) / 30.0, 0.5)).collect(),
    };
    let bytes = map
        .to_model_file(7, "cli-som", "cli test")
        .to_bytes()
        .unwrap();
    let path = dir.join("som.ncan");
    std::fs::write(&path, &bytes).unwrap();
    let p = path.to_str().unwrap();
    let text = stdout(&neurocan(&["model", "inspect", p]));
    for line in [
        "kind:        som",
        "param:       rows = 1  (an integer in [1, 65535]; lattice rows)",
        "param:       cols = 30  (an integer in [1, 65535]; lattice columns)",
        "param:       step = 7  (an integer in [0, 16777216]; inputs learnt so far (the position in the schedule))",
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "missing {line:?} in\n{text}"
        );
    }
    let json = stdout(&neurocan(&["model", "export", p, "--json"]));
    assert!(json.contains("\"radius_initial\": 10.0"), "{json}");
    let back = dir.join("back.ncan");
    let json_path = dir.join("som.json");
    std::fs::write(&json_path, &json).unwrap();
    let out = neurocan(&[
        "model",
        "import",
        json_path.to_str().unwrap(),
        "-o",
        back.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(std::fs::read(&back).unwrap(), bytes);
    let misspelt = dir.join("misspelt.json");
    std::fs::write(
        &misspelt,
        json.replace("\"radius_initial\"", "\"radius_start\""),
    )
    .unwrap();
    let out = neurocan(&[
        "model",
        "import",
        misspelt.to_str().unwrap(),
        "-o",
        back.to_str().unwrap(),
    ]);
    assert_one_line_error(
        &out,
        &misspelt,
        "field params: unknown parameter `radius_start` for som",
    );
}
