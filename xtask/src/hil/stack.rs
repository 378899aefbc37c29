//! The vcan boot's scenarios on the kernel's own CAN stack beyond raw sockets: ISO-TP with
//! the kernel's `can-isotp` both ways, bus load with `cangen` while the real-time loop runs,
//! and four nodes on one bus. `xtask/guest/init` runs them; [`judge`] checks them.
//!
//! - **isotp**: the kernel sends: `neurocan upload --payload-hex` sends only the begin
//!   command and writes the ISO-TP payload (the file itself: the begin command carries role,
//!   length and CRC), `isotpsend` carries it; the node must answer the data with "ok" for the
//!   file's length, show it staged, take the commit and report its CRC as active, and the
//!   kernel must have framed it as ISO-TP does ([`super::isotp_data_frames`] data frames,
//!   eight bytes each). The kernel receives: the node replies only with single frames
//!   (transfer status, telemetry) and flow control, so there is no multi-frame reply to
//!   decode; instead `isotpsniffer` (the kernel's receiver in listen mode: `isotprecv` would
//!   send flow control of its own beside the node's) must decode neurocan's own upload of
//!   `n_u.ncan` to exactly the file's bytes.
//! - **bus-load**: [`LOADS`] of a 500 kbit/s bus. vcan has no bit rate, so the load is a
//!   frame rate: `load × 500 000 / bits`, where bits is the exact length on the wire of the
//!   one frame `cangen` sends ([`LOAD_ID`], [`LOAD_DATA`]; [`frame_bits_exact`]: stuff bits
//!   and the 3-bit intermission included). Checked: cangen applied at least half the target
//!   (the achieved load is printed; where cangen ran without gaps in most chunks and still fell short, the
//!   emulated core is the limit, and that is a loud `WARN`, repeated at the end of the run,
//!   instead of a failure: the figures then say at which load they were taken); the node saw the load
//!   (its unknown-id counter rose by at least half the frames sent, and by no more; the
//!   frames its socket dropped are printed); no period of the 100 Hz
//!   loop ran on a watchdog frame; every torque finite; and the pendulum stays up if it
//!   did in the unloaded real-time run. Printed: latency p50/p99/max, deadline misses.
//! - **four-nodes**: fw-sim nodes 1-4 ([`four_nodes`]), each with its own controller and
//!   plant, all four in lockstep at once (checked: the plants' own run times add up to more
//!   than the wall time of the four): every node's torques must equal the in-process run of
//!   the same files, bit for bit (the closed-loop scenario's comparison).
use std::collections::HashMap;
use std::fmt::Write as _;

use super::{
    check_torques, crc_of, fields_of, isotp_data_frames, number, Logged, Report, Trained, BIT_RATE,
};

/// The bus loads, in percent of [`BIT_RATE`].
pub const LOADS: [u32; 2] = [50, 80];
/// The id of the load frames: no node's (kind 0x70 is no NeuroCAN message), and behind
/// every NeuroCAN id (at most 0x0CF) in arbitration.
pub const LOAD_ID: u16 = 0x700;
/// The data of the load frames.
pub const LOAD_DATA: [u8; 8] = [0x01, 0x23, 0x45, 0x67, 0x89, 0xAB, 0xCD, 0xEF];
/// Frames per `cangen` burst: the guest's sleeps overshoot by about a millisecond, so
/// frames go in bursts with a correspondingly longer gap.
pub const LOAD_BURST: u32 = 25;

/// Bits on the wire of a classic data frame with an 11-bit `id` and `data` (at most eight
/// bytes): start of frame to the CRC with their stuff bits, then CRC delimiter, ACK slot and
/// delimiter, end of frame and the 3-bit intermission.
pub fn frame_bits_exact(id: u16, data: &[u8]) -> usize {
    let mut bits = vec![false];
    let push = |bits: &mut Vec<bool>, value: u32, width: u32| {
        bits.extend((0..width).rev().map(|k| value >> k & 1 == 1));
    };
    push(&mut bits, u32::from(id & 0x7FF), 11);
    // RTR, IDE, r0: dominant.
    push(&mut bits, 0, 3);
    push(&mut bits, data.len().min(8) as u32, 4);
    for byte in data.iter().take(8) {
        push(&mut bits, u32::from(*byte), 8);
    }
    // CRC-15 (polynomial 0x4599) over everything so far.
    let mut crc: u16 = 0;
    for &bit in &bits {
        let feedback = bit ^ (crc >> 14 & 1 == 1);
        crc = (crc << 1) & 0x7FFF;
        if feedback {
            crc ^= 0x4599;
        }
    }
    push(&mut bits, u32::from(crc), 15);
    // After five equal bits the sender inserts the opposite one, which starts the next run.
    let mut stuffed = 0;
    let mut run = 0;
    let mut last = None;
    for bit in bits.iter().copied() {
        if Some(bit) == last {
            run += 1;
        } else {
            last = Some(bit);
            run = 1;
        }
        if run == 5 {
            stuffed += 1;
            last = Some(!bit);
            run = 1;
        }
    }
    bits.len() + stuffed + 13
}

