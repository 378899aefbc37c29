//! The data the family's demos learn from: a seeded generator, 2-D distributions, the
//! Mackey–Glass series and a test signal for the online predictor.
//!
//! Everything is deterministic for a seed: [`Rng`] is ChaCha20, and its floats use plain
//! arithmetic on the top 53 bits of each word, so the numbers are the same on every machine.

use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha20Rng;

/// The demos' random generator.
#[derive(Clone, Debug)]
pub struct Rng(ChaCha20Rng);

impl Rng {
    /// A generator for `seed`, decorrelated per use by `stream`.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha20Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Self(rng)
    }

    /// Uniform on `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform on `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u = 1.0 - self.unit();
        let v = self.unit();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// Uniform index below `n` (`n > 0`).
    pub fn index(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n.saturating_sub(1))
    }

    /// A random permutation of `0..n` (Fisher–Yates).
    pub fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut order: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            order.swap(i, self.index(i + 1));
        }
        order
    }
}

/// A distribution in the plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Uniform on the unit square `[0, 1]²`.
    Square,
    /// Uniform on the annulus `inner ≤ ‖p − (0.5, 0.5)‖ ≤ outer`.
    Ring {
        /// Inner radius.
        inner: f64,
        /// Outer radius.
        outer: f64,
    },
    /// Half the mass on a ring around `(0.35, 0.5)` (radii 0.12 and 0.3), half on the square
    /// `[0.8, 1.1] × [0.35, 0.65]`: two components, one with a hole.
    RingAndSquare,
}

impl Shape {
    /// One point.
    pub fn sample(self, rng: &mut Rng) -> (f64, f64) {
        match self {
            Self::Square => (rng.unit(), rng.unit()),
            Self::Ring { inner, outer } => ring(rng, (0.5, 0.5), inner, outer),
            Self::RingAndSquare => {
                if rng.unit() < 0.5 {
                    ring(rng, RING_CENTRE, RING_INNER, RING_OUTER)
                } else {
                    (rng.uniform(0.8, 1.1), rng.uniform(0.35, 0.65))
                }
            }
        }
    }

    /// `n` points.
    pub fn samples(self, rng: &mut Rng, n: usize) -> Vec<(f64, f64)> {
        (0..n).map(|_| self.sample(rng)).collect()
    }

    /// Whether `p` lies in the support (within `slack` of it).
    pub fn contains(self, p: (f64, f64), slack: f64) -> bool {
        let in_ring = |c: (f64, f64), inner: f64, outer: f64| {
            let r = (p.0 - c.0).hypot(p.1 - c.1);
            r >= inner - slack && r <= outer + slack
        };
        match self {
            Self::Square => {
                (-slack..=1.0 + slack).contains(&p.0) && (-slack..=1.0 + slack).contains(&p.1)
            }
            Self::Ring { inner, outer } => in_ring((0.5, 0.5), inner, outer),
            Self::RingAndSquare => {
                in_ring(RING_CENTRE, RING_INNER, RING_OUTER)
                    || ((0.8 - slack..=1.1 + slack).contains(&p.0)
                        && (0.35 - slack..=0.65 + slack).contains(&p.1))
            }
        }
    }

    /// A short name for file names.
    pub fn slug(self) -> &'static str {
        match self {
            Self::Square => "square",
            Self::Ring { .. } => "ring",
            Self::RingAndSquare => "ring-and-square",
        }
    }

    /// A name for reports.
    pub fn name(self) -> String {
        match self {
            Self::Square => "uniform square".into(),
            Self::Ring { inner, outer } => format!("ring (radii {inner} to {outer})"),
            Self::RingAndSquare => "ring and square (two components, one with a hole)".into(),
        }
    }
}

/// The ring of [`Shape::RingAndSquare`].
pub const RING_CENTRE: (f64, f64) = (0.35, 0.5);
/// Its inner radius.
pub const RING_INNER: f64 = 0.12;
/// Its outer radius.
pub const RING_OUTER: f64 = 0.3;

/// Uniform on an annulus: the radius from the inverse of the area's distribution.
fn ring(rng: &mut Rng, centre: (f64, f64), inner: f64, outer: f64) -> (f64, f64) {
    let r = (inner * inner + rng.unit() * (outer * outer - inner * inner)).sqrt();
    let phi = std::f64::consts::TAU * rng.unit();
    (centre.0 + r * phi.cos(), centre.1 + r * phi.sin())
}

/// The Mackey–Glass delay equation `ẋ = β x(t−τ) / (1 + x(t−τ)ⁿ) − γ x(t)` with the usual
/// `β = 0.2, γ = 0.1, n = 10` (Mackey & Glass 1977), chaotic for `τ = 17`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MackeyGlass {
    /// The delay `τ`.
    pub tau: f64,
    /// Integration step (RK4; the delayed value is interpolated linearly in the history).
    pub step: f64,
    /// Time units discarded at the start (the transient from the constant history).
    pub transient: f64,
    /// Constant history for `t ≤ 0`.
    pub history: f64,
}

impl Default for MackeyGlass {
    fn default() -> Self {
        Self {
            tau: 17.0,
            step: 0.1,
            transient: 1000.0,
            history: 1.2,
        }
    }
}

