//! The identification excitation: a known signal a node adds to its controller's output
//! while it balances, so that the closed loop can be identified (issue 22).
//!
//! This module is the contract both sides read: what an excitation is ([`ExcitationSpec`]:
//! the signal and its band, the amplitude, the seed, the duration), the rules a spec obeys
//! ([`ExcitationSpec::validate`]) and the states a node reports ([`ExcitationState`]). The
//! generator that turns a spec into samples, and the rules of when a node adds them, are
//! `neurocan_firmware::control::excitation`; the CAN messages that start, stop and report it
//! are [`crate::can::ExcitationCommand`] and [`crate::can::ExcitationStatus`].
//!
//! Units: the amplitude is in the plant input's unit (N·m for a torque-driven plant, V for a
//! voltage-driven one: the unit of the actuator frame's command), durations and holds in
//! control periods (samples), multisine frequencies in harmonics of one
//! [`MULTISINE_PERIOD`]-sample period, i.e. `m / (MULTISINE_PERIOD · T)` Hz at period `T`.

use core::fmt;

use serde::{Deserialize, Serialize};

/// Samples in one period of a multisine: its harmonic `m` has the frequency
/// `m / (MULTISINE_PERIOD · T)` (0.098 Hz per harmonic at 100 Hz).
pub const MULTISINE_PERIOD: u32 = 1024;

/// Sines a multisine sums at most; a wider band takes every `s`-th harmonic (see
/// [`ExcitationSpec::harmonics`]).
pub const MAX_SINES: usize = 16;

/// Largest seed (the command frame's seed is 12 bits wide).
pub const SEED_MAX: u16 = 4095;

/// The command frame's amplitude step (its signal's factor): a node runs the amplitude
/// rounded to a multiple of it (see [`ExcitationSpec::as_sent`]).
pub const AMPLITUDE_STEP: f32 = 0.0005;

/// Smallest amplitude a spec may have: one step, so the frame never carries zero.
pub const AMPLITUDE_MIN: f32 = AMPLITUDE_STEP;

/// Largest amplitude the command frame carries (16 bits of 0.0005 units).
pub const AMPLITUDE_MAX: f32 = 32.7675;

/// The pendulum angle (rad, |β| of the measured state) beyond which a node stops an
/// excitation at once: about 20°, outside any balancing run, inside the 30° a setpoint
/// experiment may start from. An excitation is never added to a falling pendulum.
pub const BETA_GUARD: f32 = 0.35;

/// The kind of an excitation signal. The code is the wire value (0 on the wire is "stop" in
/// the command and "none" in the status).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExcitationKind {
    /// Pseudo-random binary sequence.
    Prbs = 1,
    /// Amplitude-modulated PRBS.
    Aprbs = 2,
    /// A sum of sines.
    Multisine = 3,
}

impl ExcitationKind {
    /// Every kind.
    pub const ALL: [ExcitationKind; 3] = [Self::Prbs, Self::Aprbs, Self::Multisine];

    /// The kind with wire code `code`.
    pub fn from_code(code: u64) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u64 == code)
    }

    /// The short lower-case name users type.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Prbs => "prbs",
            Self::Aprbs => "aprbs",
            Self::Multisine => "multisine",
        }
    }

    /// The kind called `name` (see [`Self::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// The signal and its band.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum ExcitationSignal {
    /// `±amplitude` from a maximum-length 15-bit LFSR (period 32,767 levels), each level
    /// held `hold` samples: the clock divider, which sets the band (flat power up to about
    /// `1 / (3 · hold · T)` Hz).
    Prbs {
        /// Samples each level is held (≥ 1).
        hold: u8,
    },
    /// Levels uniform in `[−amplitude, amplitude)`, each held a number of samples uniform
    /// in `[hold_min, hold_max]`.
    Aprbs {
        /// Shortest hold (≥ 1).
        hold_min: u8,
        /// Longest hold (≥ `hold_min`).
        hold_max: u8,
    },
    /// Sines at harmonics `lowest..=highest` of `1 / (MULTISINE_PERIOD · T)` (every `s`-th
    /// one when the band holds more than [`MAX_SINES`]).
    Multisine {
        /// Lowest harmonic (≥ 1).
        lowest: u8,
        /// Highest harmonic (≥ `lowest`).
        highest: u8,
    },
}

