//! The NeuroCAN firmware on an emulated Cortex-M4F (QEMU `mps2-an386`).
//!
//! `cargo xtask qemu` builds and runs this image and splits what it prints into sections
//! (`## golden NAME` are compared with `golden/NAME.txt`, `## report NAME` are measurements):
//!
//! - `vectors`: H1's golden vectors (`tests/golden/*.vectors`, embedded at build time) run
//!   through the firmware `Mlp` on the target with the exact kernel and the default
//!   (`Minimax`) one, and compared bit for bit *on the target* with the host's outputs; the
//!   section holds the pass/fail counts, and any mismatch fails the run.
//! - `twin-pd`, `twin-lqr`, `twin-nctc`, `twin-nctc-linear`: the closed loop of
//!   `firmware::twin` with the factory controllers on the target, one row per control period
//!   in IEEE bit patterns; the host test `tests/tests/twin.rs` runs the same code on x86-64
//!   against the same golden files.
//! - `trained-LAW-EXPERIMENT` (`## compare`, see [`trained`]): the controllers of a
//!   `neurocan train` run, compared with `neurocan twin`'s host run of the same files.
//! - `instructions`: instructions per forward pass, per control step and per node poll
//!   (sensor frame in, actuator frame out, on the in-memory bus of [`bus`], and as SLCAN
//!   lines through the node image's adapter); see [`icount`] for the method and its limits.
//! - `family` (golden and report): the lecture's network family, see [`family`].
//!
//! The image exits with status 1 if any check on the target failed, if a line could not be
//! printed, or on a panic (which the firmware rules say cannot happen on any input).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

mod bus;
mod family;
mod icount;
mod robot;
mod trained;

use neurocan_qemu::{console, outln};

use core::hint::black_box;

use cortex_m_rt::entry;
use nalgebra::SVector;
use neurocan_firmware::control::{Controller, Lqr, Nctc, Pd, PendulumState, Reference};
use neurocan_firmware::nn::{Exact, Fast, Kernel, Minimax, Mlp, Rational};
use neurocan_firmware::node::{Node, NodeConfig};
use neurocan_firmware::slcan::SlcanAdapter;
use neurocan_firmware::twin::{self, Header, Scenario};
use neurocan_shared::can::{isotp, slcan};
use neurocan_shared::can::{
    ActuatorCommand, ControllerId, IsoTpBytes, Message, ModeCommand, ModelRole, NodeId, NodeMode,
    SensorState, TransferControl,
};
use neurocan_shared::golden::{GoldenVectors, KernelId};
use neurocan_shared::model;
use neurocan_shared::plant::{FurutaPendulum, Integrator};

use console::Console;
use icount::InstructionCounter;

/// A state inside every net's training envelope, for the instruction counts.
const COUNT_STATE: PendulumState = PendulumState {
    alpha: 0.05,
    beta: 0.02,
    alpha_rate: -0.1,
    beta_rate: 0.05,
};

/// The identifier-sized golden net and its vectors (H1's files, embedded at build time).
static MLP_5_40_2: &[u8] = include_bytes!("../../../tests/golden/mlp_5_40_2.ncan");
static VECTORS_5_40_2: &[u8] = include_bytes!("../../../tests/golden/mlp_5_40_2.vectors");
/// The controller-sized golden net and its vectors.
static MLP_5_20_1: &[u8] = include_bytes!("../../../tests/golden/mlp_5_20_1.ncan");
static VECTORS_5_20_1: &[u8] = include_bytes!("../../../tests/golden/mlp_5_20_1.vectors");
/// The same inputs through the default (`Minimax`) kernel.
static VECTORS_5_40_2_MINIMAX: &[u8] =
    include_bytes!("../../../tests/golden/mlp_5_40_2_minimax.vectors");
static VECTORS_5_20_1_MINIMAX: &[u8] =
    include_bytes!("../../../tests/golden/mlp_5_20_1_minimax.vectors");

