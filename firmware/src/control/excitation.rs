//! The identification excitation's generator: the samples `e_0, e_1, …` a node adds to its
//! controller's output while it balances (issue 22). The spec (kind, band, amplitude, seed,
//! duration) and its rules are `neurocan_shared::excitation`; the node's rules for when it
//! adds them are in `crate::node` (module doc, "Excitation").
//!
//! # The rule a caller relies on
//!
//! [`Generator::new`] accepts exactly the specs [`ExcitationSpec::validate`] accepts. For one
//! spec, [`Generator::next_sample`] gives the same sequence of `f32` bits on every target
//! (the host, QEMU, the Cortex-M4), so the host regenerates what a node added from the spec
//! it sent ([`ExcitationSpec::as_sent`]) and nothing else. Every sample is finite and
//! `|e_k| ≤ amplitude`. After `periods` samples (if not 0) the generator ends and gives
//! `None`. Nothing allocates, panics or loops without bound, whatever the spec.
//!
//! Why the bits agree: the random parts are integer arithmetic (a 15-bit LFSR, the
//! SplitMix32 hash), the multisine reads a quarter-wave sine table the compiler computes
//! (so its bits are in the image, not computed on the target) at integer phases, and the
//! few `f32` operations (a sum of up to 16 table values, one product, a clamp) are in a
//! fixed order with no fused multiply-add (see `crate::twin`).
//!
//! # The signals
//!
//! - **PRBS**: a maximum-length 15-bit Fibonacci LFSR (`x^15 + x^14 + 1`, period 32,767),
//!   started from a nonzero state SplitMix32 draws from the seed (so the seed picks a
//!   point of the one m-sequence and neighbouring seeds share no prefix); bit 1 is
//!   `+amplitude`, bit 0 `−amplitude`; each level held `hold` samples.
//! - **APRBS**: SplitMix32 from the seed draws each level `amplitude · (2u − 1)` with `u`
//!   uniform on the 2^24 grid of `[0, 1)`, and its hold uniform in `[hold_min, hold_max]`.
//! - **Multisine**: `Σ_i sin(2π (m_i k + p_i) / P)` over the harmonics `m_i` of
//!   [`ExcitationSpec::harmonics`], `P` = [`MULTISINE_PERIOD`], scaled so that its peak
//!   over one period is exactly the amplitude (the peak is found once, when the generator
//!   is built: `P · n` table reads). The phases `p_i` are integers modulo `P`: for seed 0
//!   Schroeder's `−P i (i − 1) / (2n)` (low crest factor), otherwise drawn by SplitMix32.
//!   Integer phases make the sequence exactly periodic in `P` with no power off the chosen
//!   harmonics (up to the table's rounding).

use neurocan_shared::excitation::{
    ExcitationError, ExcitationSignal, ExcitationSpec, MAX_SINES, MULTISINE_PERIOD,
};

/// Entries of the quarter-wave sine table: `sin(2π j / P)` for `j = 0..=P/4`.
const QUARTER: usize = MULTISINE_PERIOD as usize / 4 + 1;

/// `sin(2π j / P)` for `j = 0..=P/4`, rounded to `f32`: computed by the compiler (an `f64`
/// Taylor series to well below `f32`'s rounding), so every target reads the same bits.
static SINE: [f32; QUARTER] = sine_table();

const fn sine_table() -> [f32; QUARTER] {
    let mut table = [0.0f32; QUARTER];
    let mut j = 0;
    while j < QUARTER {
        let x = core::f64::consts::TAU * j as f64 / MULTISINE_PERIOD as f64;
        // sin x = Σ (−1)^n x^(2n+1) / (2n+1)!; for x ≤ π/2 the 20th term is below 1e-40.
        let mut term = x;
        let mut sum = 0.0f64;
        let mut n = 0;
        while n < 20 {
            sum += term;
            let k = (2 * n + 2) as f64;
            term = -term * x * x / (k * (k + 1.0));
            n += 1;
        }
        table[j] = sum as f32;
        j += 1;
    }
    table
}

/// SplitMix32 (the 32-bit variant of Steele, Lea and Flood's SplitMix): a counter through
/// an integer hash. Integer arithmetic only, so identical on every target.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct SplitMix32 {
    state: u32,
}

impl SplitMix32 {
    fn new(seed: u16) -> Self {
        Self {
            state: u32::from(seed) ^ 0x6A09_E667,
        }
    }

