//! NCTC nets for the transfer tests and the vcan scenarios, built from the plant model's
//! linearisation about upright rather than trained.
//!
//! The exact inverses of the linearised plant are linear maps; each net carries one in its
//! first hidden unit with a small input gain `ε` (so `tanh` stays in its linear range over
//! the envelope, error below 0.1 %) and output weight `1/ε`; the other hidden units have zero
//! weights. They are real `Mlp<5, 20, 1>` model files with the NCTC's input order
//! `[wanted acceleration, α, β, α̇, β̇]`, so they exercise the whole transfer and the NCTC
//! step, and hold the pendulum near upright like a computed-torque law on the linear model.
//! They are not the trained nets of the experiment.

use neurocan_shared::model::{Activation, Interval, ModelFile};
use neurocan_shared::plant::{Dynamics, FurutaPendulum};

/// Hidden units of the NCTC nets.
pub const HIDDEN: usize = 20;
/// Input gain of the hidden unit that carries the linear map.
const EPSILON: f64 = 1e-3;

/// The linearised accelerations about `x = 0, u = 0`: rows `[∂α̈/∂x, ∂α̈/∂u]` and
/// `[∂β̈/∂x, ∂β̈/∂u]` by central differences.
pub fn linearise<D: Dynamics<4>>(plant: &D) -> ([f64; 5], [f64; 5]) {
    let h = 1e-6;
    let mut alpha = [0.0; 5];
    let mut beta = [0.0; 5];
    for i in 0..5 {
        let (mut xp, mut xm) = ([0.0; 4], [0.0; 4]);
        let (mut up, mut um) = (0.0, 0.0);
        if i < 4 {
            xp[i] = h;
            xm[i] = -h;
        } else {
            up = h;
            um = -h;
        }
        let dp = plant.derivative(&xp, up);
        let dm = plant.derivative(&xm, um);
        alpha[i] = (dp[2] - dm[2]) / (2.0 * h);
        beta[i] = (dp[3] - dm[3]) / (2.0 * h);
    }
    (alpha, beta)
}

fn linear_net(
    name: &str,
    provenance: String,
    coefficients: [f64; 5],
    envelope: [f32; 5],
) -> ModelFile {
    let mut weights = vec![0.0f32; HIDDEN * 5 + HIDDEN + HIDDEN];
    for (i, c) in coefficients.iter().enumerate() {
        weights[i] = (EPSILON * c) as f32;
    }
    weights[HIDDEN * 5 + HIDDEN] = (1.0 / EPSILON) as f32;
    let mut file = ModelFile::mlp(name, 5, HIDDEN as u16, 1, Activation::Tanh, false, weights);
    file.provenance = provenance;
    file.envelope = envelope
        .iter()
        .map(|&limit| Interval {
            min: -limit,
            max: limit,
        })
        .collect();
    file
}

/// `(n_u, n_cr)` for `plant`: `n_u(α̈_w, x) = (α̈_w − a_α·x) / b_α` and
/// `n_cr(a, x) = (b_α / b_β)(a − a_β·x) + a_α·x`.
pub fn linear_inverse_nets(plant: &FurutaPendulum, plant_name: &str) -> (ModelFile, ModelFile) {
    let (a, b) = linearise(plant);
    let (ba, bb) = (a[4], b[4]);
    let n_u = [1.0 / ba, -a[0] / ba, -a[1] / ba, -a[2] / ba, -a[3] / ba];
    let k = ba / bb;
    let n_cr = [
        k,
        a[0] - k * b[0],
        a[1] - k * b[1],
        a[2] - k * b[2],
        a[3] - k * b[3],
    ];
    let envelope = [200.0, 16.0, 1.5, 40.0, 40.0];
    let provenance = |what: &str| {
        format!("{what} of the {plant_name} plant linearised about upright (not trained); neurocan can nets")
    };
    let (n_u_signals, n_cr_signals) =
        crate::control::stage::inverse_net_signals(plant.actuation().unit());
    (
        linear_net("n_u-linear", provenance("inverse dynamics"), n_u, envelope)
            .with_signals(&n_u_signals.0, &n_u_signals.1),
        linear_net(
            "n_cr-linear",
            provenance("computed reference"),
            n_cr,
            envelope,
        )
        .with_signals(&n_cr_signals.0, &n_cr_signals.1),
    )
}
