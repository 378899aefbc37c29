//! Collision-free paths of the planar 2-link arm among disc obstacles, planned in its
//! configuration space: RRT-Connect (Kuffner & LaValle 2000) and a probabilistic roadmap
//! searched with A*, both seeded, both followed by random shortcuts.
//!
//! A configuration collides when it leaves the joint box or when a link (a segment from
//! joint to joint) comes closer to an obstacle than its radius plus the margin. An edge is
//! free when every configuration along it, at most [`PlanConfig::resolution`] apart, is
//! free. Distances in configuration space are Euclidean (radians); the A* heuristic, the
//! straight-line distance to the goal, never overestimates the remaining cost, so the
//! roadmap path is the shortest one the roadmap holds.
//!
//! The obstacle map of the configuration space (the figure) is drawn by the same collision
//! check on a grid.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use neurocan_shared::kinematics::planar::TwoLink;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{ArmConfig, Obstacle, PlanConfig, ARM};
use super::plot::{self, Grid, Line, Scene};
use super::{failure, learned_ik};
use crate::demo::{DemoContext, DemoError};
use crate::report::{num, Section};

/// The arm, its joint box and the obstacles.
#[derive(Clone, Debug)]
pub struct World {
    /// The arm.
    pub arm: TwoLink,
    /// Its joint box.
    pub joints: ArmConfig,
    /// The obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Clearance kept from every obstacle (m).
    pub margin: f64,
}

