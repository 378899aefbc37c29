//! The lecture's network family on the Cortex-M4: golden sequences and instruction counts.
//!
//! - `## golden family`: every model of `tests/golden/family/` (embedded at build time) is
//!   decoded, built into its firmware type and its vector file replayed through it
//!   (`neurocan_firmware::nn::replay`: inference for the RBF, MLP and ESN, learning for the
//!   perceptron, the predictor and the maps), every output compared bit for bit on the target.
//!   One line per file with the counts; `golden/family.txt` pins them, so a file that stops
//!   matching, or is no longer checked, fails `cargo xtask qemu`.
//! - `## report family`: instructions per inference and per learning step of each type (the
//!   method of [`crate::icount`]), measured after the replay, so the learners are counted in
//!   the state their run left them in; the growing neural gas is first grown to its 64 nodes.

use core::hint::black_box;

use nalgebra::SVector;
use neurocan_firmware::nn::replay::{replay, Replay};
use neurocan_firmware::nn::{
    Competitive, EchoState, Exact, Gng, Mlp, OnlinePredictor, Perceptron, Rbf, Som,
};
use neurocan_shared::golden::GoldenVectors;
use neurocan_shared::model::{self, DecodeError, ModelView};

use crate::console::Console;
use crate::icount::{CountError, InstructionCounter, Instructions};
use crate::outln;

macro_rules! golden {
    ($stem:literal) => {
        (
            $stem,
            include_bytes!(concat!("../../../tests/golden/family/", $stem, ".ncan")).as_slice(),
            include_bytes!(concat!("../../../tests/golden/family/", $stem, ".vectors")).as_slice(),
        )
    };
}