/// One bus load: the percentage, the frame rate that makes it and the `cangen` line fields.
pub struct Load {
    /// Percent of [`BIT_RATE`].
    pub percent: u32,
    /// Frames per second of the load frame.
    pub rate: u32,
}

impl Load {
    /// The scenario's name in the guest (`load50`).
    pub fn name(&self) -> String {
        format!("load{}", self.percent)
    }
}

/// The loads of [`LOADS`] as frame rates of the load frame (rounded up).
pub fn loads() -> Vec<Load> {
    let bits = frame_bits_exact(LOAD_ID, &LOAD_DATA) as f64;
    LOADS
        .iter()
        .map(|&percent| Load {
            percent,
            rate: (f64::from(percent) / 100.0 * BIT_RATE / bits).ceil() as u32,
        })
        .collect()
}

/// `/hil/load` for the guest: `name:rate:burst:id:data`, one load a line.
pub fn load_file() -> String {
    let data: String = LOAD_DATA.iter().map(|b| format!("{b:02X}")).collect();
    loads()
        .iter()
        .map(|l| {
            format!(
                "{}:{}:{LOAD_BURST}:{LOAD_ID:03X}:{data}\n",
                l.name(),
                l.rate
            )
        })
        .collect()
}

/// The four nodes and their laws: the last four laws of the deployment (the last one, the
/// most demanding, included), repeated if it has fewer.
pub fn four_nodes(trained: &Trained) -> Vec<(u8, String)> {
    let n = trained.laws.len();
    (0..4u8)
        .map(|k| {
            let at = (n.saturating_sub(4) + usize::from(k)) % n.max(1);
            (k + 1, trained.laws.get(at).cloned().unwrap_or_default())
        })
        .collect()
}

/// `/hil/nodes` for the guest: `node:law` words.
pub fn nodes_file(trained: &Trained) -> String {
    four_nodes(trained)
        .iter()
        .map(|(n, law)| format!("{n}:{law}\n"))
        .collect()
}

/// The first console line starting with `prefix`.
fn line<'a>(console: &'a str, prefix: &str) -> &'a str {
    console
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or("")
}

/// The counter `key` of a `[step] COUNTERS` line.
fn counter(console: &str, step: &str, key: &str) -> Option<f64> {
    number(&fields_of(console, &format!("[{step}] COUNTERS"))?, key).ok()
}

/// The bytes `isotpsniffer -f 1` printed for a PDU on `id` (`vcan0  0B1  [846]  4E 43 …`).
fn sniffed(console: &str, id: &str) -> Option<Vec<u8>> {
    let text = console
        .split_once("HIL-SNIFF-BEGIN\n")?
        .1
        .split_once("HIL-SNIFF-END")?
        .0;
    text.lines().find_map(|l| {
        let mut words = l.split_whitespace();
        words.next()?;
        (words.next()? == id).then_some(())?;
        let len: usize = words.next()?.trim_matches(['[', ']']).parse().ok()?;
        let bytes: Option<Vec<u8>> = words.map(|w| u8::from_str_radix(w, 16).ok()).collect();
        bytes.filter(|b| b.len() == len)
    })
}