    fn next_u32(&mut self) -> u32 {
        self.state = self.state.wrapping_add(0x9E37_79B9);
        let mut z = self.state;
        z = (z ^ (z >> 16)).wrapping_mul(0x85EB_CA6B);
        z = (z ^ (z >> 13)).wrapping_mul(0xC2B2_AE35);
        z ^ (z >> 16)
    }

    /// Uniform in `[low, high]` (`low ≤ high`); the modulo bias (below 2^-24 for a u8 range)
    /// does not matter for an excitation.
    fn in_range(&mut self, low: u8, high: u8) -> u32 {
        let width = u32::from(high.saturating_sub(low)) + 1;
        u32::from(low) + self.next_u32() % width
    }

    /// `2u − 1` with `u` uniform on the 2^24 grid of `[0, 1)`: in `[−1, 1)`, exact in `f32`.
    fn symmetric_unit(&mut self) -> f32 {
        let u = (self.next_u32() >> 8) as f32 * (1.0 / 8_388_608.0);
        u - 1.0
    }
}

/// The state of one signal kind.
#[derive(Clone, Debug, PartialEq)]
enum Source {
    Prbs {
        lfsr: u16,
        hold: u8,
    },
    Aprbs {
        rng: SplitMix32,
        hold_min: u8,
        hold_max: u8,
    },
    Multisine {
        harmonics: [u16; MAX_SINES],
        phases: [u16; MAX_SINES],
        sines: u8,
        /// `amplitude / peak`.
        scale: f32,
    },
}

/// `sin(2π i / P)` for any integer `i`, from the quarter-wave table.
fn sine(i: u32) -> f32 {
    let table = &SINE;
    let quarter = (MULTISINE_PERIOD / 4) as usize;
    let i = (i % MULTISINE_PERIOD) as usize;
    let (q, r) = (i / quarter, i % quarter);
    let value = |j: usize| table.get(j).copied().unwrap_or(0.0);
    match q {
        0 => value(r),
        1 => value(quarter - r),
        2 => -value(r),
        _ => -value(quarter - r),
    }
}

/// The unscaled multisine at sample `k`: the sines summed in harmonic order.
fn multisine_sum(
    harmonics: &[u16; MAX_SINES],
    phases: &[u16; MAX_SINES],
    sines: u8,
    k: u32,
) -> f32 {
    let k = k % MULTISINE_PERIOD;
    let mut sum = 0.0f32;
    for (m, p) in harmonics.iter().zip(phases).take(usize::from(sines)) {
        let index = (u32::from(*m) * k + u32::from(*p)) % MULTISINE_PERIOD;
        sum += sine(index);
    }
    sum
}

/// An excitation being generated: see the module doc.
#[derive(Clone, Debug, PartialEq)]
pub struct Generator {
    spec: ExcitationSpec,
    source: Source,
    /// Samples given so far (the index of the next one).
    k: u32,
    /// Samples left in the current hold (PRBS, APRBS).
    left: u32,
    /// The level being held (PRBS, APRBS).
    level: f32,
}

impl Generator {
    /// The generator of `spec`, at sample 0; refused with the error of
    /// [`ExcitationSpec::validate`].
    pub fn new(spec: &ExcitationSpec) -> Result<Self, ExcitationError> {
        spec.validate()?;
        let source = match spec.signal {
            ExcitationSignal::Prbs { hold } => Source::Prbs {
                lfsr: (SplitMix32::new(spec.seed).next_u32() % 0x7FFF + 1) as u16,
                hold,
            },
            ExcitationSignal::Aprbs { hold_min, hold_max } => Source::Aprbs {
                rng: SplitMix32::new(spec.seed),
                hold_min,
                hold_max,
            },
            ExcitationSignal::Multisine { .. } => Self::multisine(spec),
        };
        Ok(Self {
            spec: *spec,
            source,
            k: 0,
            left: 0,
            level: 0.0,
        })
    }