/// NCTC nets from the twin plant's linearisation (written by the host test
/// `tests/tests/twin.rs::linear_nets_are_current`).
static NCTC_N_U: &[u8] = include_bytes!("../golden/nctc-n_u.ncan");
static NCTC_N_CR: &[u8] = include_bytes!("../golden/nctc-n_cr.ncan");

/// Printed mismatches per net at most (the count covers all of them).
const SHOWN_MISMATCHES: usize = 8;

/// Build `Mlp<I, H, O>` from `model_bytes`, run every golden vector through it with kernel
/// `K` (the one the vectors were made with, `kernel`; a file of another kernel fails) and
/// compare the output bits on the target. Prints one summary line (and the first
/// mismatches); returns the net if it built.
fn check_vectors<K: Kernel, const I: usize, const H: usize, const O: usize>(
    console: &mut Console,
    name: &str,
    kernel: KernelId,
    model_bytes: &[u8],
    vector_bytes: &[u8],
) -> Option<Mlp<I, H, O>> {
    let mlp = match model::decode(model_bytes) {
        Ok(view) => match Mlp::<I, H, O>::from_model(&view) {
            Ok(mlp) => mlp,
            Err(e) => {
                outln!(console, "{name}: model refused: {e}");
                console.fail();
                return None;
            }
        },
        Err(e) => {
            outln!(console, "{name}: model does not decode: {e}");
            console.fail();
            return None;
        }
    };
    let golden = match GoldenVectors::parse(vector_bytes) {
        Ok(golden) => golden,
        Err(e) => {
            outln!(console, "{name}: vectors do not parse: {e}");
            console.fail();
            return Some(mlp);
        }
    };
    if golden.kernel() != kernel {
        outln!(
            console,
            "{name}: vectors are for the {} kernel, not {}",
            golden.kernel().name(),
            kernel.name()
        );
        console.fail();
        return Some(mlp);
    }
    if golden.model_crc() != mlp.model_crc() {
        outln!(
            console,
            "{name}: vectors are for model CRC {:08x}, the model is {:08x}",
            golden.model_crc(),
            mlp.model_crc()
        );
        console.fail();
        return Some(mlp);
    }
    let records = match golden.records::<I, O>() {
        Ok(records) => records,
        Err(e) => {
            outln!(console, "{name}: {e}");
            console.fail();
            return Some(mlp);
        }
    };
    let (mut vectors, mut outputs, mut identical, mut shown) = (0usize, 0usize, 0usize, 0usize);
    for (index, record) in records.enumerate() {
        let y: [f32; O] = mlp
            .forward_with::<K>(&SVector::from(record.inputs))
            .output
            .into();
        vectors += 1;
        for (k, (got, want)) in y.iter().zip(record.output_bits.iter()).enumerate() {
            outputs += 1;
            if got.to_bits() == *want {
                identical += 1;
            } else if shown < SHOWN_MISMATCHES {
                shown += 1;
                outln!(
                    console,
                    "{name}: vector {index} output {k}: expected {want:08x}, got {:08x}",
                    got.to_bits()
                );
            }
        }
    }
    let differ = outputs - identical;
    outln!(
        console,
        "{name}: model crc {:08x}, kernel {}, {vectors} vectors, {outputs} outputs: \
         {identical} bit-identical, {differ} differ",
        mlp.model_crc(),
        golden.kernel().name()
    );
    if differ > 0 || vectors != golden.len() || vectors == 0 {
        console.fail();
    }
    Some(mlp)
}

/// Print one closed-loop trace as a golden section.
fn trace<C: Controller>(
    console: &mut Console,
    plant: &FurutaPendulum,
    controller: &mut C,
    scenario: &Scenario,
) {
    outln!(console, "## golden twin-{}", scenario.name);
    outln!(console, "{}", Header(scenario));
    if twin::run(plant, &Integrator::DEFAULT, controller, scenario, |row| {
        outln!(console, "{row}");
    })
    .is_err()
    {
        console.fail();
    }
}

