//! Rosenblatt's perceptron: training in f64, the model file, and the demo on a linearly
//! separable set and on XOR.
//!
//! The training is the lecture's algorithm: present the samples in a (seeded, per-epoch)
//! random order, update `w += η (c − o) x̃` on every mistake (`x̃ = (1, x)`), stop after the
//! first epoch without one. Novikoff's theorem (1962) bounds the updates on a set that a unit
//! vector `w*` separates with margin `γ` (`c · w*·x̃ ≥ γ` for every sample) by `(R/γ)²`,
//! `R = max ‖x̃‖`, for a start from zero and any `η`; on a set that is not separable the rule
//! never stops (the lecture: "it will never get to the state with all the input vectors
//! classified correctly"), which [`train`] reports as [`Outcome::NotConverged`].

use nalgebra::SVector;
use neurocan_firmware::nn::Perceptron;
use neurocan_shared::model::kinds::PerceptronParams;
use neurocan_shared::model::{Activation, ModelFile, NetworkKind};

use super::data::Rng;
use super::{failed, identity_file, layer, png, save_model};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self, Layer as MapLayer, MapPanel};
use crate::report::{num, Section};

/// A labelled 2-D sample: `(x, c)` with `c = ±1`.
pub type Labelled = ((f64, f64), f64);

/// The perceptron's f64 weights `(b, w1, w2)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights(pub [f64; 3]);

impl Weights {
    /// `sign(b + w·x)`, `+1` at zero.
    pub fn classify(&self, x: (f64, f64)) -> f64 {
        let [b, w1, w2] = self.0;
        if b + w1 * x.0 + w2 * x.1 >= 0.0 {
            1.0
        } else {
            -1.0
        }
    }
}

/// How a training run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// An epoch without mistakes, after this many epochs.
    Converged {
        /// Epochs, the error-free one included.
        epochs: usize,
    },
    /// Every epoch up to the limit had mistakes.
    NotConverged {
        /// Mistakes in the last epoch.
        last_epoch_mistakes: usize,
    },
}

/// The result of [`train`].
#[derive(Clone, Debug, PartialEq)]
pub struct Training {
    /// Final weights.
    pub weights: Weights,
    /// How it ended.
    pub outcome: Outcome,
    /// Updates (mistakes) over all epochs.
    pub updates: usize,
    /// Mistakes per epoch.
    pub mistakes: Vec<usize>,
}

/// Rosenblatt's rule from zero weights, at most `max_epochs` epochs.
pub fn train(samples: &[Labelled], eta: f64, max_epochs: usize, rng: &mut Rng) -> Training {
    let mut w = Weights([0.0; 3]);
    let mut mistakes = Vec::new();
    let mut updates = 0;
    for epoch in 1..=max_epochs {
        let mut wrong = 0;
        for i in rng.permutation(samples.len()) {
            let (x, c) = samples[i];
            let o = w.classify(x);
            if o != c {
                let step = eta * (c - o);
                w.0[0] += step;
                w.0[1] += step * x.0;
                w.0[2] += step * x.1;
                wrong += 1;
            }
        }
        updates += wrong;
        mistakes.push(wrong);
        if wrong == 0 {
            return Training {
                weights: w,
                outcome: Outcome::Converged { epochs: epoch },
                updates,
                mistakes,
            };
        }
    }
    Training {
        weights: w,
        outcome: Outcome::NotConverged {
            last_epoch_mistakes: mistakes.last().copied().unwrap_or(0),
        },
        updates,
        mistakes,
    }
}

/// A separable set: points uniform in `[−1, 1]²` kept when `|w*·x̃| ≥ margin` for the unit
/// vector `w*` (in `(b, w1, w2)`), labelled by its side.
pub fn separable(rng: &mut Rng, n: usize, margin: f64) -> (Vec<Labelled>, [f64; 3]) {
    let raw = [0.2, 1.0, -0.7];
    let norm = raw.iter().map(|v| v * v).sum::<f64>().sqrt();
    let w_star = raw.map(|v| v / norm);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let x = (rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
        let a = w_star[0] + w_star[1] * x.0 + w_star[2] * x.1;
        if a.abs() >= margin {
            out.push((x, a.signum()));
        }
    }
    (out, w_star)
}

/// XOR on `±1` corners: not linearly separable.
pub fn xor() -> Vec<Labelled> {
    vec![
        ((-1.0, -1.0), -1.0),
        ((-1.0, 1.0), 1.0),
        ((1.0, -1.0), 1.0),
        ((1.0, 1.0), -1.0),
    ]
}

/// Novikoff's bound `(R/γ)²` for `samples` separated by unit `w_star` with margin `γ`.
pub fn novikoff_bound(samples: &[Labelled], w_star: [f64; 3]) -> (f64, f64, f64) {
    let r = samples
        .iter()
        .map(|((x, y), _)| (1.0 + x * x + y * y).sqrt())
        .fold(0.0, f64::max);
    let gamma = samples
        .iter()
        .map(|((x, y), c)| c * (w_star[0] + w_star[1] * x + w_star[2] * y))
        .fold(f64::INFINITY, f64::min);
    (r, gamma, (r / gamma).powi(2))
}