impl ExcitationSignal {
    /// Its kind.
    pub const fn kind(&self) -> ExcitationKind {
        match self {
            Self::Prbs { .. } => ExcitationKind::Prbs,
            Self::Aprbs { .. } => ExcitationKind::Aprbs,
            Self::Multisine { .. } => ExcitationKind::Multisine,
        }
    }

    /// The band as the command frame carries it: `(BandLow, BandHigh)`, the hold (twice) of
    /// a PRBS, the holds of an APRBS, the harmonics of a multisine.
    pub const fn band(&self) -> (u8, u8) {
        match *self {
            Self::Prbs { hold } => (hold, hold),
            Self::Aprbs { hold_min, hold_max } => (hold_min, hold_max),
            Self::Multisine { lowest, highest } => (lowest, highest),
        }
    }

    /// The signal of `kind` with band `(low, high)` as the frame carries it (see
    /// [`Self::band`]); not checked (see [`ExcitationSpec::validate`]).
    pub const fn from_band(kind: ExcitationKind, low: u8, high: u8) -> Self {
        match kind {
            ExcitationKind::Prbs => Self::Prbs { hold: low },
            ExcitationKind::Aprbs => Self::Aprbs {
                hold_min: low,
                hold_max: high,
            },
            ExcitationKind::Multisine => Self::Multisine {
                lowest: low,
                highest: high,
            },
        }
    }
}

/// One excitation: what a node adds to its controller's output, sample by sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationSpec {
    /// The signal and its band.
    pub signal: ExcitationSignal,
    /// Bound on every sample, `|e_k| ≤ amplitude`, in the plant input's unit (N·m or V);
    /// from [`AMPLITUDE_MIN`] to [`AMPLITUDE_MAX`]. The frame carries it in steps of
    /// [`AMPLITUDE_STEP`]: what a node runs is [`ExcitationSpec::as_sent`].
    pub amplitude: f32,
    /// The seed (0 to [`SEED_MAX`]); for a multisine, 0 gives Schroeder phases.
    pub seed: u16,
    /// Samples to add (control periods); 0 runs until stopped.
    pub periods: u16,
}

/// Why a spec is refused; each names the command frame's signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ExcitationError {
    /// The amplitude is not a finite number from [`AMPLITUDE_MIN`] to [`AMPLITUDE_MAX`].
    Amplitude,
    /// The lower band value is zero (a hold of no samples, or harmonic 0: DC).
    BandLow,
    /// The upper band value is below the lower one (or differs from it for a PRBS).
    BandHigh,
    /// The seed exceeds [`SEED_MAX`].
    Seed,
}

impl ExcitationError {
    /// The command frame's signal the error is about.
    pub const fn signal(self) -> &'static str {
        match self {
            Self::Amplitude => "Amplitude",
            Self::BandLow => "BandLow",
            Self::BandHigh => "BandHigh",
            Self::Seed => "Seed",
        }
    }
}

impl fmt::Display for ExcitationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Amplitude => write!(
                f,
                "excitation amplitude must be finite, from {AMPLITUDE_MIN} to {AMPLITUDE_MAX}"
            ),
            Self::BandLow => f.write_str(
                "excitation band: a hold must be at least 1 sample, a harmonic at least 1",
            ),
            Self::BandHigh => f.write_str(
                "excitation band: the upper value must not be below the lower one (a PRBS has one hold)",
            ),
            Self::Seed => write!(f, "excitation seed must be at most {SEED_MAX}"),
        }
    }
}

impl core::error::Error for ExcitationError {}

impl ExcitationSpec {
    /// Check every field against the rules of [`ExcitationSignal`] and the frame's ranges.
    pub fn validate(&self) -> Result<(), ExcitationError> {
        if !(self.amplitude >= AMPLITUDE_MIN && self.amplitude <= AMPLITUDE_MAX) {
            return Err(ExcitationError::Amplitude);
        }
        if self.seed > SEED_MAX {
            return Err(ExcitationError::Seed);
        }
        let (low, high) = self.signal.band();
        if low == 0 {
            return Err(ExcitationError::BandLow);
        }
        if high < low {
            return Err(ExcitationError::BandHigh);
        }
        Ok(())
    }