impl MackeyGlass {
    fn rate(x: f64, delayed: f64) -> f64 {
        0.2 * delayed / (1.0 + delayed.powi(10)) - 0.1 * x
    }

    /// `len` samples, one per time unit, after the transient.
    pub fn series(&self, len: usize) -> Vec<f64> {
        let h = self.step;
        let per_unit = (1.0 / h).round() as usize;
        let lag = (self.tau / h).round() as usize;
        let total = (self.transient.round() as usize + len) * per_unit;
        // history[k] = x(k h - tau) for k < lag, then the solution.
        let mut x = vec![self.history; lag + 1];
        x.reserve(total);
        for k in 0..total {
            let now = lag + k;
            let current = x[now];
            let delayed = |offset: f64| {
                // x(t - tau + offset h), offset in {0, 0.5, 1}.
                let at = k as f64 + offset;
                let lo = at.floor() as usize;
                let frac = at - lo as f64;
                let a = x[lo];
                let b = *x.get(lo + 1).unwrap_or(&a);
                a + frac * (b - a)
            };
            let (d0, d1, d2) = (delayed(0.0), delayed(0.5), delayed(1.0));
            let k1 = Self::rate(current, d0);
            let k2 = Self::rate(current + 0.5 * h * k1, d1);
            let k3 = Self::rate(current + 0.5 * h * k2, d1);
            let k4 = Self::rate(current + h * k3, d2);
            x.push(current + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4));
        }
        let skip = lag + self.transient.round() as usize * per_unit;
        x.iter()
            .skip(skip)
            .step_by(per_unit)
            .take(len)
            .copied()
            .collect()
    }
}

/// The online predictor's test signal: two sinusoids and white noise, whose periods change
/// at `switch` (so a predictor that adapts has something to adapt to).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoTones {
    /// Periods in samples before the switch.
    pub before: (f64, f64),
    /// Periods in samples after it.
    pub after: (f64, f64),
    /// Sample at which the periods change.
    pub switch: usize,
    /// Standard deviation of the noise.
    pub noise: f64,
}

impl TwoTones {
    /// The clean signal at `t` (continuous phase across the switch).
    pub fn clean(&self, t: usize) -> f64 {
        let tone = |periods: (f64, f64), t: f64, phase: (f64, f64)| {
            (std::f64::consts::TAU * t / periods.0 + phase.0).sin()
                + 0.5 * (std::f64::consts::TAU * t / periods.1 + phase.1).sin()
        };
        if t < self.switch {
            tone(self.before, t as f64, (0.0, 1.0))
        } else {
            let s = self.switch as f64;
            let phase = (
                std::f64::consts::TAU * s / self.before.0,
                1.0 + std::f64::consts::TAU * s / self.before.1,
            );
            let phase = (
                phase.0 - std::f64::consts::TAU * s / self.after.0,
                phase.1 - std::f64::consts::TAU * s / self.after.1,
            );
            tone(self.after, t as f64, phase)
        }
    }

    /// `len` noisy samples.
    pub fn samples(&self, rng: &mut Rng, len: usize) -> Vec<f64> {
        (0..len)
            .map(|t| self.clean(t) + self.noise * rng.normal())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generator_is_reproducible_and_uniform() {
        let a: Vec<f64> = (0..5).map(|_| Rng::new(3, 0).unit()).collect();
        assert!(
            a.windows(2).all(|w| w[0] == w[1]),
            "same seed, same first value"
        );
        let mut rng = Rng::new(3, 1);
        let n = 100_000;
        let mean = (0..n).map(|_| rng.unit()).sum::<f64>() / n as f64;
        // Standard error of the mean of U(0,1) is 1/sqrt(12 n) ~ 9e-4.
        assert!((mean - 0.5).abs() < 5e-3, "{mean}");
        let normals: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let var = normals.iter().map(|v| v * v).sum::<f64>() / n as f64;
        assert!((var - 1.0).abs() < 0.02, "{var}");
        let mut p = rng.permutation(10);
        p.sort_unstable();
        assert_eq!(p, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn samples_lie_in_their_support() {
        let mut rng = Rng::new(1, 2);
        for shape in [
            Shape::Square,
            Shape::Ring {
                inner: 0.3,
                outer: 0.5,
            },
            Shape::RingAndSquare,
        ] {
            for p in shape.samples(&mut rng, 2000) {
                assert!(shape.contains(p, 1e-12), "{shape:?} {p:?}");
            }
        }
        assert!(!Shape::RingAndSquare.contains(RING_CENTRE, 0.0), "the hole");
    }

    #[test]
    fn mackey_glass_is_bounded_and_aperiodic() {
        let x = MackeyGlass::default().series(2000);
        assert_eq!(x.len(), 2000);
        // The tau = 17 attractor lies within about [0.2, 1.4] (Mackey & Glass 1977, Fig. 2).
        assert!(x.iter().all(|v| (0.2..1.45).contains(v)));
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64;
        assert!(var > 0.03, "oscillates: variance {var}");
        // Not periodic with a short period: no lag up to 100 repeats the series.
        for lag in 1..100 {
            let diff: f64 = x.iter().zip(&x[lag..]).map(|(a, b)| (a - b).abs()).sum();
            assert!(diff / (x.len() - lag) as f64 > 1e-3, "lag {lag}");
        }
    }
}