/// Print the instructions of one control step of `controller`.
fn count_step<C: Controller>(
    console: &mut Console,
    counter: &mut InstructionCounter,
    name: &str,
    controller: &mut C,
) {
    let reference = Reference::default();
    match counter.measure(1000, || {
        controller.step(black_box(&COUNT_STATE), black_box(&reference))
    }) {
        Ok(n) => outln!(
            console,
            "{name} control step: {n} instructions (at 168 MHz and one cycle per instruction, \
             {} us; the issue's target is 20 us)",
            Ratio(n.centi, 168 * 100)
        ),
        Err(e) => {
            outln!(console, "{name} control step: no count ({e})");
            console.fail();
        }
    }
}

/// No activation: a forward pass with it costs what is not the activations (multiply-adds,
/// loads, normalisation), so `forward(K) - forward(Identity)` is the activations' cost in
/// place.
struct Identity;

impl Kernel for Identity {
    fn tanh(x: f32) -> f32 {
        x
    }
    fn sigmoid(x: f32) -> f32 {
        x
    }
    fn exp(x: f32) -> f32 {
        x
    }
}

/// Print the instructions of one pass of `mlp` with kernel `K` (`predict_with`: the outputs,
/// what the controllers run), split into the linear part and the activations, against the
/// issue's target of 1.5 x (multiply-adds + activation cost), i.e. one instruction per
/// multiply-add plus what the activations cost; and `forward_with`, which also stores the
/// hidden activations.
fn count_forward<K: Kernel, const I: usize, const H: usize, const O: usize>(
    console: &mut Console,
    counter: &mut InstructionCounter,
    name: &str,
    kernel: &str,
    mlp: &Mlp<I, H, O>,
    x: &SVector<f32, I>,
) {
    const REPEATS: u32 = 200;
    let full = counter.measure(REPEATS, || mlp.predict_with::<K>(black_box(x)));
    let linear = counter.measure(REPEATS, || mlp.predict_with::<Identity>(black_box(x)));
    let stored = counter.measure(REPEATS, || mlp.forward_with::<K>(black_box(x)));
    let (full, linear, stored) = match (full, linear, stored) {
        (Ok(full), Ok(linear), Ok(stored)) => (full, linear, stored),
        (Err(e), _, _) | (_, Err(e), _) | (_, _, Err(e)) => {
            outln!(console, "{name} forward ({kernel}): no count ({e})");
            console.fail();
            return;
        }
    };
    let macs = Mlp::<I, H, O>::MULTIPLY_ADDS as u64;
    let activations = full.centi.saturating_sub(linear.centi);
    let ideal = macs * 100 + activations;
    outln!(
        console,
        "{name} forward ({kernel} kernel): {full} instructions = linear part {linear} \
         ({macs} multiply-adds, {} per multiply-add) + {H} activations {} ({} each); \
         ratio to multiply-adds + activations: {}; {stored} with the hidden activations \
         stored (forward_with)",
        Ratio(linear.centi, macs * 100),
        icount::Instructions { centi: activations },
        icount::Instructions {
            centi: activations / H as u64
        },
        Ratio(full.centi, ideal)
    );
}

/// Instructions of one `tanh` of kernel `K`, averaged over inputs across a hidden layer's range.
fn count_tanh<K: Kernel>(console: &mut Console, counter: &mut InstructionCounter, kernel: &str) {
    const INPUTS: [f32; 8] = [-2.5, -1.2, -0.6, -0.1, 0.05, 0.4, 0.9, 1.7];
    match counter.measure(100, || {
        let mut acc = 0.0f32;
        for x in INPUTS {
            acc += K::tanh(black_box(x));
        }
        acc
    }) {
        Ok(n) => {
            // Subtract nothing for the loop and the sum: a hidden layer pays those too.
            let per_call = icount::Instructions {
                centi: n.centi / INPUTS.len() as u64,
            };
            outln!(
                console,
                "tanh ({kernel} kernel, alone): {per_call} instructions per call"
            );
        }
        Err(e) => {
            outln!(console, "tanh ({kernel}): no count ({e})");
            console.fail();
        }
    }
}