/// The ISO-TP scenario: `log` is its candump capture.
fn judge_isotp(console: &str, trained: &Trained, log: &[Logged], r: &mut Report, f: &mut String) {
    let first = trained.laws.first().cloned().unwrap_or_default();
    let file = format!("controller-{first}.ncan");
    let want = crc_of(trained, &file);
    let bytes = std::fs::read(trained.dir.join(&file)).unwrap_or_default();
    let begin = line(console, "[isotp-begin] BEGIN");
    r.check(
        begin.contains(&format!("crc={want}")) && begin.contains(&format!("bytes={}", bytes.len())),
        format!(
            "isotp: neurocan announced {file} ({} B, {want}) for isotpsend: {begin}",
            bytes.len()
        ),
    );
    // The kernel's upload: everything on the data id before the node's first data verdict.
    let verdict_at = log
        .iter()
        .position(|f| f.id == 0x061 && f.data.first() == Some(&4))
        .unwrap_or(log.len());
    let data: Vec<&Logged> = log[..verdict_at].iter().filter(|f| f.id == 0x0B1).collect();
    let flow = log[..verdict_at].iter().filter(|f| f.id == 0x0C1).count();
    let framed =
        data.len() == isotp_data_frames(bytes.len()) && data.iter().all(|f| f.data.len() == 8);
    r.check(
        framed,
        format!(
            "isotp: isotpsend sent {file} as {} data frames of 8 bytes (ISO-TP: {}), {flow} flow controls from the node",
            data.len(),
            isotp_data_frames(bytes.len())
        ),
    );
    let verdict = log.get(verdict_at);
    let received = verdict
        .and_then(|f| Some(u16::from_le_bytes([*f.data.get(4)?, *f.data.get(5)?])))
        .unwrap_or(0);
    r.check(
        verdict.is_some_and(|f| f.data.get(2) == Some(&0)) && usize::from(received) == bytes.len(),
        format!(
            "isotp: the node answered the kernel's data with ok after {received} bytes: {:?}",
            verdict.map(|f| &f.data)
        ),
    );
    let staged = line(console, "[isotp-staged] MODEL role=controller");
    r.check(
        staged.contains("staged=true"),
        format!("isotp: the node shows the controller staged: {staged}"),
    );
    let active = line(console, "[isotp-status] MODEL role=controller");
    r.check(
        active.contains(&format!("active_crc={want}")) && active.contains(&format!("law={first}")),
        format!("isotp: after the commit the node runs {file} {want}: {active}"),
    );
    // The kernel's receiver on neurocan's sender.
    let n_u = std::fs::read(trained.dir.join("n_u.ncan")).unwrap_or_default();
    let got = sniffed(console, "0B1");
    r.check(
        !n_u.is_empty() && got.as_deref() == Some(n_u.as_slice()),
        format!(
            "isotp: the kernel's ISO-TP receiver (isotpsniffer) decoded neurocan's upload of n_u.ncan to the file's {} bytes ({})",
            n_u.len(),
            got.map_or("nothing decoded".to_owned(), |g| format!("{} bytes decoded", g.len()))
        ),
    );
    let _ = writeln!(
        f,
        "  isotp: kernel -> node: {file} {} B in {} data frames + {flow} flow controls, staged, committed, active {want}; node -> kernel: no multi-frame replies exist (status frames are single frames); neurocan -> kernel receiver: n_u.ncan {} B decoded byte for byte",
        bytes.len(),
        data.len(),
        n_u.len()
    );
}

