//! The robot parts on the target: the firmware's movement-primitive rollouts and the
//! on-device adaptation of the differential inverse-kinematics net, as golden traces
//! (`neurocan_firmware::robot::trace`), and their instruction counts.
//!
//! - `## golden robot-dmp-discrete`, `robot-dmp-rhythmic`: the primitives of
//!   `golden/robot-dmp-*.ncan` through the trace scenarios (hold, goal change);
//! - `## golden robot-adaptation`: the net of `golden/robot-adaptive-ik.ncan` driving the
//!   3-link arm with the 10 % longer link for two laps, adapting after every move;
//! - `## report robot-instructions`: instructions per primitive step, per adaptation step
//!   (one back-propagation step of the 7-20-3 net), per command (one forward pass) and per
//!   whole move (command, the arm's soft-float `f64` kinematics, adaptation).
//!
//! The host test `tests/tests/robot_twin.rs` runs the same functions on x86-64 against the
//! same golden files.

use core::hint::black_box;

use nalgebra::{SVector, Vector2, Vector3};
use neurocan_firmware::nn::Mlp;
use neurocan_firmware::robot::differential_ik::DifferentialIk;
use neurocan_firmware::robot::dmp::MovementPrimitive;
use neurocan_firmware::robot::trace::{
    self, AdaptationHeader, DmpHeader, DmpScenario, ADAPTATION, ADAPTIVE_HIDDEN, DISCRETE_KERNELS,
    DOFS, FEEDBACK, RHYTHMIC_KERNELS, RHYTHMIC_START,
};
use neurocan_shared::kinematics::planar::ThreeLink;
use neurocan_shared::model::movement_primitive::MovementPrimitiveError;
use neurocan_shared::model::{self, DecodeError};

use crate::console::Console;
use crate::icount::InstructionCounter;
use crate::outln;

/// The golden primitives (host: `neurocan_host::robot::dmp::golden_files`).
static DMP_DISCRETE: &[u8] = include_bytes!("../golden/robot-dmp-discrete.ncan");
static DMP_RHYTHMIC: &[u8] = include_bytes!("../golden/robot-dmp-rhythmic.ncan");
/// The trained differential net (host: `neurocan_host::robot::adaptive_ik`).
static ADAPTIVE_NET: &[u8] = include_bytes!("../golden/robot-adaptive-ik.ncan");

/// The differential net's type.
type Differential = DifferentialIk<ADAPTIVE_HIDDEN>;

fn primitive<const N: usize>(
    console: &mut Console,
    name: &str,
    bytes: &[u8],
) -> Option<MovementPrimitive<DOFS, N>> {
    let built = model::decode(bytes)
        .map_err(MovementPrimitiveError::from)
        .and_then(|view| MovementPrimitive::<DOFS, N>::from_model(&view));
    match built {
        Ok(p) => Some(p),
        Err(e) => {
            outln!(console, "## report error-{name}\n{e}");
            console.fail();
            None
        }
    }
}

fn differential(console: &mut Console) -> Option<Differential> {
    let built = model::decode(ADAPTIVE_NET)
        .and_then(|view| Mlp::from_model(&view).map_err(DecodeError::from));
    match built {
        Ok(net) => Some(DifferentialIk::new(net, ADAPTATION)),
        Err(e) => {
            outln!(console, "## report error-robot-adaptation\n{e}");
            console.fail();
            None
        }
    }
}

fn dmp_trace<const N: usize>(
    console: &mut Console,
    primitive: &MovementPrimitive<DOFS, N>,
    scenario: &DmpScenario,
) {
    outln!(console, "## golden robot-{}", scenario.name);
    outln!(
        console,
        "{}",
        DmpHeader {
            scenario,
            model_crc: primitive.model_crc(),
        }
    );
    trace::run_dmp(primitive, scenario, |row| outln!(console, "{row}"));
}