/// The firmware node on the in-memory bus.
type LoopNode = Node<bus::LoopbackCan, bus::StillClock>;

/// Hand `message` to the node and let it poll once; false if it does not encode.
fn deliver(node: &mut LoopNode, id: NodeId, message: Message) -> bool {
    match message.encode::<bus::CanFrame>(id) {
        Ok(frame) => {
            node.can_mut().pending = Some(frame);
            node.poll();
            true
        }
        Err(_) => false,
    }
}

/// Upload `file` into the node for `role` as the host does (begin, ISO-TP data following
/// the node's flow control); true if every frame went out and the node staged the net.
fn upload(node: &mut LoopNode, id: NodeId, role: ModelRole, file: &[u8]) -> bool {
    let (Ok(length), Some(crc)) = (
        u16::try_from(file.len()),
        file.len().checked_sub(4).and_then(|at| file.get(at..)),
    ) else {
        return false;
    };
    let mut crc_bytes = [0u8; 4];
    for (dst, src) in crc_bytes.iter_mut().zip(crc) {
        *dst = *src;
    }
    let begin = TransferControl::Begin {
        role,
        length,
        file_crc: u32::from_le_bytes(crc_bytes),
    };
    if !deliver(node, id, Message::TransferControl(begin)) {
        return false;
    }
    let Ok((mut sender, first)) = isotp::Sender::new(file, node.config().isotp, 0) else {
        return false;
    };
    let mut next = Some(first);
    // Bounded: a 5-20-1 file is well under 200 frames.
    for _ in 0..1000 {
        if let Some(data) = next.take() {
            let frame = IsoTpBytes { len: 8, data };
            if !deliver(node, id, Message::IsoTpData(frame)) {
                return false;
            }
        }
        for sent in node.can_mut().take_sent() {
            if let Ok((_, Message::IsoTpFlow(flow))) = Message::decode_frame(&sent) {
                if sender.on_frame(flow.as_slice(), 0).is_err() {
                    return false;
                }
            }
        }
        if sender.is_done() {
            return node.staged(role);
        }
        match sender.poll(0) {
            Ok(frame) => next = frame,
            Err(_) => return false,
        }
    }
    false
}