    fn multisine(spec: &ExcitationSpec) -> Source {
        let mut harmonics = [0u16; MAX_SINES];
        let mut sines = 0u8;
        for (slot, m) in harmonics.iter_mut().zip(spec.harmonics()) {
            *slot = m.min(u32::from(u16::MAX)) as u16;
            sines += 1;
        }
        let n = u32::from(sines.max(1));
        let mut phases = [0u16; MAX_SINES];
        let mut rng = SplitMix32::new(spec.seed);
        for (i, phase) in phases.iter_mut().enumerate() {
            let p = if spec.seed == 0 {
                // Schroeder: φ_i = −π i (i − 1) / n, i from 1, in P-ths of a turn.
                let i = i as u32 + 1;
                let turns = (MULTISINE_PERIOD / 2) * i * (i - 1) / n;
                (MULTISINE_PERIOD - turns % MULTISINE_PERIOD) % MULTISINE_PERIOD
            } else {
                rng.next_u32() % MULTISINE_PERIOD
            };
            *phase = p as u16;
        }
        let mut peak = 0.0f32;
        for k in 0..MULTISINE_PERIOD {
            let v = libm::fabsf(multisine_sum(&harmonics, &phases, sines, k));
            if v > peak {
                peak = v;
            }
        }
        // The peak of a sum of sines over a full period is at least 1 (its mean square is
        // n/2), so the division is safe; the guard keeps it so for any table.
        let scale = if peak >= 0.5 {
            spec.amplitude / peak
        } else {
            0.0
        };
        Source::Multisine {
            harmonics,
            phases,
            sines,
            scale,
        }
    }

    /// The spec it generates.
    pub fn spec(&self) -> &ExcitationSpec {
        &self.spec
    }

    /// Samples given so far: the index of the next one.
    pub fn samples(&self) -> u32 {
        self.k
    }

    /// Whether it has given all of its `periods` samples (never, for `periods` 0).
    pub fn finished(&self) -> bool {
        self.spec.periods != 0 && self.k >= u32::from(self.spec.periods)
    }

    /// The next sample `e_k`, or `None` once [`Self::finished`]. A generator of
    /// `periods` 0 runs until `k` reaches `u32::MAX` (497 days at 100 Hz) and then ends.
    pub fn next_sample(&mut self) -> Option<f32> {
        if self.finished() || self.k == u32::MAX {
            return None;
        }
        let amplitude = self.spec.amplitude;
        let value = match &mut self.source {
            Source::Prbs { lfsr, hold } => {
                if self.left == 0 {
                    let bit = ((*lfsr >> 14) ^ (*lfsr >> 13)) & 1;
                    *lfsr = ((*lfsr << 1) | bit) & 0x7FFF;
                    self.level = if bit == 1 { amplitude } else { -amplitude };
                    self.left = u32::from(*hold);
                }
                self.level
            }
            Source::Aprbs {
                rng,
                hold_min,
                hold_max,
            } => {
                if self.left == 0 {
                    self.level = amplitude * rng.symmetric_unit();
                    self.left = rng.in_range(*hold_min, *hold_max);
                }
                self.level
            }
            Source::Multisine {
                harmonics,
                phases,
                sines,
                scale,
            } => multisine_sum(harmonics, phases, *sines, self.k) * *scale,
        };
        self.left = self.left.saturating_sub(1);
        self.k += 1;
        // Rounding of `sum · (A / peak)` can pass A by an ulp: the clamp keeps the bound.
        Some(value.clamp(-amplitude, amplitude))
    }
}

impl Iterator for Generator {
    type Item = f32;

