//! Fritzke's growing neural gas learning the topology of a distribution: f64 training on the
//! host, online learning on the device (`neurocan_firmware::nn::Gng<2, 64>`) from the same
//! two-node model file, Fritzke's parameters (ε_b 0.2, ε_n 0.006, a_max 50, λ 100, α 0.5,
//! d 0.995) and at most 64 nodes.
//!
//! [`Graph`] is the f64 algorithm, step for step the one the firmware module documents
//! (`neurocan_firmware::nn::gng`), including how a removed node's slot is refilled, so the
//! two runs can be compared node by node.
//!
//! The data has two components, a ring and a square, with a gap between them; the figures
//! of the topology are the graph's connected components (edges only join nodes whose
//! Voronoi regions meet in the data, Martinetz & Schulten's competitive Hebbian rule, so a
//! gap wider than the nodes' spacing separates the graph), edges that leave the support,
//! and nodes in the ring's hole.

use nalgebra::SVector;
use neurocan_firmware::nn::Gng;
use neurocan_shared::model::kinds::{GngParams, NO_EDGE};
use neurocan_shared::model::{Activation, ModelFile, ModelView, NetworkKind};

use super::data::{Rng, Shape, RING_CENTRE, RING_INNER};
use super::{distance, identity_file, layer, png, quantisation_error, save_model};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self, Layer as MapLayer, MapPanel};
use crate::report::{num, Section};

/// Node capacity.
pub const CAPACITY: usize = 64;

/// Fritzke's parameters with two nodes and phase 0.
pub fn fritzke() -> GngParams {
    GngParams::FRITZKE
}

/// A growing neural gas in f64.
#[derive(Clone, Debug, PartialEq)]
pub struct Graph {
    /// Parameters (nodes and phase are kept in the fields below).
    pub params: GngParams,
    /// Node positions.
    pub nodes: Vec<(f64, f64)>,
    /// Accumulated errors.
    pub errors: Vec<f64>,
    /// Edge ages, `ages[a][b]`, `None` for no edge (symmetric).
    pub ages: Vec<Vec<Option<u32>>>,
    /// Inputs since the last insertion.
    pub phase: u32,
    /// Node capacity.
    pub capacity: usize,
}

impl Graph {
    /// Two nodes at `a` and `b`, no edge.
    pub fn new(params: GngParams, a: (f64, f64), b: (f64, f64), capacity: usize) -> Self {
        Self {
            params,
            nodes: vec![a, b],
            errors: vec![0.0; 2],
            ages: vec![vec![None; 2]; 2],
            phase: params.phase,
            capacity,
        }
    }

    fn neighbours(&self, a: usize) -> Vec<usize> {
        (0..self.nodes.len())
            .filter(|&b| self.ages[a][b].is_some())
            .collect()
    }

    fn set(&mut self, a: usize, b: usize, age: Option<u32>) {
        self.ages[a][b] = age;
        self.ages[b][a] = age;
    }

    /// Remove node `k`: the last node takes its place.
    fn remove(&mut self, k: usize) {
        self.nodes.swap_remove(k);
        self.errors.swap_remove(k);
        self.ages.swap_remove(k);
        for row in &mut self.ages {
            row.swap_remove(k);
        }
    }

    /// One input (Fritzke's steps 2 to 9).
    pub fn learn(&mut self, x: (f64, f64)) {
        let mut order: Vec<(f64, usize)> = self
            .nodes
            .iter()
            .enumerate()
            .map(|(j, w)| ((w.0 - x.0).powi(2) + (w.1 - x.1).powi(2), j))
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let ((d1, s1), (_, s2)) = (order[0], order[1]);
        self.errors[s1] += d1;
        let eb = f64::from(self.params.winner_rate);
        let en = f64::from(self.params.neighbour_rate);
        self.nodes[s1].0 += eb * (x.0 - self.nodes[s1].0);
        self.nodes[s1].1 += eb * (x.1 - self.nodes[s1].1);
        for n in self.neighbours(s1) {
            let age = self.ages[s1][n].map(|a| a + 1);
            self.set(s1, n, age);
            self.nodes[n].0 += en * (x.0 - self.nodes[n].0);
            self.nodes[n].1 += en * (x.1 - self.nodes[n].1);
        }
        self.set(s1, s2, Some(0));
        let max_age = u32::from(self.params.max_age);
        let mut lost = vec![false; self.nodes.len()];
        for n in self.neighbours(s1) {
            if self.ages[s1][n].is_some_and(|a| a > max_age) {
                self.set(s1, n, None);
                lost[n] = true;
            }
        }
        for k in (0..self.nodes.len()).rev() {
            if self.nodes.len() > 2 && lost[k] && self.neighbours(k).is_empty() {
                self.remove(k);
            }
        }
        self.phase += 1;
        if self.phase >= self.params.insertion_interval {
            self.phase = 0;
            self.insert();
        }
        let d = f64::from(self.params.error_decay);
        for e in &mut self.errors {
            *e *= d;
        }
    }