    /// The harmonics a multisine sums, lowest first (empty for the other kinds): `lowest`,
    /// `lowest + s`, … up to `highest`, with the step `s = ⌈(highest − lowest + 1) /
    /// MAX_SINES⌉`, so at most [`MAX_SINES`] of them.
    pub fn harmonics(&self) -> Harmonics {
        match self.signal {
            ExcitationSignal::Multisine { lowest, highest } if lowest >= 1 && highest >= lowest => {
                let width = u32::from(highest - lowest) + 1;
                let step = width.div_ceil(MAX_SINES as u32);
                Harmonics {
                    next: u32::from(lowest),
                    step,
                    left: width.div_ceil(step),
                }
            }
            _ => Harmonics {
                next: 0,
                step: 1,
                left: 0,
            },
        }
    }
}

/// The harmonics of a multisine (see [`ExcitationSpec::harmonics`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Harmonics {
    next: u32,
    step: u32,
    left: u32,
}

impl Iterator for Harmonics {
    type Item = u32;

    fn next(&mut self) -> Option<u32> {
        if self.left == 0 {
            return None;
        }
        let m = self.next;
        self.left -= 1;
        self.next = self.next.saturating_add(self.step);
        Some(m)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.left as usize, Some(self.left as usize))
    }
}

/// What a node's excitation is doing, as its status frame reports it. The code is the wire
/// value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExcitationState {
    /// None since the node started.
    #[default]
    Off = 0,
    /// Adding samples.
    Running = 1,
    /// Ended after its duration.
    Finished = 2,
    /// Ended by a stop command.
    Stopped = 3,
    /// Ended because the controller engaged its safe law (fallback).
    Fallback = 4,
    /// Ended because the controller flagged an input outside a net's training envelope.
    Envelope = 5,
    /// Ended because the pendulum left [`BETA_GUARD`].
    Guard = 6,
    /// Ended because a sensor value or the controller's output was not finite.
    NonFinite = 7,
    /// Ended by a mode command, a fault or a commit (the controller changed or stopped).
    ModeChange = 8,
    /// A start refused: the node was not running a controller.
    Refused = 9,
}

impl ExcitationState {
    /// Every state.
    pub const ALL: [ExcitationState; 10] = [
        Self::Off,
        Self::Running,
        Self::Finished,
        Self::Stopped,
        Self::Fallback,
        Self::Envelope,
        Self::Guard,
        Self::NonFinite,
        Self::ModeChange,
        Self::Refused,
    ];

    /// The state with wire code `code`.
    pub fn from_code(code: u64) -> Option<Self> {
        Self::ALL.into_iter().find(|s| *s as u64 == code)
    }