fn count_dmp<const N: usize>(
    console: &mut Console,
    counter: &mut InstructionCounter,
    name: &str,
    primitive: &MovementPrimitive<DOFS, N>,
    start: [f32; DOFS],
) {
    let mut state = primitive.start_at(SVector::from(start));
    let measured = SVector::from(start);
    match counter.measure(200, || {
        primitive.step(black_box(&mut state), &FEEDBACK, Some(black_box(&measured)))
    }) {
        Ok(n) => outln!(
            console,
            "dmp step ({name}, {DOFS} dof, {N} kernels, phase stopping and goal filter on): \
             {n} instructions"
        ),
        Err(e) => {
            outln!(console, "dmp step ({name}): no count ({e})");
            console.fail();
        }
    }
}

fn count_adaptation(console: &mut Console, counter: &mut InstructionCounter, ik: &Differential) {
    let q = Vector3::new(-0.47f32, 1.76, -0.67);
    let tip = Vector2::new(0.45f32, 0.17);
    let target = Vector2::new(0.455f32, 0.18);
    let command = ik.command(&q, &tip, &target);
    let counts = (
        counter.measure(200, || ik.command(black_box(&q), black_box(&tip), &target)),
        {
            let mut learner = ik.clone();
            counter.measure(200, || {
                learner.adapt(black_box(&q), &tip, black_box(&target), &command)
            })
        },
    );
    let [l1, l2, l3] = trace::CHANGED_LINKS;
    let arm = ThreeLink::new(l1, l2, l3);
    let start = trace::track_start();
    let whole = match (arm, start) {
        (Ok(arm), Ok(start)) => {
            let mut learner = ik.clone();
            counter.measure(50, || {
                neurocan_firmware::robot::differential_ik::track(
                    &mut learner,
                    &arm,
                    &trace::TRACK_PATH,
                    black_box(start),
                    1,
                    true,
                    |_| {},
                )
            })
        }
        _ => {
            outln!(
                console,
                "adaptation: the scenario's arm or start is refused"
            );
            console.fail();
            return;
        }
    };
    match (counts, whole) {
        ((Ok(command), Ok(adapt)), Ok(whole)) => {
            outln!(
                console,
                "differential IK command (Mlp<7,{ADAPTIVE_HIDDEN},3> forward, exact kernel): \
                 {command} instructions"
            );
            outln!(
                console,
                "adaptation step (one back-propagation step of Mlp<7,{ADAPTIVE_HIDDEN},3>, \
                 all layers): {adapt} instructions"
            );
            outln!(
                console,
                "adaptive move (command + simulated arm, soft-float f64 kinematics + \
                 adaptation step): {whole} instructions"
            );
        }
        _ => {
            outln!(console, "adaptation: no count");
            console.fail();
        }
    }
}

/// Every robot section; one call from `main`.
pub fn run(console: &mut Console, counter: &mut InstructionCounter) {
    let discrete = primitive::<DISCRETE_KERNELS>(console, "robot-dmp-discrete", DMP_DISCRETE);
    let rhythmic = primitive::<RHYTHMIC_KERNELS>(console, "robot-dmp-rhythmic", DMP_RHYTHMIC);
    if let Some(p) = &discrete {
        dmp_trace(console, p, &trace::discrete_scenario(p.offset().into()));
    }
    if let Some(p) = &rhythmic {
        dmp_trace(console, p, &trace::rhythmic_scenario(RHYTHMIC_START));
    }
    let ik = differential(console);
    if let Some(ik) = &ik {
        let mut learner = ik.clone();
        outln!(console, "## golden robot-adaptation");
        outln!(console, "{}", AdaptationHeader::of(&learner));
        if let Err(e) = trace::adaptation(&mut learner, |row| outln!(console, "{row}")) {
            outln!(console, "adaptation scenario refused: {e}");
            console.fail();
        }
    }
    outln!(console, "## report robot-instructions");
    outln!(
        console,
        "method: as in [instructions]; a primitive step, a command and an adaptation step \
         repeated 200 times, a whole move 50 times, each divided by its repeats"
    );
    if let Some(p) = &discrete {
        count_dmp(console, counter, "discrete", p, p.offset().into());
    }
    if let Some(p) = &rhythmic {
        count_dmp(console, counter, "rhythmic", p, RHYTHMIC_START);
    }
    if let Some(ik) = &ik {
        count_adaptation(console, counter, ik);
    }
}