    fn insert(&mut self) {
        if self.nodes.len() >= self.capacity {
            return;
        }
        let first_max = |candidates: Vec<usize>, errors: &[f64]| {
            candidates
                .into_iter()
                .fold(None, |best: Option<usize>, i| match best {
                    Some(b) if errors[i] <= errors[b] => Some(b),
                    _ => Some(i),
                })
        };
        let Some(q) = first_max((0..self.nodes.len()).collect(), &self.errors) else {
            return;
        };
        let Some(f) = first_max(self.neighbours(q), &self.errors) else {
            return;
        };
        let r = self.nodes.len();
        let (wq, wf) = (self.nodes[q], self.nodes[f]);
        self.nodes.push((0.5 * (wq.0 + wf.0), 0.5 * (wq.1 + wf.1)));
        for row in &mut self.ages {
            row.push(None);
        }
        self.ages.push(vec![None; r + 1]);
        self.set(q, f, None);
        self.set(q, r, Some(0));
        self.set(r, f, Some(0));
        let alpha = f64::from(self.params.error_reduction);
        self.errors[q] *= alpha;
        self.errors[f] *= alpha;
        self.errors.push(self.errors[q]);
    }

    /// Every edge once, `(a, b)` with `a < b`.
    pub fn edges(&self) -> Vec<(usize, usize)> {
        let n = self.nodes.len();
        (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .filter(|&(a, b)| self.ages[a][b].is_some())
            .collect()
    }

    /// The model file of this graph (rounded to f32 here, once).
    pub fn to_model_file(&self, name: &str, provenance: &str) -> ModelFile {
        let cap = self.capacity;
        let mut weights = vec![0.0f32; cap * 2 + cap + cap * cap];
        for (j, p) in self.nodes.iter().enumerate() {
            weights[2 * j] = p.0 as f32;
            weights[2 * j + 1] = p.1 as f32;
            weights[2 * cap + j] = self.errors[j] as f32;
        }
        let ages_at = 3 * cap;
        for a in 0..cap {
            for b in 0..cap {
                let age = self
                    .ages
                    .get(a)
                    .and_then(|row| row.get(b))
                    .copied()
                    .flatten();
                weights[ages_at + a * cap + b] = age.map_or(NO_EDGE, |v| v as f32);
            }
        }
        let params = GngParams {
            nodes: self.nodes.len() as u16,
            phase: self.phase,
            ..self.params
        };
        identity_file(
            NetworkKind::GrowingNeuralGas,
            name,
            provenance,
            vec![
                layer(2, cap, Activation::Linear, true),
                layer(cap, cap, Activation::Linear, false),
            ],
            (-10.0, 10.0),
            &params.to_params(),
            weights,
        )
    }
}

/// Connected components of a graph of `n` nodes.
pub fn components(n: usize, edges: &[(usize, usize)]) -> usize {
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for &(a, b) in edges {
        let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
        if ra != rb {
            parent[ra] = rb;
        }
    }
    (0..n).filter(|&i| root(&mut parent, i) == i).count()
}

/// The topology figures of a graph on [`Shape::RingAndSquare`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Topology {
    /// Nodes.
    pub nodes: usize,
    /// Edges.
    pub edges: usize,
    /// Connected components.
    pub components: usize,
    /// Edges whose midpoint lies outside the support (more than 0.02 from it).
    pub edges_outside: usize,
    /// Nodes in the ring's hole (more than 0.02 inside the inner radius).
    pub nodes_in_hole: usize,
    /// Quantisation error (mean distance) on fresh samples.
    pub quantisation: f64,
}

/// Measure a graph.
pub fn topology(nodes: &[(f64, f64)], edges: &[(usize, usize)], test: &[(f64, f64)]) -> Topology {
    let shape = Shape::RingAndSquare;
    Topology {
        nodes: nodes.len(),
        edges: edges.len(),
        components: components(nodes.len(), edges),
        edges_outside: edges
            .iter()
            .filter(|&&(a, b)| {
                let mid = (
                    0.5 * (nodes[a].0 + nodes[b].0),
                    0.5 * (nodes[a].1 + nodes[b].1),
                );
                !shape.contains(mid, 0.02)
            })
            .count(),
        nodes_in_hole: nodes
            .iter()
            .filter(|&&p| distance(p, RING_CENTRE) < RING_INNER - 0.02)
            .count(),
        quantisation: quantisation_error(test, nodes),
    }
}

