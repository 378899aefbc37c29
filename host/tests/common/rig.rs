//! Simulated rigs that differ from the configured plant, each described by a [`Rig`]: its
//! parameter file (read by the simulator that writes its logs and by nothing else), its
//! angle-only logs as an encoder logs them, and the configs that name them.

use std::path::{Path, PathBuf};

use super::neurocan;

/// A rig, and the nominal plant its user configures.
#[derive(Clone, Copy, Debug)]
pub struct Rig {
    /// Short name, for scratch folders.
    pub name: &'static str,
    /// The rig's parameter file, under `tests/rigs`.
    pub params: &'static str,
    /// The configured plant's `[plant] name`.
    pub plant: &'static str,
    /// A `host/configs` parameter file the configured plant takes (copied beside the
    /// configs), if any.
    pub nominal_params: Option<&'static str>,
    /// The thesis signal's amplitude of each open-loop log, and of the held-out log.
    pub amplitudes: [f64; 5],
    pub heldout_amplitude: f64,
    /// The drop records' APRBS amplitude and length (s).
    pub drop_amplitude: f64,
    pub drop_duration: f64,
    /// The rig cycle's excitation amplitude, in the plant input's unit.
    pub excitation: f32,
    /// Extra samples of sensor delay in the rig's loop (the configs declare it in
    /// `[control] delay`; a parameter file cannot hold it).
    pub delay: u8,
}

/// The QUBE rig: a Quanser QUBE-Servo 2 (voltage drive) with its pendulum 15 %
/// heavier, twice the arm friction, 8 % more winding resistance and one extra sample of
/// delay, configured as the nominal `qube-servo-2` voltage set.
pub const QUBE: Rig = Rig {
    name: "qube",
    params: "qube-heavy.toml",
    plant: "qube-servo-2",
    nominal_params: Some("qube-servo-2-voltage.toml"),
    amplitudes: [1.0, 2.0, 3.0, 4.0, 5.0],
    heldout_amplitude: 3.0,
    drop_amplitude: 10.0,
    drop_duration: 0.6,
    excitation: 4.0,
    delay: 1,
};

/// A thesis-lab rig worn in use (`tests/rigs/thesis-lab-worn.toml`), configured as the
/// nominal `thesis-lab` set (torque drive).
pub const THESIS_LAB: Rig = Rig {
    name: "thesis-lab",
    params: "thesis-lab-worn.toml",
    plant: "thesis-lab",
    nominal_params: None,
    amplitudes: [2.0, 4.0, 6.0, 8.0, 10.0],
    heldout_amplitude: 6.0,
    drop_amplitude: 30.0,
    drop_duration: 1.0,
    excitation: 6.0,
    delay: 0,
};

impl Rig {
    /// The rig's parameter file.
    pub fn params_path(&self) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/rigs")
            .join(self.params)
    }

    /// Simulate one angles-only rig log as an encoder logs it (2,048 counts, 0.5 mrad).
    pub fn log(&self, dir: &Path, name: &str, x0: &str, input: &str, duration: &str, seed: u64) {
        let out = dir.join(name);
        let run = neurocan(&[
            "simulate",
            "--params",
            self.params_path().to_str().unwrap(),
            "--x0",
            x0,
            "--input",
            input,
            "--duration",
            duration,
            "--encoder-counts",
            "2048",
            "--angle-noise",
            "0.0005",
            "--seed",
            &seed.to_string(),
            "--angles-only",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }

    /// The bootstrap logs in `dir`: five open-loop logs of the thesis signal at the rig's
    /// amplitudes (`log1.csv`…), the held-out `heldout.csv` (another seed) and `drops`
    /// near-upright drop records (`drop0.csv`…, released at up to ±0.4 rad, spinning a
    /// little, motor driven). Returns the `[data.recorded]` lines without `upright`, and the
    /// drop records' names quoted for a TOML list.
    pub fn bootstrap_logs(&self, dir: &Path, drops: u64) -> (String, Vec<String>) {
        if let Some(file) = self.nominal_params {
            std::fs::copy(
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("configs")
                    .join(file),
                dir.join(file),
            )
            .unwrap();
        }
        for (k, a) in (1..).zip(self.amplitudes) {
            self.log(
                dir,
                &format!("log{k}.csv"),
                "0,3.141592653589793,0,0",
                &format!("thesis:amplitude={a},f_start=0.3,f_end=2.0,wobble=0.3,seed={k}"),
                "8.1",
                k,
            );
        }
        let mut names = Vec::new();
        for k in 0..drops {
            let beta = (k as f64 * 0.37).sin() * 0.4;
            let rate = (k as f64 * 1.3).cos() * 2.0;
            let name = format!("drop{k}.csv");
            self.log(
                dir,
                &name,
                &format!("0,{beta},0,{rate}"),
                &format!(
                    "aprbs:amplitude={},min_hold=2,max_hold=6,seed={k}",
                    self.drop_amplitude
                ),
                &self.drop_duration.to_string(),
                100 + k,
            );
            names.push(format!("\"{name}\""));
        }
        self.log(
            dir,
            "heldout.csv",
            "0,3.141592653589793,0,0",
            &format!(
                "thesis:amplitude={},f_start=0.3,f_end=2.0,wobble=0.3,seed=99",
                self.heldout_amplitude
            ),
            "5.01",
            77,
        );
        let logs = "format = \"csv\"\nfiles = [\"log1.csv\", \"log2.csv\", \"log3.csv\", \"log4.csv\", \"log5.csv\"]\ntest = \"heldout.csv\"\n";
        (logs.to_string(), names)
    }

    /// A config in `dir` of the rig's configured plant, with `params` as its `[plant]`
    /// parameter file if given and `extra` appended after `[control]`; the demos off, start
    /// at 15°.
    pub fn config(&self, dir: &Path, name: &str, params: Option<&str>, extra: &str) -> PathBuf {
        let amplitudes = self.amplitudes.map(|a| format!("{a:.1}")).join(", ");
        let params = params.map_or(String::new(), |p| format!("params = \"{p}\"\n"));
        let text = format!(
            "# Some laws fall on the design (PD and NCTC in the servo run): not what this tests.\n\
             failures_expected = true\n\
             [plant]\nname = \"{}\"\n{params}\
             [excitation]\namplitudes = [{amplitudes}]\n\
             signal = {{ kind = \"thesis\", amplitude = 1.0, f_start = 0.3, f_end = 2.0, wobble = 0.3, seed = 0 }}\n\
             [demos]\nenabled = false\n[control]\nstart_deg = 15.0\n{extra}",
            self.plant
        );
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }
}

/// The QUBE rig's bootstrap logs ([`Rig::bootstrap_logs`]).
pub fn bootstrap_logs(dir: &Path, drops: u64) -> (String, Vec<String>) {
    QUBE.bootstrap_logs(dir, drops)
}

/// A QUBE config with `params` as its `[plant]` parameter file ([`Rig::config`]).
pub fn config(dir: &Path, name: &str, params: &str, recorded: &str) -> PathBuf {
    QUBE.config(dir, name, Some(params), recorded)
}