/// Count one sensor frame in, one control step, one actuator frame out through the firmware
/// node, with PD and then with NCTC (its nets uploaded over the in-memory bus first).
fn count_node(console: &mut Console, counter: &mut InstructionCounter) {
    let Some(id) = NodeId::new(1) else {
        return;
    };
    let Ok(mut node) = LoopNode::new(
        bus::LoopbackCan::default(),
        bus::StillClock,
        NodeConfig::new(id),
    ) else {
        outln!(console, "node: configuration refused");
        console.fail();
        return;
    };
    // Two frames with different sequence numbers, alternated: a repeated frame is answered
    // without a control step (a resend), which is not what is counted here.
    let frame = |seq| {
        Message::Sensor(SensorState {
            alpha: COUNT_STATE.alpha,
            beta: COUNT_STATE.beta,
            alpha_rate: COUNT_STATE.alpha_rate,
            beta_rate: COUNT_STATE.beta_rate,
            seq,
        })
        .encode::<bus::CanFrame>(id)
    };
    let (Ok(even), Ok(odd)) = (frame(0), frame(1)) else {
        outln!(console, "node: sensor frame does not encode");
        console.fail();
        return;
    };
    let uploaded = upload(&mut node, id, ModelRole::InverseDynamics, NCTC_N_U)
        && upload(&mut node, id, ModelRole::ComputedReference, NCTC_N_CR)
        && deliver(
            &mut node,
            id,
            Message::TransferControl(TransferControl::Commit),
        );
    if !uploaded || node.active_crc(ModelRole::InverseDynamics).is_none() {
        outln!(
            console,
            "node: the NCTC nets did not upload over the in-memory bus"
        );
        console.fail();
        return;
    }
    for controller in [ControllerId::Pd, ControllerId::Nctc] {
        for command in [ModeCommand::Arm, ModeCommand::Run(controller)] {
            deliver(&mut node, id, Message::Mode(command));
        }
        let before = node.can_mut().transmitted;
        let before_duplicates = node.duplicate_sensor_frames();
        let mut flip = false;
        let count = counter.measure(1000, || {
            flip = !flip;
            node.can_mut().pending = Some(if flip { odd } else { even });
            node.poll();
        });
        let stepped = node.duplicate_sensor_frames() == before_duplicates;
        let _ = node.can_mut().take_sent();
        let answered = node.can_mut().transmitted.wrapping_sub(before);
        let running = node.mode() == NodeMode::Running && node.controller() == controller;
        let fallback = node.last_output().flags.fallback;
        match count {
            Ok(n) if running && stepped && answered == 1000 && !fallback => outln!(
                console,
                "node ({controller:?}): sensor frame -> control step -> actuator frame: \
                 {n} instructions per poll ({} us at 168 MHz, one cycle per instruction)",
                Ratio(n.centi, 168 * 100)
            ),
            Ok(_) => {
                outln!(
                    console,
                    "node ({controller:?}): not running it, fell back, answered resends, or \
                     not answering ({answered} of 1000 answered)"
                );
                console.fail();
            }
            Err(e) => {
                outln!(console, "node: no count ({e})");
                console.fail();
            }
        }
    }
    // Where a poll's instructions go besides the control step.
    let parts = [
        (
            "poll without a frame (timers only)",
            counter.measure(1000, || node.poll()),
        ),
        (
            "sensor frame decode (Message::decode_frame)",
            counter.measure(1000, || Message::decode_frame(black_box(&even)).is_ok()),
        ),
        (
            "actuator frame encode (Message::encode)",
            counter.measure(1000, || {
                Message::Actuator(black_box(ActuatorCommand {
                    torque: 1.25,
                    seq: 3,
                    ..ActuatorCommand::default()
                }))
                .encode::<bus::CanFrame>(id)
                .is_ok()
            }),
        ),
    ];
    for (what, count) in parts {
        match count {
            Ok(n) => outln!(console, "node part: {what}: {n} instructions"),
            Err(e) => {
                outln!(console, "node part: {what}: no count ({e})");
                console.fail();
            }
        }
    }
}

/// The node on the SLCAN adapter over an in-memory serial port.
type SerialNode = Node<SlcanAdapter<bus::MemorySerial>, bus::StillClock>;