/// The model file for `weights` (identity maps; rounded to f32 here, once).
pub fn to_model_file(weights: &Weights, eta: f64, name: &str, provenance: &str) -> ModelFile {
    let [b, w1, w2] = weights.0;
    identity_file(
        NetworkKind::Perceptron,
        name,
        provenance,
        vec![layer(2, 1, Activation::Sign, true)],
        (-1.0, 1.0),
        &PerceptronParams {
            learning_rate: eta as f32,
        }
        .to_params(),
        vec![w1 as f32, w2 as f32, b as f32],
    )
}

/// The device's learning run: the firmware perceptron from a zero model file, through the
/// samples in the given epoch orders, until an epoch without mistakes.
pub fn learn_on_device(
    model: &Perceptron<2, 1>,
    samples: &[Labelled],
    max_epochs: usize,
    rng: &mut Rng,
) -> (Perceptron<2, 1>, Outcome, usize) {
    let mut p = model.clone();
    let mut updates = 0;
    let mut last = 0;
    for epoch in 1..=max_epochs {
        let mut wrong = 0;
        for i in rng.permutation(samples.len()) {
            let ((x, y), c) = samples[i];
            let o = p.learn(
                &SVector::from([x as f32, y as f32]),
                &SVector::from([c as f32]),
            );
            if f64::from(o.x) != c {
                wrong += 1;
            }
        }
        updates += wrong;
        last = wrong;
        if wrong == 0 {
            return (p, Outcome::Converged { epochs: epoch }, updates);
        }
    }
    (
        p,
        Outcome::NotConverged {
            last_epoch_mistakes: last,
        },
        updates,
    )
}

/// The demo's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Samples in the separable set.
    pub samples: usize,
    /// Its margin `γ`.
    pub margin: f64,
    /// Learning rate.
    pub eta: f64,
    /// Epoch limit.
    pub max_epochs: usize,
}

impl Config {
    /// Quick or full.
    pub fn new(quick: bool) -> Self {
        Self {
            samples: if quick { 200 } else { 1000 },
            margin: 0.1,
            eta: 0.1,
            max_epochs: 100,
        }
    }
}

/// Everything the demo measures.
#[derive(Clone, Debug, PartialEq)]
pub struct Results {
    /// The separable set and its separator `w*`.
    pub separable: (Vec<Labelled>, [f64; 3]),
    /// `(R, γ, (R/γ)²)`.
    pub novikoff: (f64, f64, f64),
    /// f64 training on the separable set.
    pub host: Training,
    /// f64 training on XOR.
    pub xor: Training,
    /// The device learning the separable set: outcome and updates.
    pub device: (Outcome, usize),
    /// Samples the device's final weights misclassify.
    pub device_errors: usize,
}

/// Run the experiment (no files).
pub fn run(config: &Config, seed: u64) -> Result<Results, DemoError> {
    let mut rng = Rng::new(seed, 10);
    let separable = separable(&mut rng, config.samples, config.margin);
    let novikoff = novikoff_bound(&separable.0, separable.1);
    let host = train(&separable.0, config.eta, config.max_epochs, &mut rng);
    let xor = train(&xor(), config.eta, config.max_epochs, &mut rng);
    let zero = to_model_file(&Weights([0.0; 3]), config.eta, "perceptron-zero", "");
    let bytes = zero.to_bytes().map_err(|e| failed("zero model", e))?;
    let view = neurocan_shared::model::decode(&bytes).map_err(|e| failed("zero model", e))?;
    let start = Perceptron::<2, 1>::from_model(&view).map_err(|e| failed("zero model", e))?;
    let (learnt, outcome, updates) =
        learn_on_device(&start, &separable.0, config.max_epochs, &mut rng);
    let device_errors = separable
        .0
        .iter()
        .filter(|((x, y), c)| {
            f64::from(learnt.predict(&SVector::from([*x as f32, *y as f32])).x) != *c
        })
        .count();
    Ok(Results {
        separable,
        novikoff,
        host,
        xor,
        device: (outcome, updates),
        device_errors,
    })
}

fn outcome_text(o: &Outcome) -> String {
    match o {
        Outcome::Converged { epochs } => format!("converged in {epochs} epochs"),
        Outcome::NotConverged {
            last_epoch_mistakes,
        } => format!("did not converge ({last_epoch_mistakes} mistakes in the last epoch)"),
    }
}

/// The line `b + w1 x + w2 y = 0` across `[−1, 1]²` (for the plot).
fn boundary(w: &Weights) -> Vec<((f64, f64), (f64, f64))> {
    let [b, w1, w2] = w.0;
    if w2.abs() > w1.abs() {
        let y = |x: f64| -(b + w1 * x) / w2;
        vec![((-1.0, y(-1.0)), (1.0, y(1.0)))]
    } else if w1 != 0.0 {
        let x = |y: f64| -(b + w2 * y) / w1;
        vec![((x(-1.0), -1.0), (x(1.0), 1.0))]
    } else {
        Vec::new()
    }
}