/// The bus-load scenario.
fn judge_load(console: &str, trained: &Trained, r: &mut Report, f: &mut String) {
    let last = trained.laws.last().cloned().unwrap_or_default();
    let bits = frame_bits_exact(LOAD_ID, &LOAD_DATA);
    let unloaded_up = fields_of(console, "[plant-rt] METRICS")
        .and_then(|m| m.get("stayed_up").cloned())
        .is_some_and(|v| v == "true");
    let _ = writeln!(
        f,
        "  bus load: cangen frames {LOAD_ID:03X}#{} = {bits} bits on the wire (stuff bits and intermission included); at {BIT_RATE} bit/s {} % and {} % are {} frames/s, sent in bursts of {LOAD_BURST}",
        LOAD_DATA.iter().map(|b| format!("{b:02X}")).collect::<String>(),
        LOADS[0],
        LOADS[1],
        loads()
            .iter()
            .map(|l| l.rate.to_string())
            .collect::<Vec<_>>()
            .join(" and ")
    );
    for load in loads() {
        let name = load.name();
        let Some(sent) = fields_of(console, &format!("HIL-LOAD {name} ")) else {
            r.check(false, format!("{name}: no HIL-LOAD line"));
            continue;
        };
        let frames = number(&sent, "frames").unwrap_or(0.0);
        let seconds = number(&sent, "seconds").unwrap_or(0.0);
        let achieved = if seconds > 0.0 {
            frames / seconds * bits as f64 / BIT_RATE * 100.0
        } else {
            0.0
        };
        let applied = format!(
            "{name}: cangen applied at least half of {} %: {frames} frames in {seconds} s = {achieved:.1} % of {BIT_RATE} bit/s",
            load.percent
        );
        let chunks = match (number(&sent, "chunks"), number(&sent, "flat_chunks")) {
            (Ok(chunks), Ok(flat)) => Some((chunks, flat)),
            _ => None,
        };
        match load_verdict(achieved, load.percent, chunks) {
            LoadVerdict::Applied => r.check(true, applied),
            LoadVerdict::Short => r.check(false, applied),
            LoadVerdict::MachineLimit => r.warn(format!(
                "{applied}: NO, cangen ran without gaps in most chunks, so this machine's emulated core is the limit; the {name} figures below are at {achieved:.1} %, not {} %",
                load.percent
            )),
        }
        let counted = match (
            counter(console, &format!("before-{name}"), "unknown_ids"),
            counter(console, &format!("after-{name}"), "unknown_ids"),
        ) {
            (Some(a), Some(b)) => b - a,
            _ => -1.0,
        };
        // Frames its socket dropped are a figure (fw-sim reads every 1 ms; a board's
        // acceptance filter would drop them in hardware); the node must have seen the load
        // and nothing else unknown.
        r.check(
            counted >= frames / 2.0 && counted <= frames,
            format!(
                "{name}: the node saw the load: its unknown-id counter rose by {counted} of the {frames} frames sent"
            ),
        );
        let latency = fields_of(console, &format!("[plant-{name}] LATENCY"));
        let metrics = fields_of(console, &format!("[plant-{name}] METRICS"));
        let watchdog = latency
            .as_ref()
            .and_then(|l| number(l, "watchdog_periods").ok());
        let answered = latency.as_ref().and_then(|l| number(l, "answered").ok());
        let rms_torque = metrics.as_ref().and_then(|m| number(m, "rms_torque").ok());
        r.check(
            answered.is_some_and(|a| a > 0.0)
                && watchdog == Some(0.0)
                && rms_torque.is_some_and(f64::is_finite),
            format!(
                "{name}: the 100 Hz loop kept running (answered {answered:?}, periods on a watchdog frame {watchdog:?}, RMS torque {rms_torque:?})"
            ),
        );
        let up = metrics.as_ref().and_then(|m| m.get("stayed_up").cloned());
        if unloaded_up {
            r.check(
                up.as_deref() == Some("true"),
                format!(
                    "{name}: {last} keeps the pendulum up under load as without (stayed_up {up:?})"
                ),
            );
        }
        let _ = writeln!(
            f,
            "  bus load {} % ({name}, {last}, real time 100 Hz): {frames} load frames in {seconds} s = {achieved:.1} % achieved; {}; stayed up {}; node lost {} load frames",
            load.percent,
            latency.as_ref().map_or("no LATENCY line".to_owned(), super::latency_figures),
            up.as_deref().unwrap_or("?"),
            frames - counted
        );
    }
}

