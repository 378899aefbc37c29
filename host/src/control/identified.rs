//! The identified net as the data source of the controller design.
//!
//! The identifier is `[α̈, β̈] = n(u, α, β, α̇, β̇)` (see [`crate::identify`]). Its training
//! record may have the arm turned several times, so its arm-angle input range need not
//! contain the angles the controller sees; the dynamics do not depend on `α` at all, so
//! [`IdentifiedModel`] moves the arm angle by whole turns into the identifier's range (or to
//! its centre when the range is less than a turn). Every other input is passed as it is.

use super::design::AccelerationModel;
use super::inverse::SampleBox;
use crate::reference::ReferenceMlp;

/// The identifier seen as an acceleration model of `[α, β, α̇, β̇]` and `u`.
#[derive(Clone, Copy, Debug)]
pub struct IdentifiedModel<'a> {
    net: &'a ReferenceMlp,
}

impl<'a> IdentifiedModel<'a> {
    /// Wrap a 5-input, 2-output identifier (inputs `[u, α, β, α̇, β̇]`).
    pub fn new(net: &'a ReferenceMlp) -> Option<Self> {
        (net.inputs() == 5 && net.outputs() == 2 && net.envelope.len() == 5).then_some(Self { net })
    }

    /// The identifier's training envelope as `[u, α, β, α̇, β̇]` ranges, with the arm angle
    /// unbounded (see the module doc).
    pub fn envelope(&self) -> SampleBox {
        let e = &self.net.envelope;
        [e[0], (f64::NEG_INFINITY, f64::INFINITY), e[2], e[3], e[4]]
    }

    fn arm_angle(&self, alpha: f64) -> f64 {
        let (lo, hi) = self.net.envelope[1];
        let turn = std::f64::consts::TAU;
        if hi - lo >= turn {
            lo + (alpha - lo).rem_euclid(turn)
        } else {
            0.5 * (lo + hi)
        }
    }
}

impl AccelerationModel for IdentifiedModel<'_> {
    fn accelerations(&self, x: &[f64; 4], u: f64) -> [f64; 2] {
        let y = self
            .net
            .predict(&[u, self.arm_angle(x[0]), x[1], x[2], x[3]]);
        [y[0], y[1]]
    }
}

/// An acceleration model as four-state dynamics `ẋ = [α̇, β̇, α̈, β̈]`, so that the
/// closed loop the experiments run (`super::sim::run_closed_loop`) can run on the identified
/// model instead of a plant's equations: the controller design tunes its gains this way.
///
/// Outside its training envelope a net extrapolates; the closed loops the tuning runs start
/// inside the control region and a run that leaves it scores as a fall. A non-finite
/// acceleration is passed on as it is (the loop reports the state as not finite).
#[derive(Clone, Copy, Debug)]
pub struct IdentifiedDynamics<'a, M: ?Sized> {
    /// The model.
    pub model: &'a M,
}

impl<M: AccelerationModel + ?Sized> neurocan_shared::plant::Dynamics<4>
    for IdentifiedDynamics<'_, M>
{
    fn derivative(&self, x: &[f64; 4], u: f64) -> [f64; 4] {
        let [alpha_acc, beta_acc] = self.model.accelerations(x, u);
        [x[2], x[3], alpha_acc, beta_acc]
    }
}

/// RMS error of `model` against `truth` in `[α̈, β̈]` and the RMS of `truth` itself, over
/// `count` seeded random points of `sample_box` (`[u, α, β, α̇, β̇]`; an unbounded range is
/// drawn from `[−π, π]`): how good a data source `model` is in that region.
pub fn region_error(
    model: &impl AccelerationModel,
    truth: &impl AccelerationModel,
    sample_box: &SampleBox,
    count: usize,
    seed: u64,
) -> ([f64; 2], [f64; 2]) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut err = [0.0; 2];
    let mut size = [0.0; 2];
    for _ in 0..count {
        let v: [f64; 5] = core::array::from_fn(|i| {
            let (lo, hi) = sample_box[i];
            let (lo, hi) = if lo.is_finite() && hi.is_finite() && lo < hi {
                (lo, hi)
            } else {
                (-std::f64::consts::PI, std::f64::consts::PI)
            };
            rng.random_range(lo..hi)
        });
        let x = [v[1], v[2], v[3], v[4]];
        let (m, t) = (model.accelerations(&x, v[0]), truth.accelerations(&x, v[0]));
        for o in 0..2 {
            err[o] += (m[o] - t[o]).powi(2);
            size[o] += t[o].powi(2);
        }
    }
    let n = count.max(1) as f64;
    (err.map(|e| (e / n).sqrt()), size.map(|s| (s / n).sqrt()))
}

#[cfg(test)]
mod tests {
    use neurocan_shared::model::Activation;

    use super::*;

    #[test]
    fn arm_angle_moves_by_whole_turns_into_the_range() {
        let mut net = ReferenceMlp::zeros(5, 3, 2, Activation::Tanh, false);
        net.envelope = vec![
            (-1.0, 1.0),
            (0.0, 15.0),
            (-1.0, 1.0),
            (-1.0, 1.0),
            (-1.0, 1.0),
        ];
        let m = IdentifiedModel::new(&net).unwrap();
        assert!((m.arm_angle(-0.5) - (std::f64::consts::TAU - 0.5)).abs() < 1e-12);
        assert!((m.arm_angle(3.0) - 3.0).abs() < 1e-12);
        net.envelope[1] = (1.0, 2.0);
        let m = IdentifiedModel::new(&net).unwrap();
        assert_eq!(m.arm_angle(100.0), 1.5);
        assert_eq!(m.envelope()[1].0, f64::NEG_INFINITY);
    }
}