/// Count one sensor line in, one PD step, one actuator line out through the node on the
/// SLCAN adapter (the node image's driver): what SLCAN adds to the in-memory bus's poll.
fn count_node_slcan(console: &mut Console, counter: &mut InstructionCounter) {
    let Some(id) = NodeId::new(1) else {
        return;
    };
    let Ok(mut node) = SerialNode::new(
        SlcanAdapter::new(bus::MemorySerial::default(), 1),
        bus::StillClock,
        NodeConfig::new(id),
    ) else {
        outln!(console, "node on SLCAN: configuration refused");
        console.fail();
        return;
    };
    let line = |message: Message| -> Option<slcan::Encoded> {
        let frame: neurocan_shared::can::RawFrame = message.encode(id).ok()?;
        slcan::encode_frame(&frame).ok()
    };
    let sensor = |seq| {
        line(Message::Sensor(SensorState {
            alpha: COUNT_STATE.alpha,
            beta: COUNT_STATE.beta,
            alpha_rate: COUNT_STATE.alpha_rate,
            beta_rate: COUNT_STATE.beta_rate,
            seq,
        }))
    };
    let (Some(even), Some(odd), Some(arm), Some(run)) = (
        sensor(0),
        sensor(1),
        line(Message::Mode(ModeCommand::Arm)),
        line(Message::Mode(ModeCommand::Run(ControllerId::Pd))),
    ) else {
        outln!(console, "node on SLCAN: a line does not encode");
        console.fail();
        return;
    };
    for set_up in [&b"O\r"[..], &arm, &run] {
        node.can_mut().serial_mut().feed(set_up);
        node.poll();
    }
    let before = node.can_mut().stats();
    let before_duplicates = node.duplicate_sensor_frames();
    let mut flip = false;
    let count = counter.measure(1000, || {
        flip = !flip;
        node.can_mut()
            .serial_mut()
            .feed(if flip { &odd } else { &even });
        node.poll();
    });
    let after = node.can_mut().stats();
    let taken = after.frames_in.wrapping_sub(before.frames_in);
    let answered = after.frames_out.wrapping_sub(before.frames_out);
    let stepped = node.duplicate_sensor_frames() == before_duplicates;
    let running = node.mode() == NodeMode::Running && node.controller() == ControllerId::Pd;
    match count {
        Ok(n) if running && stepped && taken == 1000 && answered == 1000 => outln!(
            console,
            "node (Pd) on the SLCAN adapter: sensor line -> control step -> actuator line: \
             {n} instructions per poll ({} us at 168 MHz, one cycle per instruction)",
            Ratio(n.centi, 168 * 100)
        ),
        Ok(_) => {
            outln!(
                console,
                "node on SLCAN: not running PD, answered resends, or not answering ({taken} \
                 lines taken, {answered} answered of 1000)"
            );
            console.fail();
        }
        Err(e) => {
            outln!(console, "node on SLCAN: no count ({e})");
            console.fail();
        }
    }
}

/// `a / b` with two decimals.
struct Ratio(u64, u64);

impl core::fmt::Display for Ratio {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.1 == 0 {
            return f.write_str("n/a");
        }
        let centi = self.0 * 100 / self.1;
        write!(f, "{}.{:02}", centi / 100, centi % 100)
    }
}

