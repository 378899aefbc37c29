//! Excitation signals for identification, sampled at the data rate and reproducible from a
//! seed: the same [`Signal`] and sample count always give the same numbers.
//!
//! - [`Signal::Thesis`]: the thesis' torque, `T(t) = T0 (1 − t/T) sin φ(t)` with a linearly
//!   decreasing amplitude and a varying frequency: the instantaneous frequency sweeps from
//!   `f_start` to `f_end` and is modulated by ±`wobble` (relative) with a seeded phase.
//! - [`Signal::Multisine`]: `components` sines with frequencies evenly spread over
//!   `[f_min, f_max]`, Schroeder phases plus a seeded offset, scaled to peak `amplitude`.
//! - [`Signal::Chirp`]: a linear sweep from `f_start` to `f_end` at constant amplitude.
//! - [`Signal::Aprbs`]: amplitude-modulated pseudo-random binary: seeded levels uniform in
//!   `±amplitude`, each held for a seeded number of samples in `[min_hold, max_hold]`.
//! - [`Signal::Sine`], [`Signal::Step`], [`Signal::Zero`]: simple tests.
//!
//! A signal is written in TOML as a table with `kind = "thesis"` and its fields, or on the
//! command line as `KIND:field=value,field=value` ([`Signal::parse`]); either way an unknown
//! or mistyped field gets an error naming it.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use std::f64::consts::PI;

/// An excitation signal (see the module doc for each kind).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Signal {
    /// Linearly decreasing amplitude with a varying frequency (thesis, Fig. 6).
    Thesis {
        /// Initial amplitude `T0`.
        amplitude: f64,
        /// Start of the frequency sweep (Hz).
        #[serde(default = "default_f_start")]
        f_start: f64,
        /// End of the frequency sweep (Hz).
        #[serde(default = "default_f_end")]
        f_end: f64,
        /// Relative frequency modulation depth in `[0, 1)`.
        #[serde(default = "default_wobble")]
        wobble: f64,
        /// Seed of the modulation phase.
        #[serde(default)]
        seed: u64,
    },
    /// A sum of sines.
    Multisine {
        /// Peak amplitude.
        amplitude: f64,
        /// Lowest frequency (Hz).
        f_min: f64,
        /// Highest frequency (Hz).
        f_max: f64,
        /// Number of sines.
        #[serde(default = "default_components")]
        components: usize,
        /// Seed of the phase offset.
        #[serde(default)]
        seed: u64,
    },
    /// A linear frequency sweep.
    Chirp {
        /// Amplitude.
        amplitude: f64,
        /// Start frequency (Hz).
        f_start: f64,
        /// End frequency (Hz).
        f_end: f64,
    },
    /// Amplitude-modulated pseudo-random binary sequence.
    Aprbs {
        /// Largest level.
        amplitude: f64,
        /// Shortest hold (samples).
        min_hold: usize,
        /// Longest hold (samples).
        max_hold: usize,
        /// Seed of the levels and holds.
        #[serde(default)]
        seed: u64,
    },
    /// `amplitude · sin(2π f t)`.
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Frequency (Hz).
        frequency: f64,
    },
    /// `amplitude` from time `at` on.
    Step {
        /// Level after the step.
        amplitude: f64,
        /// Step time (s).
        #[serde(default)]
        at: f64,
    },
    /// No input.
    Zero,
}

fn default_f_start() -> f64 {
    0.3
}
fn default_f_end() -> f64 {
    2.0
}
fn default_wobble() -> f64 {
    0.3
}
fn default_components() -> usize {
    10
}

/// Why a signal cannot be generated or parsed.
#[derive(Debug, Error, PartialEq)]
pub enum SignalError {
    /// A field is out of range.
    #[error("signal {kind}: field `{field}` {problem}")]
    Field {
        /// The signal kind.
        kind: &'static str,
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: &'static str,
    },
    /// The sample period is not positive.
    #[error("sample period {0} s must be positive and finite")]
    SamplePeriod(f64),
    /// The command-line form did not parse.
    #[error("signal `{text}`: {message}")]
    Parse {
        /// What was given.
        text: String,
        /// The parser's message (names the field).
        message: String,
    },
}

