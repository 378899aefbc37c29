//! The CI soak: the firmware node and the real-time plant on the simulated-clock wire
//! (`host::can::soak`), shorter than `neurocan soak` (10^6 steps per rate) but with every
//! fault at 1 %, 5 % and 10 %, uploads, refused commits and watchdog pauses in every run.
//! The soak itself checks its invariants at every tick and fails on the first broken one;
//! these tests check that it ran what was asked and that its checks can fail.

use neurocan_host::can::soak::{soak, SoakOptions};

/// Steps per rate here: both laws, several uploads and pauses each.
const STEPS: u64 = 12_000;

fn options(rate: f64) -> SoakOptions {
    SoakOptions {
        phase_steps: 4_000,
        upload_every: 400,
        pause_every: 1_500,
        ..SoakOptions::new(STEPS, rate, 7)
    }
}

/// Pauses the schedule asks for: steps `k` with `k % pause_every == 0` after each phase's
/// first step.
fn scheduled_pauses(o: &SoakOptions) -> u64 {
    (0..o.steps)
        .filter(|k| k % o.phase_steps != 0 && k % o.pause_every == 0)
        .count() as u64
}

fn soak_at(rate: f64) {
    let o = options(rate);
    let r = soak(&o).unwrap_or_else(|e| panic!("soak at {rate}: {e}"));
    assert_eq!(r.steps, STEPS);
    assert_eq!(r.law_steps.iter().map(|(_, n)| n).sum::<u64>(), STEPS);
    assert_eq!(
        r.law_steps.len(),
        2,
        "LQR and NCTC+arm both ran: {:?}",
        r.law_steps
    );
    assert_eq!(r.answered_first + r.answered_resent + r.held, STEPS);
    // Each fault hit frames, at about its rate: the drop decision is a Bernoulli trial per
    // frame, so its count lies within 6 standard deviations of rate·frames.
    let f = r.faults;
    let n = f.frames as f64;
    let sd = (n * rate * (1.0 - rate)).sqrt();
    assert!(
        ((f.dropped as f64) - rate * n).abs() <= 6.0 * sd,
        "dropped {} of {} frames at {rate}",
        f.dropped,
        f.frames
    );
    for (name, count) in [
        ("duplicated", f.duplicated),
        ("corrupted", f.corrupted),
        ("reordered", f.reordered),
        ("delayed", f.delayed),
    ] {
        assert!(
            count > 0 && (count as f64) <= rate * n + 6.0 * sd,
            "{name} {count} of {} frames at {rate}",
            f.frames
        );
    }
    assert_eq!(r.pauses, scheduled_pauses(&o));
    assert!(r.watchdog_trips >= r.pauses);
    assert!(r.uploads >= 20, "uploads {}", r.uploads);
    // An upload ends one way, unless a pause or the phase's end cuts it off.
    let ended = r.committed + r.refused_as_expected + r.failed;
    let phases = STEPS.div_ceil(o.phase_steps);
    assert!(
        ended <= r.uploads && ended + r.pauses + phases >= r.uploads,
        "{ended} of {} uploads ended",
        r.uploads
    );
    if rate <= 0.05 {
        assert!(r.committed >= 1 && r.refused_as_expected >= 1, "{r:?}");
    } else {
        // At 10 % of each fault about 41 % of frames are hit by one (1 − 0.9⁵), so an
        // ISO-TP transfer of tens of frames, which has no retransmission, practically never
        // arrives whole (measured: none of 27 in this run). What must hold then is that
        // every failed upload left the active file as it was, which the soak checks at
        // every tick; here, that the uploads were tried and ended.
        assert!(r.failed >= 1 && r.upload_restarts >= r.failed, "{r:?}");
    }
    assert!(r.max_abs_beta <= o.beta_limit);
}

#[test]
fn soak_survives_every_fault_at_1_percent() {
    soak_at(0.01);
}

#[test]
fn soak_survives_every_fault_at_5_percent() {
    soak_at(0.05);
}

#[test]
fn soak_survives_every_fault_at_10_percent() {
    soak_at(0.10);
}

#[test]
fn soak_fails_when_the_pendulum_leaves_its_bound() {
    let o = SoakOptions {
        beta_limit: 1e-6,
        ..options(0.0)
    };
    let e = soak(&o).expect_err("a 0.05 rad start is not within 1e-6 rad after 1 s");
    assert!(e.to_string().contains("from upright"), "{e}");
}
