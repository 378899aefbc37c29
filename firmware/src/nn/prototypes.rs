//! What the prototype-based nets (competitive layer, SOM, growing neural gas) share: squared
//! Euclidean distances, the search for the nearest prototypes, and the decaying schedules.
//!
//! The rule callers rely on: a search never panics; ties go to the lower index; there is no
//! winner (`None`) when the nearest distance is not finite, so an input that is not finite
//! (NaN, or infinite, whose distances are all infinite) never moves a prototype.

use nalgebra::SVector;
use neurocan_shared::model::kinds::Decay;

/// `‖a − b‖²`, summed in index order.
#[inline]
pub fn squared_distance<const I: usize>(a: &SVector<f32, I>, b: &SVector<f32, I>) -> f32 {
    a.iter().zip(b.iter()).fold(0.0, |acc, (p, q)| {
        let d = p - q;
        acc + d * d
    })
}

/// A prototype's index and its squared distance to the input.
pub type Nearest = (usize, f32);

/// The nearest and the second-nearest of `prototypes` to `x`: `(index, ‖x − w‖²)` each.
/// The second is `None` with fewer than two prototypes.
pub fn two_nearest<'a, const I: usize>(
    prototypes: impl Iterator<Item = &'a SVector<f32, I>>,
    x: &SVector<f32, I>,
) -> Option<(Nearest, Option<Nearest>)> {
    let mut first: Option<Nearest> = None;
    let mut second: Option<Nearest> = None;
    for (index, w) in prototypes.enumerate() {
        let d = squared_distance(x, w);
        if first.is_none_or(|(_, best)| d < best) {
            second = first;
            first = Some((index, d));
        } else if second.is_none_or(|(_, next)| d < next) {
            second = Some((index, d));
        }
    }
    // A NaN distance sets `first` only as the very first candidate and is never replaced
    // by a comparison; an infinite one is the nearest only if all are. No winner then.
    match first {
        Some((_, d)) if !d.is_finite() => None,
        Some(best) => Some((best, second.filter(|(_, d)| d.is_finite()))),
        None => None,
    }
}

/// A learning-rate or radius schedule in `f32`: `initial · (final/initial)^(t/steps)` for
/// `t < steps`, then `final`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    initial: f32,
    ratio: f32,
    final_value: f32,
    steps: u32,
}

impl Schedule {
    /// The schedule of a decoded file's parameters (`steps ≥ 1`, both values positive).
    pub fn new(decay: Decay, steps: u32) -> Self {
        Self {
            initial: decay.initial,
            ratio: decay.final_value / decay.initial,
            final_value: decay.final_value,
            steps: steps.max(1),
        }
    }

    /// The value at step `t`.
    #[inline]
    pub fn at(&self, t: u32) -> f32 {
        if t >= self.steps {
            return self.final_value;
        }
        self.initial * libm::powf(self.ratio, t as f32 / self.steps as f32)
    }
}