    fn next(&mut self) -> Option<f32> {
        self.next_sample()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(signal: ExcitationSignal, seed: u16, periods: u16) -> ExcitationSpec {
        ExcitationSpec {
            signal,
            amplitude: 0.75,
            seed,
            periods,
        }
    }

    const PRBS: ExcitationSignal = ExcitationSignal::Prbs { hold: 3 };
    const APRBS: ExcitationSignal = ExcitationSignal::Aprbs {
        hold_min: 2,
        hold_max: 7,
    };
    const MULTISINE: ExcitationSignal = ExcitationSignal::Multisine {
        lowest: 3,
        highest: 40,
    };

    fn bits(g: Generator) -> heapless::Vec<u32, 4096> {
        let mut out = heapless::Vec::new();
        for e in g {
            if out.push(e.to_bits()).is_err() {
                break;
            }
        }
        out
    }

    #[test]
    fn one_spec_gives_one_sequence_and_seeds_differ() {
        for signal in [PRBS, APRBS, MULTISINE] {
            for seed in [0, 1, 77, 4095] {
                let s = spec(signal, seed, 3000);
                let a = bits(Generator::new(&s).unwrap());
                let b = bits(Generator::new(&s).unwrap());
                assert_eq!(a.len(), 3000, "{signal:?}: periods samples, then None");
                assert_eq!(a, b, "{signal:?} seed {seed}");
                let other = bits(Generator::new(&spec(signal, seed ^ 1, 3000)).unwrap());
                // Neighbouring seeds differ from the start, not only somewhere: over the
                // first 200 samples, in at least a quarter of them (independent levels
                // would differ in about half).
                let differ = a
                    .iter()
                    .zip(&other)
                    .take(200)
                    .filter(|(x, y)| x != y)
                    .count();
                assert!(
                    differ >= 50,
                    "{signal:?}: seeds {seed}, {}: {differ}",
                    seed ^ 1
                );
            }
        }
    }

    #[test]
    fn the_sine_table_is_sin_rounded_to_f32() {
        for (j, v) in SINE.iter().enumerate() {
            let exact = libm::sin(core::f64::consts::TAU * j as f64 / 1024.0);
            // Within half an f32 ulp of the f64 value (plus the f64 rounding).
            let ulp = f64::from(f32::EPSILON) * exact.abs().max(f64::MIN_POSITIVE);
            assert!(
                (f64::from(*v) - exact).abs() <= 0.5 * ulp + 1e-15,
                "{j}: {v} vs {exact}"
            );
        }
        assert_eq!(SINE[0], 0.0);
        assert_eq!(SINE[QUARTER - 1], 1.0);
        for i in 0..1024u32 {
            let exact = libm::sin(core::f64::consts::TAU * f64::from(i) / 1024.0);
            assert!((f64::from(sine(i)) - exact).abs() < 1e-7, "{i}");
            assert_eq!(sine(i + 1024).to_bits(), sine(i).to_bits());
        }
    }

    #[test]
    fn every_sample_is_within_the_amplitude_and_the_multisine_reaches_it() {
        for signal in [PRBS, APRBS, MULTISINE] {
            for seed in [0, 9, 1234] {
                for amplitude in [0.0005f32, 0.3, 12.0, 32.7675] {
                    let s = ExcitationSpec {
                        amplitude,
                        ..spec(signal, seed, 2048)
                    };
                    let mut peak = 0.0f32;
                    for e in Generator::new(&s).unwrap() {
                        assert!(e.is_finite() && e.abs() <= amplitude, "{s:?}: {e}");
                        peak = peak.max(e.abs());
                    }
                    if matches!(signal, ExcitationSignal::Multisine { .. }) {
                        // Scaled to its peak over a period: reaches the amplitude within
                        // rounding.
                        assert!(peak >= amplitude * (1.0 - 1e-6), "{s:?}: peak {peak}");
                    }
                }
            }
        }
    }

    #[test]
    fn prbs_levels_are_plus_minus_the_amplitude_held_hold_samples() {
        for hold in [1u8, 3, 10] {
            let s = spec(ExcitationSignal::Prbs { hold }, 42, 0);
            let mut g = Generator::new(&s).unwrap();
            let period = 32_767 * u32::from(hold);
            let (mut positive, mut changes, mut previous) = (0u32, 0u32, 0.0f32);
            for k in 0..period {
                let e = g.next_sample().unwrap();
                assert!(e == 0.75 || e == -0.75, "{e}");
                if e > 0.0 {
                    positive += 1;
                }
                if k > 0 && e != previous {
                    changes += 1;
                    // A level can only change at a hold boundary.
                    assert_eq!(k % u32::from(hold), 0, "hold {hold}: change at {k}");
                }
                previous = e;
            }
            // A maximum-length sequence has 2^14 ones and 2^14 − 1 zeros per period.
            assert_eq!(positive, 16_384 * u32::from(hold), "hold {hold}");
            // And runs: 2^14 of them, so about as many level changes.
            assert!((16_000..=16_384).contains(&changes), "{changes}");
            // Then it repeats.
            let mut again = Generator::new(&s).unwrap();
            for _ in 0..100 {
                assert_eq!(g.next_sample(), again.next_sample());
            }
        }
    }

    #[test]
    fn aprbs_levels_fill_the_range_and_hold_within_the_band() {
        for seed in [3, 8, 1000, 4095] {
            let s = spec(APRBS, seed, 0);
            let mut g = Generator::new(&s).unwrap();
            let (mut run, mut previous) = (0u32, f32::NAN);
            let (mut low, mut high, mut runs) = (f32::MAX, f32::MIN, 0u32);
            let mut sum = 0.0f64;
            for _ in 0..50_000 {
                let e = g.next_sample().unwrap();
                assert!((-0.75..0.75).contains(&e), "{e}");
                if e == previous {
                    run += 1;
                } else {
                    if run > 0 {
                        assert!((2..=7).contains(&run), "run of {run}");
                    }
                    run = 1;
                    runs += 1;
                    sum += f64::from(e);
                    low = low.min(e);
                    high = high.max(e);
                }
                previous = e;
            }
            // About 50,000 / 4.5 levels, spread over the range with a mean near zero
            // (σ of the mean of ~11,000 uniform levels: 0.75 / √3 / √11000 ≈ 0.004).
            assert!((10_000..=12_500).contains(&runs), "{runs} levels");
            assert!(low < -0.74 && high > 0.74, "{low}..{high}");
            assert!(
                (sum / f64::from(runs)).abs() < 0.02,
                "mean {}",
                sum / f64::from(runs)
            );
        }
    }

    /// Power of harmonic `m` of one period of `x` (a DFT bin, in f64).
    fn power(x: &[f32], m: usize) -> f64 {
        let n = x.len() as f64;
        let (mut re, mut im) = (0.0f64, 0.0f64);
        for (k, v) in x.iter().enumerate() {
            let w = core::f64::consts::TAU * (m * k) as f64 / n;
            re += f64::from(*v) * libm::cos(w);
            im += f64::from(*v) * libm::sin(w);
        }
        (re * re + im * im) / (n * n)
    }

    #[test]
    fn the_multisine_has_its_power_in_its_band_only() {
        for (lowest, highest, seed) in [(3u8, 40u8, 0u16), (1, 16, 7), (10, 255, 99)] {
            let s = spec(ExcitationSignal::Multisine { lowest, highest }, seed, 0);
            let chosen: heapless::Vec<u32, MAX_SINES> = s.harmonics().collect();
            let mut g = Generator::new(&s).unwrap();
            let period: heapless::Vec<f32, 1024> = (0..MULTISINE_PERIOD)
                .map(|_| g.next_sample().unwrap())
                .collect();
            // Exactly periodic.
            for v in &period {
                assert_eq!(g.next_sample().unwrap().to_bits(), v.to_bits());
            }
            let total: f64 = (0..512).map(|m| power(&period, m)).sum();
            let mut inside = 0.0;
            for m in 0..512usize {
                let p = power(&period, m);
                if chosen.contains(&(m as u32)) {
                    // Each chosen sine carries its share (equal amplitudes).
                    let share = p / total;
                    let n = chosen.len() as f64;
                    assert!((share - 1.0 / n).abs() < 0.01 / n, "harmonic {m}: {share}");
                    inside += p;
                } else {
                    assert!(p / total < 1e-9, "harmonic {m} outside the band: {p}");
                }
            }
            assert!(inside / total > 1.0 - 1e-8);
        }
    }

    #[test]
    fn schroeder_phases_keep_the_crest_factor_low() {
        // 16 sines with equal phases peak at √(2·16) = 5.7 times their RMS; Schroeder's
        // phases stay below 2 (about 1.5 to 1.8 for a flat band).
        let s = spec(
            ExcitationSignal::Multisine {
                lowest: 1,
                highest: 16,
            },
            0,
            0,
        );
        let g = Generator::new(&s).unwrap();
        let samples: heapless::Vec<f32, 1024> = g.take(1024).collect();
        let rms = libm::sqrt(samples.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / 1024.0);
        let crest = 0.75 / rms;
        assert!(crest < 2.0, "crest factor {crest}");
    }

    #[test]
    fn invalid_specs_are_refused_and_nothing_panics() {
        let bad = ExcitationSpec {
            amplitude: f32::NAN,
            ..spec(PRBS, 0, 0)
        };
        assert_eq!(Generator::new(&bad), Err(ExcitationError::Amplitude));
        let bad = spec(
            ExcitationSignal::Aprbs {
                hold_min: 0,
                hold_max: 0,
            },
            0,
            0,
        );
        assert_eq!(Generator::new(&bad), Err(ExcitationError::BandLow));
        // Every corner of the band bytes builds and generates.
        for kind in neurocan_shared::excitation::ExcitationKind::ALL {
            for (low, high) in [(1u8, 1u8), (1, 255), (255, 255), (17, 200)] {
                let signal = ExcitationSignal::from_band(kind, low, high);
                let s = spec(signal, 4095, 5);
                if let Ok(g) = Generator::new(&s) {
                    assert_eq!(g.count(), 5);
                }
            }
        }
    }
}