/// The demo's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Inputs.
    pub steps: usize,
}

impl Config {
    /// Quick or full.
    pub fn new(quick: bool) -> Self {
        Self {
            steps: if quick { 12_000 } else { 40_000 },
        }
    }
}

/// Everything the demo measures.
#[derive(Clone, Debug, PartialEq)]
pub struct Results {
    /// The f64 graph after training.
    pub host: Graph,
    /// The device's nodes after learning.
    pub device_nodes: Vec<(f64, f64)>,
    /// The device's edges after learning.
    pub device_edges: Vec<(usize, usize)>,
    /// Host and device figures.
    pub topology: [Topology; 2],
    /// The two-node start.
    pub start: ModelFile,
    /// The first samples (for the plot).
    pub samples: Vec<(f64, f64)>,
    /// Node count after each input, host and device.
    pub growth: (Vec<usize>, Vec<usize>),
}

/// Run (no files).
pub fn run(config: &Config, seed: u64) -> Result<Results, String> {
    let mut rng = Rng::new(seed, 70);
    let shape = Shape::RingAndSquare;
    let samples = shape.samples(&mut rng, config.steps);
    let test = shape.samples(&mut rng, 5000);
    let (a, b) = (shape.sample(&mut rng), shape.sample(&mut rng));
    let start =
        Graph::new(fritzke(), a, b, CAPACITY).to_model_file("gng-start", "two random samples");
    // The host starts from the rounded start, as the device does.
    let mut host = Graph::new(
        fritzke(),
        (f64::from(start.weights[0]), f64::from(start.weights[1])),
        (f64::from(start.weights[2]), f64::from(start.weights[3])),
        CAPACITY,
    );
    let bytes = start.to_bytes().map_err(|e| e.to_string())?;
    let view = neurocan_shared::model::decode(&bytes).map_err(|e| e.to_string())?;
    let mut gng = Gng::<2, CAPACITY>::from_model(&view).map_err(|e| e.to_string())?;
    let mut growth = (Vec::new(), Vec::new());
    for &x in &samples {
        host.learn(x);
        gng.learn(&SVector::from([x.0 as f32, x.1 as f32]));
        growth.0.push(host.nodes.len());
        growth.1.push(gng.nodes());
    }
    let device_nodes: Vec<(f64, f64)> = gng
        .prototypes()
        .iter()
        .map(|p| (f64::from(p.x), f64::from(p.y)))
        .collect();
    let device_edges: Vec<(usize, usize)> = gng.edges().map(|(a, b, _)| (a, b)).collect();
    let topology = [
        topology(&host.nodes, &host.edges(), &test),
        topology(&device_nodes, &device_edges, &test),
    ];
    Ok(Results {
        topology,
        device_nodes,
        device_edges,
        host,
        start,
        samples: samples.into_iter().take(4000).collect(),
        growth,
    })
}

/// What `neurocan model inspect` adds for a growing neural gas file: nodes and edges.
pub fn describe(view: &ModelView<'_>) -> Option<String> {
    let params = GngParams::from_params(&view.header.params).ok()?;
    let n = usize::from(view.header.layers.get(1)?.inputs);
    let (ages, _) = view.layer_weights(1)?;
    let edges = ages.iter().filter(|a| *a != NO_EDGE).count() / 2;
    Some(format!(
        "graph:       {} of {n} nodes active, {edges} edges\n",
        params.nodes
    ))
}

/// A map of a graph over its data.
fn graph_panel<'a>(
    title: String,
    samples: &'a [(f64, f64)],
    nodes: &'a [(f64, f64)],
    edges: &'a [plot::Segment],
) -> MapPanel<'a> {
    MapPanel {
        title,
        layers: vec![
            MapLayer::Points {
                label: "samples".into(),
                points: samples,
                radius: 1,
            },
            MapLayer::Segments {
                label: "edges".into(),
                segments: edges,
            },
            MapLayer::Points {
                label: "nodes".into(),
                points: nodes,
                radius: 3,
            },
        ],
    }
}