    /// A short lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Off => "off",
            Self::Running => "running",
            Self::Finished => "finished",
            Self::Stopped => "stopped",
            Self::Fallback => "fallback",
            Self::Envelope => "envelope",
            Self::Guard => "guard",
            Self::NonFinite => "non-finite",
            Self::ModeChange => "mode-change",
            Self::Refused => "refused",
        }
    }

    /// What the state means, for the host to show.
    pub const fn describe(self) -> &'static str {
        match self {
            Self::Off => "no excitation since the node started",
            Self::Running => "adding samples to the controller's output",
            Self::Finished => "ended after its duration",
            Self::Stopped => "ended by a stop command",
            Self::Fallback => "ended: the controller engaged its safe law",
            Self::Envelope => "ended: a net input left its training envelope",
            Self::Guard => "ended: the pendulum angle left the excitation guard (0.35 rad)",
            Self::NonFinite => "ended: a sensor value or the controller output was not finite",
            Self::ModeChange => "ended by a mode command, a fault or a commit",
            Self::Refused => "start refused: the node is not running a controller",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(signal: ExcitationSignal) -> ExcitationSpec {
        ExcitationSpec {
            signal,
            amplitude: 0.5,
            seed: 7,
            periods: 100,
        }
    }

    #[test]
    fn validate_names_the_signal_that_is_wrong() {
        assert_eq!(spec(ExcitationSignal::Prbs { hold: 3 }).validate(), Ok(()));
        let bad = |s: ExcitationSpec| s.validate().map_err(ExcitationError::signal);
        assert_eq!(
            bad(spec(ExcitationSignal::Prbs { hold: 0 })),
            Err("BandLow")
        );
        let aprbs = ExcitationSignal::Aprbs {
            hold_min: 5,
            hold_max: 4,
        };
        assert_eq!(bad(spec(aprbs)), Err("BandHigh"));
        let multisine = ExcitationSignal::Multisine {
            lowest: 0,
            highest: 4,
        };
        assert_eq!(bad(spec(multisine)), Err("BandLow"));
        for amplitude in [0.0, 0.0004, -1.0, f32::NAN, f32::INFINITY, 32.8] {
            let s = ExcitationSpec {
                amplitude,
                ..spec(ExcitationSignal::Prbs { hold: 1 })
            };
            assert_eq!(bad(s), Err("Amplitude"), "{amplitude}");
        }
        let s = ExcitationSpec {
            seed: SEED_MAX + 1,
            ..spec(ExcitationSignal::Prbs { hold: 1 })
        };
        assert_eq!(bad(s), Err("Seed"));
    }

    #[test]
    fn a_wide_multisine_band_takes_every_s_th_harmonic() {
        let harmonics = |lowest, highest| {
            let mut out = heapless::Vec::<u32, 32>::new();
            for m in spec(ExcitationSignal::Multisine { lowest, highest }).harmonics() {
                out.push(m).unwrap();
            }
            out
        };
        assert_eq!(harmonics(3, 5).as_slice(), &[3, 4, 5]);
        // 16 harmonics fit; 17 take every second one.
        assert_eq!(harmonics(1, 16).len(), 16);
        let odd = harmonics(1, 17);
        assert_eq!(odd.as_slice(), &[1, 3, 5, 7, 9, 11, 13, 15, 17]);
        let wide = harmonics(2, 255);
        assert!(wide.len() <= MAX_SINES && wide.len() >= MAX_SINES - 1);
        assert!(wide.iter().all(|m| (2..=255).contains(m)));
        assert_eq!(
            spec(ExcitationSignal::Prbs { hold: 2 }).harmonics().count(),
            0
        );
    }

    #[test]
    fn as_sent_rounds_the_amplitude_to_the_frame_s_step_and_keeps_the_rest() {
        for (amplitude, steps) in [(0.0005f32, 1.0f32), (0.5, 1000.0), (0.12345, 247.0)] {
            let typed = ExcitationSpec {
                amplitude,
                ..spec(ExcitationSignal::Aprbs {
                    hold_min: 3,
                    hold_max: 9,
                })
            };
            let sent = typed.as_sent().unwrap();
            assert_eq!(sent.signal, typed.signal);
            assert_eq!((sent.seed, sent.periods), (typed.seed, typed.periods));
            assert!(
                (sent.amplitude - steps * AMPLITUDE_STEP).abs() < 1e-6,
                "{sent:?}"
            );
            // Sending it again changes nothing: one spec, one set of bits.
            assert_eq!(
                sent.as_sent().unwrap().amplitude.to_bits(),
                sent.amplitude.to_bits()
            );
        }
        let max = ExcitationSpec {
            amplitude: AMPLITUDE_MAX,
            ..spec(ExcitationSignal::Prbs { hold: 1 })
        };
        assert!(max.as_sent().unwrap().amplitude <= AMPLITUDE_MAX);
        let tiny = ExcitationSpec {
            amplitude: AMPLITUDE_MIN * 0.9,
            ..spec(ExcitationSignal::Prbs { hold: 1 })
        };
        assert_eq!(tiny.as_sent(), Err(ExcitationError::Amplitude));
    }

    #[test]
    fn codes_and_names_round_trip() {
        for kind in ExcitationKind::ALL {
            assert_eq!(ExcitationKind::from_code(kind as u64), Some(kind));
            assert_eq!(ExcitationKind::from_name(kind.name()), Some(kind));
            let signal = ExcitationSignal::from_band(kind, 2, 9);
            assert_eq!(signal.kind(), kind);
        }
        assert_eq!(ExcitationKind::from_code(0), None);
        for state in ExcitationState::ALL {
            assert_eq!(ExcitationState::from_code(state as u64), Some(state));
        }
    }
}