impl Signal {
    /// The kind as written in TOML.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Thesis { .. } => "thesis",
            Self::Multisine { .. } => "multisine",
            Self::Chirp { .. } => "chirp",
            Self::Aprbs { .. } => "aprbs",
            Self::Sine { .. } => "sine",
            Self::Step { .. } => "step",
            Self::Zero => "zero",
        }
    }

    /// The thesis signal with amplitude `T0` and default frequencies.
    pub fn thesis(amplitude: f64, seed: u64) -> Self {
        Self::Thesis {
            amplitude,
            f_start: default_f_start(),
            f_end: default_f_end(),
            wobble: default_wobble(),
            seed,
        }
    }

    /// A copy with the amplitude replaced (the training-cycle schedule uses this).
    pub fn with_amplitude(&self, value: f64) -> Self {
        let mut s = self.clone();
        match &mut s {
            Self::Thesis { amplitude, .. }
            | Self::Multisine { amplitude, .. }
            | Self::Chirp { amplitude, .. }
            | Self::Aprbs { amplitude, .. }
            | Self::Sine { amplitude, .. }
            | Self::Step { amplitude, .. } => *amplitude = value,
            Self::Zero => {}
        }
        s
    }

    /// A copy with the seed replaced (no effect on unseeded kinds).
    pub fn with_seed(&self, value: u64) -> Self {
        let mut s = self.clone();
        match &mut s {
            Self::Thesis { seed, .. } | Self::Multisine { seed, .. } | Self::Aprbs { seed, .. } => {
                *seed = value
            }
            _ => {}
        }
        s
    }

    /// Parse `KIND:field=value,…` (e.g. `chirp:amplitude=1,f_start=0.1,f_end=3`).
    pub fn parse(text: &str) -> Result<Self, SignalError> {
        let (kind, rest) = text.split_once(':').unwrap_or((text, ""));
        let mut doc = format!("kind = {:?}\n", kind.trim());
        for pair in rest.split(',').filter(|p| !p.trim().is_empty()) {
            let Some((key, value)) = pair.split_once('=') else {
                return Err(SignalError::Parse {
                    text: text.to_owned(),
                    message: format!("`{pair}` is not field=value"),
                });
            };
            doc.push_str(&format!("{} = {}\n", key.trim(), value.trim()));
        }
        let signal: Signal = toml::from_str(&doc).map_err(|e| SignalError::Parse {
            text: text.to_owned(),
            message: e.message().to_owned(),
        })?;
        signal.validate()?;
        Ok(signal)
    }

    /// Check every field.
    pub fn validate(&self) -> Result<(), SignalError> {
        let kind = self.kind();
        let err = |field, problem| {
            Err(SignalError::Field {
                kind,
                field,
                problem,
            })
        };
        let amplitude_ok = |v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                err("amplitude", "must be finite")
            }
        };
        let frequency_ok = |field, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                err(field, "must be a finite frequency >= 0")
            }
        };
        match *self {
            Self::Thesis {
                amplitude,
                f_start,
                f_end,
                wobble,
                ..
            } => {
                amplitude_ok(amplitude)?;
                frequency_ok("f_start", f_start)?;
                frequency_ok("f_end", f_end)?;
                if !(0.0..1.0).contains(&wobble) {
                    return err("wobble", "must lie in [0, 1)");
                }
            }
            Self::Multisine {
                amplitude,
                f_min,
                f_max,
                components,
                ..
            } => {
                amplitude_ok(amplitude)?;
                frequency_ok("f_min", f_min)?;
                if !(f_max.is_finite() && f_max >= f_min) {
                    return err("f_max", "must be finite and at least f_min");
                }
                if components == 0 {
                    return err("components", "must be at least 1");
                }
            }
            Self::Chirp {
                amplitude,
                f_start,
                f_end,
            } => {
                amplitude_ok(amplitude)?;
                frequency_ok("f_start", f_start)?;
                frequency_ok("f_end", f_end)?;
            }
            Self::Aprbs {
                amplitude,
                min_hold,
                max_hold,
                ..
            } => {
                amplitude_ok(amplitude)?;
                if min_hold == 0 {
                    return err("min_hold", "must be at least 1 sample");
                }
                if max_hold < min_hold {
                    return err("max_hold", "must be at least min_hold");
                }
            }
            Self::Sine {
                amplitude,
                frequency,
            } => {
                amplitude_ok(amplitude)?;
                frequency_ok("frequency", frequency)?;
            }
            Self::Step { amplitude, at } => {
                amplitude_ok(amplitude)?;
                if !at.is_finite() {
                    return err("at", "must be finite");
                }
            }
            Self::Zero => {}
        }
        Ok(())
    }

    /// `n` samples at period `dt` (sample `k` at time `k·dt`).
    pub fn sample(&self, n: usize, dt: f64) -> Result<Vec<f64>, SignalError> {
        self.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SignalError::SamplePeriod(dt));
        }
        let duration = n as f64 * dt;
        let time = |k: usize| k as f64 * dt;
        Ok(match *self {
            Self::Thesis {
                amplitude,
                f_start,
                f_end,
                wobble,
                seed,
            } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let offset = rng.random_range(0.0..2.0 * PI);
                let mod_rate = rng.random_range(0.3..0.7); // Hz of the frequency wobble
                let mut phase = 0.0f64;
                (0..n)
                    .map(|k| {
                        let t = time(k);
                        let value = amplitude * (1.0 - t / duration) * phase.sin();
                        let sweep = f_start + (f_end - f_start) * t / duration;
                        let f = sweep * (1.0 + wobble * (2.0 * PI * mod_rate * t + offset).sin());
                        phase += 2.0 * PI * f * dt;
                        value
                    })
                    .collect()
            }
            Self::Multisine {
                amplitude,
                f_min,
                f_max,
                components,
                seed,
            } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let offset = rng.random_range(0.0..2.0 * PI);
                let m = components as f64;
                let freqs: Vec<f64> = (0..components)
                    .map(|i| {
                        if components == 1 {
                            f_min
                        } else {
                            f_min + (f_max - f_min) * i as f64 / (m - 1.0)
                        }
                    })
                    .collect();
                let raw: Vec<f64> = (0..n)
                    .map(|k| {
                        let t = time(k);
                        freqs
                            .iter()
                            .enumerate()
                            .map(|(i, f)| {
                                let i = i as f64 + 1.0;
                                let schroeder = -PI * i * (i - 1.0) / m;
                                (2.0 * PI * f * t + schroeder + offset).sin()
                            })
                            .sum()
                    })
                    .collect();
                let peak = raw.iter().fold(0.0f64, |p, v| p.max(v.abs()));
                let gain = if peak > 0.0 { amplitude / peak } else { 0.0 };
                raw.into_iter().map(|v| v * gain).collect()
            }
            Self::Chirp {
                amplitude,
                f_start,
                f_end,
            } => (0..n)
                .map(|k| {
                    let t = time(k);
                    let rate = (f_end - f_start) / duration;
                    amplitude * (2.0 * PI * (f_start * t + 0.5 * rate * t * t)).sin()
                })
                .collect(),
            Self::Aprbs {
                amplitude,
                min_hold,
                max_hold,
                seed,
            } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let mut out = Vec::with_capacity(n);
                while out.len() < n {
                    let level = rng.random_range(-1.0..=1.0) * amplitude;
                    let hold = rng.random_range(min_hold..=max_hold);
                    out.extend(std::iter::repeat_n(level, hold.min(n - out.len())));
                }
                out
            }
            Self::Sine {
                amplitude,
                frequency,
            } => (0..n)
                .map(|k| amplitude * (2.0 * PI * frequency * time(k)).sin())
                .collect(),
            Self::Step { amplitude, at } => (0..n)
                .map(|k| if time(k) >= at { amplitude } else { 0.0 })
                .collect(),
            Self::Zero => vec![0.0; n],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_signal_decreases_linearly_and_is_seeded() {
        let s = Signal::thesis(6.0, 3);
        let a = s.sample(1000, 0.01).unwrap();
        assert_eq!(a, s.sample(1000, 0.01).unwrap());
        assert_ne!(a, s.with_seed(4).sample(1000, 0.01).unwrap());
        // Envelope: |T(t)| ≤ T0 (1 − t/T).
        for (k, v) in a.iter().enumerate() {
            let bound = 6.0 * (1.0 - k as f64 / 1000.0) + 1e-12;
            assert!(v.abs() <= bound, "sample {k}: {v} above {bound}");
        }
        // The first half is louder than the second.
        let energy = |s: &[f64]| s.iter().map(|v| v * v).sum::<f64>();
        assert!(energy(&a[..500]) > 3.0 * energy(&a[500..]));
    }

    #[test]
    fn multisine_peaks_at_its_amplitude_and_aprbs_holds_levels() {
        let m = Signal::Multisine {
            amplitude: 2.0,
            f_min: 0.1,
            f_max: 3.0,
            components: 8,
            seed: 1,
        }
        .sample(500, 0.01)
        .unwrap();
        let peak = m.iter().fold(0.0f64, |p, v| p.max(v.abs()));
        assert!((peak - 2.0).abs() < 1e-12);
        let a = Signal::Aprbs {
            amplitude: 1.0,
            min_hold: 10,
            max_hold: 30,
            seed: 2,
        }
        .sample(600, 0.01)
        .unwrap();
        assert_eq!(a.len(), 600);
        let mut run = 1;
        let mut runs = Vec::new();
        for w in a.windows(2) {
            if w[0] == w[1] {
                run += 1;
            } else {
                runs.push(run);
                run = 1;
            }
        }
        assert!(runs.iter().all(|&r| r >= 10), "{runs:?}");
        assert!(a.iter().all(|v| v.abs() <= 1.0));
    }

    #[test]
    fn chirp_sweeps_its_frequency() {
        let c = Signal::Chirp {
            amplitude: 1.0,
            f_start: 0.5,
            f_end: 5.0,
        }
        .sample(1000, 0.01)
        .unwrap();
        let crossings = |s: &[f64]| s.windows(2).filter(|w| w[0] < 0.0 && w[1] >= 0.0).count();
        assert!(crossings(&c[500..]) > 2 * crossings(&c[..500]));
    }

    #[test]
    fn parse_names_bad_fields() {
        let s = Signal::parse("chirp:amplitude=1,f_start=0.1,f_end=3").unwrap();
        assert_eq!(
            s,
            Signal::Chirp {
                amplitude: 1.0,
                f_start: 0.1,
                f_end: 3.0
            }
        );
        let e = Signal::parse("chirp:amplitude=1,f_strt=0.1,f_end=3").unwrap_err();
        assert!(e.to_string().contains("f_strt"), "{e}");
        let e = Signal::parse("sine:amplitude=1,frequency=-2").unwrap_err();
        assert!(e.to_string().contains("frequency"), "{e}");
        let e = Signal::parse("sine:amplitude=\"loud\",frequency=2").unwrap_err();
        assert!(
            e.to_string().contains("amplitude") || e.to_string().contains("float"),
            "{e}"
        );
        assert!(Signal::parse("noise:amplitude=1").is_err());
        assert_eq!(Signal::parse("zero").unwrap(), Signal::Zero);
    }
}