/// `neurocan demo gng`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = Config::new(ctx.quick);
    let r = run(&config, ctx.seed).map_err(|e| super::failed("gng", e))?;
    let trained = r.host.to_model_file(
        "gng-ring-and-square",
        &format!(
            "neurocan demo gng: Fritzke's parameters, {} inputs of the ring and square, seed {}",
            config.steps, ctx.seed
        ),
    );
    let (saved, fw) = save_model(ctx, "gng", &trained, Gng::<2, CAPACITY>::from_model)?;
    let (saved_start, _) = save_model(ctx, "gng-start", &r.start, |v| {
        Gng::<2, CAPACITY>::from_model(v)
    })?;
    let p = fritzke();
    let mut s = Section::new("Growing neural gas (Fritzke)");
    s.paragraph(format!(
        "Fritzke's algorithm with his parameters (ε_b = {}, ε_n = {}, a_max = {}, λ = {}, \
         α = {}, d = {}) and at most {CAPACITY} nodes, from two nodes on random samples, fed \
         {} samples of the {}. Host = f64 training; device = the firmware's \
         `Gng<2, 64>::learn` from the same two-node model file on the same samples.",
        p.winner_rate,
        p.neighbour_rate,
        p.max_age,
        p.insertion_interval,
        p.error_reduction,
        p.error_decay,
        config.steps,
        Shape::RingAndSquare.name()
    ));
    let rows: Vec<Vec<String>> = ["host, f64", "device, f32"]
        .iter()
        .zip(&r.topology)
        .map(|(name, t)| {
            vec![
                name.to_string(),
                t.nodes.to_string(),
                t.edges.to_string(),
                t.components.to_string(),
                t.edges_outside.to_string(),
                t.nodes_in_hole.to_string(),
                num(t.quantisation),
            ]
        })
        .collect();
    s.table(
        &[
            "graph",
            "nodes",
            "edges",
            "components",
            "edges leaving the data",
            "nodes in the hole",
            "quantisation error",
        ],
        &rows,
    );
    s.paragraph(format!(
        "Model files: `{}` (the trained graph, {} bytes with the {CAPACITY} × {CAPACITY} edge \
         ages, CRC {:#010x}; it builds into `Gng<2, 64>` with {} nodes) and `{}` (the start, \
         {} bytes).",
        saved.file,
        saved.len,
        saved.crc,
        fw.nodes(),
        saved_start.file,
        saved_start.len
    ));
    let host_edges: Vec<_> = r
        .host
        .edges()
        .iter()
        .map(|&(a, b)| (r.host.nodes[a], r.host.nodes[b]))
        .collect();
    let device_edges: Vec<_> = r
        .device_edges
        .iter()
        .map(|&(a, b)| (r.device_nodes[a], r.device_nodes[b]))
        .collect();
    let (path, file) = png(ctx, "gng", "graph");
    plot::draw_maps(
        &path,
        &[
            graph_panel(
                format!("host f64: {} nodes", r.topology[0].nodes),
                &r.samples,
                &r.host.nodes,
                &host_edges,
            ),
            graph_panel(
                format!("device f32: {} nodes", r.topology[1].nodes),
                &r.samples,
                &r.device_nodes,
                &device_edges,
            ),
        ],
        520,
    )?;
    s.figure(
        file,
        "Growing neural gas: the graph over the ring and the square",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Topology from first principles: the data has two components separated by a gap of
    /// 0.15, wider than the spacing of 64 nodes over it, and the ring has a hole of radius
    /// 0.12: the graph must have exactly two components, no edge across a gap or the hole,
    /// no node in the hole. Growth: one node per λ inputs up to the capacity, so all 64
    /// nodes exist after the run (12,000 inputs ≥ 62 λ plus what removals cost).
    #[test]
    fn gng_learns_the_two_components_and_the_hole() {
        let r = run(&Config::new(true), 1).unwrap();
        for t in &r.topology {
            assert_eq!(t.nodes, CAPACITY, "{t:?}");
            assert_eq!(t.components, 2, "{t:?}");
            assert_eq!(t.edges_outside, 0, "{t:?}");
            assert_eq!(t.nodes_in_hole, 0, "{t:?}");
        }
        // Until removals start (there are none before the first edge is 50 inputs old),
        // the count follows 2 + floor(t / λ) exactly.
        for (t, &n) in r.growth.0.iter().enumerate().take(500) {
            assert_eq!(n, 2 + (t + 1) / 100, "after {} inputs", t + 1);
        }
    }

    /// The f32 device and the f64 host run the same algorithm: the same node count after
    /// every one of the first 3000 inputs (insertions and removals at the same steps) —
    /// rounding moves the nodes by ~1e-7, which changes a winner only on a near tie.
    #[test]
    fn device_and_host_grow_alike() {
        let r = run(&Config::new(true), 1).unwrap();
        assert_eq!(r.growth.0[..3000], r.growth.1[..3000]);
    }

    #[test]
    fn components_are_counted() {
        assert_eq!(components(4, &[(0, 1), (2, 3)]), 2);
        assert_eq!(components(3, &[]), 3);
        assert_eq!(components(3, &[(0, 1), (1, 2)]), 1);
    }
}