/// A golden pair: name, model file, vector file.
type Pair = (&'static str, &'static [u8], &'static [u8]);

const PERCEPTRON: Pair = golden!("perceptron_2");
const PREDICTOR: Pair = golden!("lms_predictor_11");
const MLP_2_5_1: Pair = golden!("mlp_2_5_1");
const RBF_2_5_1: Pair = golden!("rbf_2_5_1");
const RBF_2_20_1: Pair = golden!("rbf_2_20_1");
const ESN: Pair = golden!("esn_5_75_6");
const COMPETITIVE: Pair = golden!("competitive_2_16");
const SOM_10X10: Pair = golden!("som_2_10x10");
const SOM_1X30: Pair = golden!("som_2_1x30");
const GNG: Pair = golden!("gng_2_64");

/// Build `T` from `pair`'s model, replay its vectors, print the summary line; the net after
/// the replay, or `None` (the run is marked failed).
fn check<T: Replay>(
    console: &mut Console,
    pair: Pair,
    build: impl FnOnce(&ModelView<'_>) -> Result<T, DecodeError>,
) -> Option<T> {
    let (name, model_bytes, vector_bytes) = pair;
    let built = model::decode(model_bytes).and_then(|view| build(&view));
    let mut net = match built {
        Ok(net) => net,
        Err(e) => {
            outln!(console, "{name}: model refused: {e}");
            console.fail();
            return None;
        }
    };
    let golden = match GoldenVectors::parse(vector_bytes) {
        Ok(golden) => golden,
        Err(e) => {
            outln!(console, "{name}: vectors do not parse: {e}");
            console.fail();
            return None;
        }
    };
    let mut shown = 0;
    let result = replay(&mut net, &golden, |m| {
        if shown < 4 {
            shown += 1;
            outln!(
                console,
                "{name}: record {} output {}: expected {:08x}, got {:08x}",
                m.vector,
                m.output,
                m.expected,
                m.found
            );
        }
    });
    match result {
        Ok(summary) => {
            outln!(
                console,
                "{name}: model crc {:08x}, {} records, {} outputs: {} bit-identical, {} differ",
                net.model_crc(),
                summary.vectors,
                summary.outputs,
                summary.identical,
                summary.outputs - summary.identical
            );
            if !summary.passed() || summary.vectors != golden.len() {
                console.fail();
            }
            Some(net)
        }
        Err(e) => {
            outln!(console, "{name}: {e}");
            console.fail();
            None
        }
    }
}

/// Print one count, or mark the run failed.
fn report(
    console: &mut Console,
    what: core::fmt::Arguments<'_>,
    count: Result<Instructions, CountError>,
) {
    match count {
        Ok(n) => outln!(console, "{what}: {n} instructions"),
        Err(e) => {
            outln!(console, "{what}: no count ({e})");
            console.fail();
        }
    }
}

/// Points that cycle through a golden file's inputs, for the learning-step counts.
struct Cycle<const I: usize> {
    golden: Option<GoldenVectors<'static>>,
    next: usize,
}

impl<const I: usize> Cycle<I> {
    fn new(vectors: &'static [u8]) -> Self {
        Self {
            golden: GoldenVectors::parse(vectors).ok(),
            next: 0,
        }
    }

    fn next(&mut self) -> SVector<f32, I> {
        let mut x = SVector::<f32, I>::zeros();
        if let Some(g) = &self.golden {
            if let Some(record) = g.get(self.next % g.len().max(1)) {
                for (k, slot) in x.iter_mut().enumerate() {
                    *slot = record.input(k).unwrap_or(0.0);
                }
            }
            self.next = self.next.wrapping_add(1);
        }
        x
    }
}

/// The family's golden sections and instruction counts; called once from `main`.
pub fn run(console: &mut Console, counter: &mut InstructionCounter) {
    outln!(console, "## golden family");
    let perceptron = check(console, PERCEPTRON, Perceptron::<2, 1>::from_model);
    let predictor = check(console, PREDICTOR, OnlinePredictor::<11, 32>::from_model);
    let mlp = check(console, MLP_2_5_1, |v| {
        Mlp::<2, 5, 1>::from_model(v).map_err(DecodeError::from)
    });
    let rbf5 = check(console, RBF_2_5_1, Rbf::<2, 5, 1>::from_model);
    let rbf20 = check(console, RBF_2_20_1, Rbf::<2, 20, 1>::from_model);
    let esn = check(console, ESN, EchoState::<5, 75, 6, 10>::from_model);
    let competitive = check(console, COMPETITIVE, Competitive::<2, 16>::from_model);
    let som100 = check(console, SOM_10X10, Som::<2, 100>::from_model);
    let som30 = check(console, SOM_1X30, Som::<2, 30>::from_model);
    let gng = check(console, GNG, Gng::<2, 64>::from_model);

    outln!(console, "## report family");
    outln!(
        console,
        "method: as [instructions]; learners counted in the state their golden run left, \
         over a cycle of the run's inputs"
    );
    let plant_x = SVector::<f32, 2>::from([0.3, 0.4]);
    if let Some(p) = perceptron {
        let x = SVector::<f32, 2>::from([0.3, -0.2]);
        report(
            console,
            format_args!("Perceptron<2,1> predict"),
            counter.measure(500, || p.predict(black_box(&x))),
        );
        let mut p = p;
        report(
            console,
            format_args!("Perceptron<2,1> learn (Rosenblatt step, a mistake every call)"),
            counter.measure(500, || {
                let wrong = -p.predict(&x);
                p.learn(black_box(&x), black_box(&wrong))
            }),
        );
    }
    if let Some(mut p) = predictor {
        let mut inputs = Cycle::<1>::new(PREDICTOR.2);
        report(console, format_args!("OnlinePredictor<11,32> step (NLMS update on the matured window + 10-step forecast)"),
            counter.measure(500, || p.step(black_box(inputs.next().x))),
        );
    }
    if let Some(m) = mlp {
        report(
            console,
            format_args!("Mlp<2,5,1> forward, exact kernel (Appendix E)"),
            counter.measure(500, || m.forward_with::<Exact>(black_box(&plant_x)).output),
        );
    }
    if let Some(r) = rbf5 {
        report(
            console,
            format_args!("Rbf<2,5,1> forward, exact kernel (Appendix E)"),
            counter.measure(500, || r.forward_with::<Exact>(black_box(&plant_x)).output),
        );
    }
    if let Some(r) = rbf20 {
        report(
            console,
            format_args!("Rbf<2,20,1> forward, exact kernel (Appendix E)"),
            counter.measure(500, || r.forward_with::<Exact>(black_box(&plant_x)).output),
        );
    }
    if let Some(mut e) = esn {
        let mut inputs = Cycle::<5>::new(ESN.2);
        let connections = e.connections();
        let full = counter.measure(200, || e.step_with::<Exact>(black_box(&inputs.next())));
        // The same step without the activations: what the multiply-adds and the leaky
        // update cost (the state it leaves is not used again).
        let linear = counter.measure(200, || {
            e.step_with::<crate::Identity>(black_box(&inputs.next()))
        });
        report(
            console,
            format_args!(
                "EchoState<5,75,6,10> step ({connections} reservoir connections), exact kernel"
            ),
            full,
        );
        report(
            console,
            format_args!("EchoState<5,75,6,10> step, identity activation (the part without tanh)"),
            linear,
        );
    }
    if let Some(mut c) = competitive {
        let mut inputs = Cycle::<2>::new(COMPETITIVE.2);
        let x = inputs.next();
        report(
            console,
            format_args!("Competitive<2,16> winner"),
            counter.measure(500, || c.winner(black_box(&x))),
        );
        report(
            console,
            format_args!("Competitive<2,16> learn"),
            counter.measure(500, || c.learn(black_box(&inputs.next()))),
        );
    }
    let maps = [
        ("Som<2,30> (1 x 30)", som30.map(SomNet::Thirty), SOM_1X30.2),
        (
            "Som<2,100> (10 x 10)",
            som100.map(SomNet::Hundred),
            SOM_10X10.2,
        ),
    ];
    for (name, som, vectors) in maps {
        let Some(mut som) = som else {
            continue;
        };
        let mut inputs = Cycle::<2>::new(vectors);
        let x = inputs.next();
        report(
            console,
            format_args!("{name} best-matching unit"),
            counter.measure(200, || som.bmu(black_box(&x))),
        );
        report(
            console,
            format_args!("{name} learn (every unit, Gaussian neighbourhood)"),
            counter.measure(200, || som.learn(black_box(&inputs.next()))),
        );
    }
    if let Some(mut g) = gng {
        let mut inputs = Cycle::<2>::new(GNG.2);
        // Bounded: one node per 100 inputs, so 64 nodes after about 6,200 more.
        for _ in 0..20_000 {
            if g.nodes() >= 64 {
                break;
            }
            g.learn(&inputs.next());
        }
        let nodes = g.nodes();
        let x = inputs.next();
        report(
            console,
            format_args!("Gng<2,64> nearest ({nodes} nodes)"),
            counter.measure(200, || g.nearest(black_box(&x))),
        );
        report(
            console,
            format_args!(
                "Gng<2,64> learn ({nodes} nodes, mean over 1000 inputs incl. insertion attempts)"
            ),
            counter.measure(1000, || g.learn(black_box(&inputs.next()))),
        );
    }
}

/// The two SOM sizes behind one type, so they share the count code.
enum SomNet {
    Thirty(Som<2, 30>),
    Hundred(Som<2, 100>),
}

impl SomNet {
    fn bmu(&self, x: &SVector<f32, 2>) -> Option<usize> {
        match self {
            Self::Thirty(s) => s.bmu(x).map(|b| b.unit),
            Self::Hundred(s) => s.bmu(x).map(|b| b.unit),
        }
    }

    fn learn(&mut self, x: &SVector<f32, 2>) -> Option<usize> {
        match self {
            Self::Thirty(s) => s.learn(x).map(|b| b.unit),
            Self::Hundred(s) => s.learn(x).map(|b| b.unit),
        }
    }
}