#[entry]
fn main() -> ! {
    let mut console = Console::open();
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        outln!(console, "## report error\ncore peripherals already taken");
        console.fail();
        console.finish()
    };
    let mut counter = InstructionCounter::new(peripherals.SYST);
    let (plant, mut pd, mut lqr) = match (
        FurutaPendulum::new(twin::PLANT),
        Pd::new(twin::PD),
        Lqr::new(twin::LQR),
    ) {
        (Ok(plant), Ok(pd), Ok(lqr)) => (plant, pd, lqr),
        _ => {
            outln!(
                console,
                "## report error\nplant or controller configuration refused"
            );
            console.fail();
            console.finish()
        }
    };

    outln!(console, "## golden vectors");
    let exact = KernelId::Exact;
    let identifier = check_vectors::<Exact, 5, 40, 2>(
        &mut console,
        "mlp_5_40_2",
        exact,
        MLP_5_40_2,
        VECTORS_5_40_2,
    );
    let inverse = check_vectors::<Exact, 5, 20, 1>(
        &mut console,
        "mlp_5_20_1",
        exact,
        MLP_5_20_1,
        VECTORS_5_20_1,
    );
    let minimax = KernelId::Minimax;
    check_vectors::<Minimax, 5, 40, 2>(
        &mut console,
        "mlp_5_40_2_minimax",
        minimax,
        MLP_5_40_2,
        VECTORS_5_40_2_MINIMAX,
    );
    check_vectors::<Minimax, 5, 20, 1>(
        &mut console,
        "mlp_5_20_1_minimax",
        minimax,
        MLP_5_20_1,
        VECTORS_5_20_1_MINIMAX,
    );

    trace(&mut console, &plant, &mut pd, &twin::tilt("pd"));
    trace(&mut console, &plant, &mut lqr, &twin::tilt("lqr"));
    let mut nctc: Option<Nctc> = match twin::nctc_from_models(MLP_5_20_1, MLP_5_20_1) {
        Ok(nctc) => Some(nctc),
        Err(e) => {
            outln!(console, "## report error\n{e}");
            console.fail();
            None
        }
    };
    if let Some(nctc) = &mut nctc {
        trace(&mut console, &plant, nctc, &twin::tilt("nctc"));
    }
    match twin::nctc_from_models(NCTC_N_CR, NCTC_N_U) {
        Ok(mut linear) => trace(
            &mut console,
            &plant,
            &mut linear,
            &twin::tilt("nctc-linear"),
        ),
        Err(e) => {
            outln!(console, "## report error-linear\n{e}");
            console.fail();
        }
    }

    trained::run(&mut console);

    outln!(console, "## report instructions");
    outln!(
        console,
        "method: -icount shift=0, SysTick at 40 instructions per tick, loop overhead removed; \
         instructions, not cycles"
    );
    count_tanh::<Minimax>(&mut console, &mut counter, "minimax");
    count_tanh::<Exact>(&mut console, &mut counter, "exact");
    count_tanh::<Fast>(&mut console, &mut counter, "fast");
    count_tanh::<Rational>(&mut console, &mut counter, "rational");
    let x = SVector::<f32, 5>::from([0.5, 0.05, 0.02, -0.1, 0.05]);
    if let Some(mlp) = &identifier {
        count_forward::<Minimax, 5, 40, 2>(
            &mut console,
            &mut counter,
            "Mlp<5,40,2>",
            "minimax",
            mlp,
            &x,
        );
        count_forward::<Exact, 5, 40, 2>(
            &mut console,
            &mut counter,
            "Mlp<5,40,2>",
            "exact",
            mlp,
            &x,
        );
        count_forward::<Fast, 5, 40, 2>(&mut console, &mut counter, "Mlp<5,40,2>", "fast", mlp, &x);
    }
    if let Some(mlp) = &inverse {
        count_forward::<Minimax, 5, 20, 1>(
            &mut console,
            &mut counter,
            "Mlp<5,20,1>",
            "minimax",
            mlp,
            &x,
        );
        count_forward::<Exact, 5, 20, 1>(
            &mut console,
            &mut counter,
            "Mlp<5,20,1>",
            "exact",
            mlp,
            &x,
        );
        count_forward::<Fast, 5, 20, 1>(&mut console, &mut counter, "Mlp<5,20,1>", "fast", mlp, &x);
        count_forward::<Rational, 5, 20, 1>(
            &mut console,
            &mut counter,
            "Mlp<5,20,1>",
            "rational",
            mlp,
            &x,
        );
    }
    count_step(&mut console, &mut counter, "pd", &mut pd);
    count_step(&mut console, &mut counter, "lqr", &mut lqr);
    if let Some(nctc) = &mut nctc {
        count_step(
            &mut console,
            &mut counter,
            "nctc (two Mlp<5,20,1>, minimax kernel)",
            nctc,
        );
    }
    count_node(&mut console, &mut counter);
    count_node_slcan(&mut console, &mut counter);
    let x = twin::tilt("count").initial;
    match counter.measure(20, || {
        Integrator::DEFAULT.step(&plant, black_box(&x), black_box(0.5))
    }) {
        Ok(n) => outln!(
            console,
            "plant sample (10 RK4 steps, soft-float f64): {n} instructions"
        ),
        Err(e) => {
            outln!(console, "plant sample: no count ({e})");
            console.fail();
        }
    }
    robot::run(&mut console, &mut counter);
    family::run(&mut console, &mut counter);
    console.finish()
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    let mut console = Console::open();
    outln!(console, "## report panic\n{info}");
    console.fail();
    console.finish()
}