/// Distance from `p` to the segment `a`–`b`.
pub fn segment_distance(a: &Vector2<f64>, b: &Vector2<f64>, p: &Vector2<f64>) -> f64 {
    let ab = b - a;
    let length_squared = ab.norm_squared();
    let t = if length_squared > 0.0 {
        ((p - a).dot(&ab) / length_squared).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

impl World {
    /// The world of `config` with the arm of [`ARM`].
    pub fn new(config: &PlanConfig) -> Self {
        Self {
            arm: learned_ik::arm(),
            joints: ARM,
            obstacles: config.obstacles.clone(),
            margin: config.margin,
        }
    }

    /// The smallest distance of a link to an obstacle's surface (negative inside one).
    pub fn clearance(&self, q: &Vector2<f64>) -> f64 {
        let [base, elbow, tip] = self.arm.joints(q);
        self.obstacles
            .iter()
            .map(|o| {
                let d = segment_distance(&base, &elbow, &o.centre)
                    .min(segment_distance(&elbow, &tip, &o.centre));
                d - o.radius
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether `q` is outside the joint box or closer than the margin to an obstacle.
    pub fn collides(&self, q: &Vector2<f64>) -> bool {
        !self.joints.contains(q) || self.clearance(q) < self.margin
    }

    /// Whether the straight edge `a`–`b` is free at `resolution`; counts the checks.
    pub fn edge_free(
        &self,
        a: &Vector2<f64>,
        b: &Vector2<f64>,
        resolution: f64,
        checks: &mut usize,
    ) -> bool {
        let steps = ((b - a).norm() / resolution).ceil().max(1.0) as usize;
        (0..=steps).all(|k| {
            *checks += 1;
            !self.collides(&(a + (b - a) * (k as f64 / steps as f64)))
        })
    }

    fn sample(&self, rng: &mut ChaCha8Rng) -> Vector2<f64> {
        Vector2::new(
            rng.random_range(self.joints.q1.0..=self.joints.q1.1),
            rng.random_range(self.joints.q2.0..=self.joints.q2.1),
        )
    }
}

/// A planner's result.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedPath {
    /// Which planner.
    pub planner: &'static str,
    /// Waypoints after shortcutting, start to goal.
    pub waypoints: Vec<Vector2<f64>>,
    /// C-space length before shortcutting (rad).
    pub raw_length: f64,
    /// C-space length after (rad).
    pub length: f64,
    /// Length of the tip's path after shortcutting (m).
    pub tip_length: f64,
    /// Tree or roadmap nodes.
    pub nodes: usize,
    /// Collision checks spent.
    pub collision_checks: usize,
    /// Wall time of planning and shortcutting.
    pub time: Duration,
}

/// C-space length of a polyline.
pub fn length(points: &[Vector2<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// The polyline densified so that consecutive points are at most `step` apart.
pub fn densify(points: &[Vector2<f64>], step: f64) -> Vec<Vector2<f64>> {
    let mut out = Vec::new();
    for w in points.windows(2) {
        let n = ((w[1] - w[0]).norm() / step).ceil().max(1.0) as usize;
        out.extend((0..n).map(|k| w[0] + (w[1] - w[0]) * (k as f64 / n as f64)));
    }
    out.extend(points.last());
    out
}

/// Length of the tip's path along C-space waypoints (m).
pub fn tip_length(world: &World, waypoints: &[Vector2<f64>]) -> f64 {
    let tips: Vec<Vector2<f64>> = densify(waypoints, 0.002)
        .iter()
        .map(|q| world.arm.forward(q))
        .collect();
    length(&tips)
}

/// Replace sub-paths by straight edges where those are free, `attempts` times.
pub fn shortcut(
    world: &World,
    path: &[Vector2<f64>],
    attempts: usize,
    resolution: f64,
    rng: &mut ChaCha8Rng,
    checks: &mut usize,
) -> Vec<Vector2<f64>> {
    let mut path = path.to_vec();
    for _ in 0..attempts {
        if path.len() < 3 {
            break;
        }
        let i = rng.random_range(0..path.len() - 2);
        let j = rng.random_range(i + 2..path.len());
        if world.edge_free(&path[i], &path[j], resolution, checks) {
            path.drain(i + 1..j);
        }
    }
    path
}

/// What a planner spent finding `path`, before the shortcuts.
struct Search {
    planner: &'static str,
    nodes: usize,
    checks: usize,
    started: Instant,
}

impl Search {
    /// Shortcut `path` and report it.
    fn finish(
        mut self,
        world: &World,
        config: &PlanConfig,
        path: Vec<Vector2<f64>>,
        rng: &mut ChaCha8Rng,
    ) -> PlannedPath {
        let waypoints = shortcut(
            world,
            &path,
            config.shortcuts,
            config.resolution,
            rng,
            &mut self.checks,
        );
        PlannedPath {
            planner: self.planner,
            raw_length: length(&path),
            length: length(&waypoints),
            tip_length: tip_length(world, &waypoints),
            waypoints,
            nodes: self.nodes,
            collision_checks: self.checks,
            time: self.started.elapsed(),
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Extend {
    Reached,
    Advanced,
    Trapped,
}

struct Tree {
    nodes: Vec<(Vector2<f64>, usize)>,
}

impl Tree {
    fn nearest(&self, q: &Vector2<f64>) -> usize {
        let mut best = (0, f64::INFINITY);
        for (k, (node, _)) in self.nodes.iter().enumerate() {
            let d = (node - q).norm_squared();
            if d < best.1 {
                best = (k, d);
            }
        }
        best.0
    }

    fn extend(
        &mut self,
        world: &World,
        q: &Vector2<f64>,
        config: &PlanConfig,
        checks: &mut usize,
    ) -> Extend {
        let near = self.nearest(q);
        let from = self.nodes[near].0;
        let gap = q - from;
        let distance = gap.norm();
        let (new, reached) = if distance <= config.step {
            (*q, true)
        } else {
            (from + gap * (config.step / distance), false)
        };
        if !world.edge_free(&from, &new, config.resolution, checks) {
            return Extend::Trapped;
        }
        self.nodes.push((new, near));
        if reached {
            Extend::Reached
        } else {
            Extend::Advanced
        }
    }

    /// Root-to-`index` path.
    fn path_to(&self, mut index: usize) -> Vec<Vector2<f64>> {
        let mut path = vec![self.nodes[index].0];
        while index != 0 {
            index = self.nodes[index].1;
            path.push(self.nodes[index].0);
        }
        path.reverse();
        path
    }
}

/// RRT-Connect from `config.start` to `config.goal`. `None` if no path within the
/// iteration budget.
pub fn rrt_connect(world: &World, config: &PlanConfig, seed: u64) -> Option<PlannedPath> {
    let started = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut checks = 0usize;
    let mut from_start = Tree {
        nodes: vec![(config.start, 0)],
    };
    let mut from_goal = Tree {
        nodes: vec![(config.goal, 0)],
    };
    let mut start_side = true;
    for _ in 0..config.max_iterations {
        let q = world.sample(&mut rng);
        let (a, b) = if start_side {
            (&mut from_start, &mut from_goal)
        } else {
            (&mut from_goal, &mut from_start)
        };
        if a.extend(world, &q, config, &mut checks) != Extend::Trapped {
            let new = a.nodes[a.nodes.len() - 1].0;
            let mut status = Extend::Advanced;
            while status == Extend::Advanced {
                status = b.extend(world, &new, config, &mut checks);
            }
            if status == Extend::Reached {
                // Both trees' newest nodes are the connection point.
                let mut path = from_start.path_to(from_start.nodes.len() - 1);
                let mut rest = from_goal.path_to(from_goal.nodes.len() - 1);
                rest.reverse();
                path.pop();
                path.extend(rest);
                let nodes = from_start.nodes.len() + from_goal.nodes.len();
                let search = Search {
                    planner: "RRT-Connect",
                    nodes,
                    checks,
                    started,
                };
                return Some(search.finish(world, config, path, &mut rng));
            }
        }
        start_side = !start_side;
    }
    None
}

#[derive(Clone, Copy, PartialEq)]
struct Open {
    estimate: f64,
    node: usize,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        // BinaryHeap is a max-heap: the smallest estimate first, ties by node index.
        other
            .estimate
            .total_cmp(&self.estimate)
            .then(other.node.cmp(&self.node))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// A* over a graph of `points` with weighted `edges[node] = [(neighbour, cost)]`, from
/// node `start` to node `goal`, heuristic the straight distance.
pub fn a_star(
    points: &[Vector2<f64>],
    edges: &[Vec<(usize, f64)>],
    start: usize,
    goal: usize,
) -> Option<Vec<usize>> {
    let heuristic = |k: usize| (points[k] - points[goal]).norm();
    let mut cost = vec![f64::INFINITY; points.len()];
    let mut previous = vec![usize::MAX; points.len()];
    let mut closed = vec![false; points.len()];
    let mut open = BinaryHeap::new();
    cost[start] = 0.0;
    open.push(Open {
        estimate: heuristic(start),
        node: start,
    });
    while let Some(Open { node, .. }) = open.pop() {
        if node == goal {
            let mut path = vec![goal];
            let mut at = goal;
            while at != start {
                at = previous[at];
                path.push(at);
            }
            path.reverse();
            return Some(path);
        }
        if closed[node] {
            continue;
        }
        closed[node] = true;
        for &(next, step) in &edges[node] {
            let through = cost[node] + step;
            if !closed[next] && through < cost[next] {
                cost[next] = through;
                previous[next] = node;
                open.push(Open {
                    estimate: through + heuristic(next),
                    node: next,
                });
            }
        }
    }
    None
}

/// A probabilistic roadmap of `config.roadmap_samples` free configurations, each joined
/// to its `config.neighbours` nearest by free edges, queried with A*. `None` if start and
/// goal are not connected by the roadmap.
pub fn prm(world: &World, config: &PlanConfig, seed: u64) -> Option<PlannedPath> {
    let started = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut checks = 0usize;
    let mut points = vec![config.start, config.goal];
    let mut attempts = 0;
    while points.len() < config.roadmap_samples + 2 && attempts < 50 * config.roadmap_samples {
        attempts += 1;
        let q = world.sample(&mut rng);
        checks += 1;
        if !world.collides(&q) {
            points.push(q);
        }
    }
    let mut edges: Vec<Vec<(usize, f64)>> = vec![Vec::new(); points.len()];
    for k in 0..points.len() {
        let mut by_distance: Vec<(usize, f64)> = (0..points.len())
            .filter(|&j| j != k)
            .map(|j| (j, (points[j] - points[k]).norm()))
            .collect();
        by_distance.sort_by(|a, b| a.1.total_cmp(&b.1));
        for &(j, d) in by_distance.iter().take(config.neighbours) {
            if edges[k].iter().any(|&(n, _)| n == j) {
                continue;
            }
            if world.edge_free(&points[k], &points[j], config.resolution, &mut checks) {
                edges[k].push((j, d));
                edges[j].push((k, d));
            }
        }
    }
    let route = a_star(&points, &edges, 0, 1)?;
    let path: Vec<Vector2<f64>> = route.iter().map(|&k| points[k]).collect();
    let search = Search {
        planner: "PRM + A*",
        nodes: points.len(),
        checks,
        started,
    };
    Some(search.finish(world, config, path, &mut rng))
}

/// Both planners' paths.
#[derive(Clone, Debug)]
pub struct Plans {
    /// RRT-Connect's.
    pub rrt: PlannedPath,
    /// The roadmap's.
    pub prm: PlannedPath,
}

/// Plan with both planners; an error names the one that found no path.
pub fn run(config: &PlanConfig, seed: u64) -> Result<Plans, DemoError> {
    let world = World::new(config);
    for (name, q) in [("start", config.start), ("goal", config.goal)] {
        if world.collides(&q) {
            return Err(failure(
                "plan",
                format!("the {name} configuration {q:?} collides"),
            ));
        }
    }
    let rrt = rrt_connect(&world, config, seed).ok_or_else(|| {
        failure(
            "plan",
            format!(
                "RRT-Connect found no path in {} iterations",
                config.max_iterations
            ),
        )
    })?;
    let prm = prm(&world, config, seed).ok_or_else(|| {
        failure(
            "plan",
            format!(
                "the roadmap of {} samples does not connect start and goal",
                config.roadmap_samples
            ),
        )
    })?;
    Ok(Plans { rrt, prm })
}

/// The obstacle map of the configuration space on a `cells × cells` grid: the clearance
/// (m) where free, NaN where colliding.
pub fn obstacle_map(world: &World, cells: usize) -> Vec<f64> {
    let (origin, size) = world.joints.origin_and_size();
    let mut values = Vec::with_capacity(cells * cells);
    for row in 0..cells {
        for column in 0..cells {
            let q = origin
                + size.component_mul(&Vector2::new(
                    (column as f64 + 0.5) / cells as f64,
                    (row as f64 + 0.5) / cells as f64,
                ));
            values.push(if world.collides(&q) {
                f64::NAN
            } else {
                world.clearance(&q)
            });
        }
    }
    values
}

fn points(path: &[Vector2<f64>]) -> Vec<(f64, f64)> {
    path.iter().map(|q| (q[0], q[1])).collect()
}

/// `neurocan demo plan`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = PlanConfig::new(ctx.quick);
    let plans = run(&config, ctx.seed)?;
    let world = World::new(&config);
    let cells = if ctx.quick { 100 } else { 200 };
    let map = obstacle_map(&world, cells);
    let rrt_points = points(&plans.rrt.waypoints);
    let prm_points = points(&plans.prm.waypoints);
    let tip = |path: &[Vector2<f64>]| -> Vec<(f64, f64)> {
        densify(path, 0.01)
            .iter()
            .map(|q| {
                let x = world.arm.forward(q);
                (x[0], x[1])
            })
            .collect()
    };
    let rrt_tip = tip(&plans.rrt.waypoints);
    let prm_tip = tip(&plans.prm.waypoints);
    let poses: Vec<Vec<(f64, f64)>> = densify(&plans.rrt.waypoints, 0.25)
        .iter()
        .map(|q| world.arm.joints(q).iter().map(|p| (p[0], p[1])).collect())
        .collect();
    let mut workspace_lines = vec![
        Line {
            label: "RRT-Connect tip".into(),
            points: &rrt_tip,
            colour: 1,
            dots: false,
        },
        Line {
            label: "PRM tip".into(),
            points: &prm_tip,
            colour: 2,
            dots: false,
        },
    ];
    workspace_lines.extend(poses.iter().map(|p| Line {
        label: String::new(),
        points: p,
        colour: 0,
        dots: true,
    }));
    let file = "demo-plan-paths.png";
    plot::draw(
        &ctx.out_dir.join(file),
        &[
            Scene {
                title: "Configuration space: clearance and paths".into(),
                x_label: "q1 (rad)".into(),
                y_label: "q2 (rad)".into(),
                x: ARM.q1,
                y: ARM.q2,
                grid: Some(Grid {
                    x: ARM.q1,
                    y: ARM.q2,
                    columns: cells,
                    values: &map,
                    max: 0.3,
                    label: "clearance [m]".into(),
                }),
                discs: Vec::new(),
                lines: vec![
                    Line {
                        label: "RRT-Connect".into(),
                        points: &rrt_points,
                        colour: 1,
                        dots: true,
                    },
                    Line {
                        label: "PRM + A*".into(),
                        points: &prm_points,
                        colour: 2,
                        dots: true,
                    },
                ],
            },
            Scene {
                title: "Workspace: obstacles, tip paths, RRT poses".into(),
                x_label: "x (m)".into(),
                y_label: "y (m)".into(),
                x: (-0.35, 0.6),
                y: (-0.3, 0.6),
                grid: None,
                discs: config
                    .obstacles
                    .iter()
                    .map(|o| (o.centre[0], o.centre[1], o.radius))
                    .collect(),
                lines: workspace_lines,
            },
        ],
        640,
        600,
    )
    .map_err(|e| failure("plan: plot", e))?;
    let row = |p: &PlannedPath| {
        vec![
            p.planner.to_string(),
            format!("{:.1}", p.time.as_secs_f64() * 1e3),
            p.nodes.to_string(),
            p.collision_checks.to_string(),
            num(p.raw_length),
            num(p.length),
            num(p.tip_length),
            p.waypoints.len().to_string(),
        ]
    };
    let mut section = Section::new("Robot: motion planning");
    section
        .paragraph(format!(
            "The 2-link arm of the learned inverse kinematics among {} disc obstacles, each \
             link kept {} m clear; from q = ({:.2}, {:.2}) to ({:.2}, {:.2}) rad. Collision \
             checks every {} rad along an edge; RRT-Connect extends by {} rad; the roadmap has \
             {} samples joined to their {} nearest neighbours. Both paths are shortcut {} times \
             (seed {}). Planning times are wall-clock on this machine (printed, not tested).",
            config.obstacles.len(),
            config.margin,
            config.start[0],
            config.start[1],
            config.goal[0],
            config.goal[1],
            config.resolution,
            config.step,
            config.roadmap_samples,
            config.neighbours,
            config.shortcuts,
            ctx.seed
        ))
        .table(
            &[
                "planner",
                "time [ms]",
                "nodes",
                "collision checks",
                "C-space length before shortcuts [rad]",
                "after [rad]",
                "tip path [m]",
                "waypoints",
            ],
            &[row(&plans.rrt), row(&plans.prm)],
        )
        .figure(
            file,
            "Paths in configuration space (left) and in the workspace (right)",
        );
    Ok(section)
}