/// `neurocan demo perceptron`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = Config::new(ctx.quick);
    let r = run(&config, ctx.seed)?;
    let provenance = format!(
        "neurocan demo perceptron: Rosenblatt's rule, {} separable samples, margin {}, seed {}",
        config.samples, config.margin, ctx.seed
    );
    let (saved, fw) = save_model(
        ctx,
        "perceptron",
        &to_model_file(
            &r.host.weights,
            config.eta,
            "perceptron-separable",
            &provenance,
        ),
        Perceptron::<2, 1>::from_model,
    )?;
    let file_errors = r
        .separable
        .0
        .iter()
        .filter(|((x, y), c)| f64::from(fw.predict(&SVector::from([*x as f32, *y as f32])).x) != *c)
        .count();
    let mut s = Section::new("Perceptron (Rosenblatt's rule)");
    s.paragraph(format!(
        "Rosenblatt's rule `w += η (c − o) x̃` from zero weights, samples in a new random order \
         each epoch, η = {}. The separable set has {} points in [−1, 1]² at least γ = {} from \
         the separating line of a unit vector w*; Novikoff's theorem bounds the updates by \
         (R/γ)² = {} (R = {}, measured γ = {}).",
        config.eta,
        config.samples,
        config.margin,
        num(r.novikoff.2),
        num(r.novikoff.0),
        num(r.novikoff.1),
    ));
    let (ox, ux) = (outcome_text(&r.xor.outcome), r.xor.updates);
    s.table(
        &["set", "where", "outcome", "updates"],
        &[
            vec![
                "separable".to_string(),
                "host, f64".into(),
                outcome_text(&r.host.outcome),
                r.host.updates.to_string(),
            ],
            vec![
                "separable".to_string(),
                "firmware `Perceptron<2,1>::learn`, f32".into(),
                outcome_text(&r.device.0),
                r.device.1.to_string(),
            ],
            vec!["XOR".to_string(), "host, f64".into(), ox, ux.to_string()],
        ],
    );
    s.paragraph(format!(
        "Model file `{}`: {} bytes, CRC {:#010x}; the firmware built from it misclassifies {} \
         of the {} training points (the device's own weights: {}).",
        saved.file, saved.len, saved.crc, file_errors, config.samples, r.device_errors
    ));
    let class = |c: f64| -> Vec<(f64, f64)> {
        r.separable
            .0
            .iter()
            .filter(|(_, l)| *l == c)
            .map(|(p, _)| *p)
            .collect()
    };
    let (pos, neg) = (class(1.0), class(-1.0));
    let learnt = boundary(&r.host.weights);
    let truth = boundary(&Weights(r.separable.1));
    let xor_points: Vec<(f64, f64)> = xor().iter().map(|(p, _)| *p).collect();
    let xor_line = boundary(&r.xor.weights);
    let (path, file) = png(ctx, "perceptron", "sets");
    plot::draw_maps(
        &path,
        &[
            MapPanel {
                title: "separable set".into(),
                layers: vec![
                    MapLayer::Points {
                        label: "c = -1".into(),
                        points: &neg,
                        radius: 2,
                    },
                    MapLayer::Points {
                        label: "c = +1".into(),
                        points: &pos,
                        radius: 2,
                    },
                    MapLayer::Segments {
                        label: "w* (true)".into(),
                        segments: &truth,
                    },
                    MapLayer::Segments {
                        label: "learnt".into(),
                        segments: &learnt,
                    },
                ],
            },
            MapPanel {
                title: "XOR: the last line tried".into(),
                layers: vec![
                    MapLayer::Points {
                        label: "corners".into(),
                        points: &xor_points,
                        radius: 5,
                    },
                    MapLayer::Segments {
                        label: "after the epoch limit".into(),
                        segments: &xor_line,
                    },
                ],
            },
        ],
        480,
    )?;
    s.figure(
        file,
        "Perceptron: the separable set with the true and the learnt line; XOR",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Novikoff (1962): from zero weights, at most (R/γ)² updates on a set separated with
    /// margin γ; and the result separates the set.
    #[test]
    fn converges_within_novikoffs_bound_and_not_on_xor() {
        let r = run(&Config::new(true), 1).unwrap();
        let (_, gamma, bound) = r.novikoff;
        assert!(gamma >= 0.1, "the generator keeps the margin: {gamma}");
        assert!(matches!(r.host.outcome, Outcome::Converged { .. }));
        assert!(
            (r.host.updates as f64) <= bound,
            "{} > {bound}",
            r.host.updates
        );
        for ((x, y), c) in &r.separable.0 {
            assert_eq!(r.host.weights.classify((*x, *y)), *c);
        }
        // The f32 device rule is the same algorithm: it converges too, within the bound,
        // and its weights classify every training point.
        assert!(matches!(r.device.0, Outcome::Converged { .. }));
        assert!((r.device.1 as f64) <= bound);
        assert_eq!(r.device_errors, 0);
        // XOR is not linearly separable: no epoch can be free of mistakes.
        assert!(matches!(r.xor.outcome, Outcome::NotConverged { .. }));
        assert!(r.xor.mistakes.iter().all(|&m| m > 0));
    }
}