/// The four-node scenario: `local` holds the in-process torques by `LAW-EXPERIMENT`.
fn judge_nodes(
    console: &str,
    trained: &Trained,
    dumps: &HashMap<String, Vec<String>>,
    local: &HashMap<String, Vec<String>>,
    r: &mut Report,
    f: &mut String,
) {
    let nodes = four_nodes(trained);
    for (n, law) in &nodes {
        let name = format!("node{n}-{law}-setpoint");
        let want = local
            .get(&format!("{law}-setpoint"))
            .cloned()
            .unwrap_or_default();
        check_torques(
            r,
            format!("four-nodes: node {n} ({law}) torques equal the in-process torques"),
            dumps.get(&name).map_or(&[][..], Vec::as_slice),
            &want,
        );
    }
    // Each plant's own run time (steps / steps per second) against the wall time of all
    // four: more in sum than the wall time means they ran at the same time.
    let rates: Vec<(f64, f64)> = nodes
        .iter()
        .filter_map(|(n, _)| {
            let m = fields_of(console, &format!("[node{n}-plant] METRICS"))?;
            Some((number(&m, "steps").ok()?, number(&m, "steps_per_s").ok()?))
        })
        .collect();
    let own: Vec<f64> = rates.iter().map(|(steps, rate)| steps / rate).collect();
    let summed: f64 = own.iter().sum();
    let wall = fields_of(console, "HIL-NODES ")
        .and_then(|m| number(&m, "seconds").ok())
        .unwrap_or(f64::INFINITY);
    r.check(
        own.len() == nodes.len() && summed > wall,
        format!(
            "four-nodes: the plants ran at the same time ({summed:.2} s of runs in {wall} s of wall time)"
        ),
    );
    let _ = writeln!(
        f,
        "  four nodes on vcan0, four plants in lockstep at once ({summed:.2} s of runs in {wall} s): {}",
        nodes
            .iter()
            .zip(&rates)
            .map(|((n, law), (_, rate))| format!("node {n} {law} {rate:.0} steps/s"))
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// Judge the three scenarios; figures go to `f`.
pub fn judge(
    console: &str,
    trained: &Trained,
    isotp_log: &[Logged],
    dumps: &HashMap<String, Vec<String>>,
    local: &HashMap<String, Vec<String>>,
    r: &mut Report,
    f: &mut String,
) {
    judge_load(console, trained, r, f);
    judge_isotp(console, trained, isotp_log, r, f);
    judge_nodes(console, trained, dumps, local, r, f);
}

/// What a bus-load run's achieved load means for its checks.
#[derive(Debug, PartialEq)]
enum LoadVerdict {
    /// At least half the target: the run's figures are for a loaded bus.
    Applied,
    /// Short of half while cangen still had gaps to shrink: the guest's pacing failed.
    Short,
    /// Short of half with cangen flat out (no gap) in most chunks: the emulated core is
    /// the limit on this machine, not the product.
    MachineLimit,
}

/// The verdict on `achieved` percent against `target`, given the guest's `(chunks,
/// flat_chunks)` if it reported them.
fn load_verdict(achieved: f64, target: u32, chunks: Option<(f64, f64)>) -> LoadVerdict {
    if achieved >= f64::from(target) / 2.0 {
        LoadVerdict::Applied
    } else if chunks.is_some_and(|(chunks, flat)| chunks > 0.0 && 2.0 * flat >= chunks) {
        LoadVerdict::MachineLimit
    } else {
        LoadVerdict::Short
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_load_is_the_machine_only_when_cangen_ran_flat_out() {
        assert_eq!(
            load_verdict(41.0, 80, Some((12.0, 0.0))),
            LoadVerdict::Applied
        );
        assert_eq!(
            load_verdict(39.0, 80, Some((12.0, 5.0))),
            LoadVerdict::Short
        );
        assert_eq!(
            load_verdict(39.0, 80, Some((12.0, 6.0))),
            LoadVerdict::MachineLimit
        );
        assert_eq!(load_verdict(39.0, 80, None), LoadVerdict::Short);
        assert_eq!(load_verdict(0.0, 80, Some((0.0, 0.0))), LoadVerdict::Short);
    }

    #[test]
    fn frame_bits_count_stuff_bits() {
        // No data, id 0: 19 + 15 bits before stuffing; the zeros of SOF, id and control
        // field are stuffed every five bits.
        let empty = frame_bits_exact(0, &[]);
        assert!((47..=47 + 8).contains(&empty), "{empty}");
        // Alternating bits need few stuff bits; zeros need the most.
        let alternating = frame_bits_exact(0x555, &[0x55; 8]);
        let zeros = frame_bits_exact(0x000, &[0x00; 8]);
        assert!(alternating < zeros, "{alternating} {zeros}");
        for bits in [alternating, zeros, frame_bits_exact(LOAD_ID, &LOAD_DATA)] {
            // Between no stuff bits and one per four bits of the stuffed region.
            assert!((111..=111 + 24).contains(&bits), "{bits}");
        }
    }

    #[test]
    fn loads_are_frame_rates_of_the_bit_rate() {
        let bits = frame_bits_exact(LOAD_ID, &LOAD_DATA) as f64;
        for load in loads() {
            let share = f64::from(load.rate) * bits / BIT_RATE;
            assert!(share >= f64::from(load.percent) / 100.0);
            assert!(share < f64::from(load.percent) / 100.0 + bits / BIT_RATE);
        }
        assert!(load_file().starts_with("load50:"));
    }

    #[test]
    fn the_sniffer_line_is_read_to_its_bytes() {
        let console = "x\nHIL-SNIFF-BEGIN\n vcan0  0B1  [3]  4E 43 41 \nHIL-SNIFF-END\n";
        assert_eq!(sniffed(console, "0B1"), Some(vec![0x4E, 0x43, 0x41]));
        let short = "HIL-SNIFF-BEGIN\n vcan0  0B1  [4]  4E 43 41 \nHIL-SNIFF-END\n";
        assert_eq!(sniffed(short, "0B1"), None);
        assert_eq!(sniffed(console, "0C1"), None);
    }
}
