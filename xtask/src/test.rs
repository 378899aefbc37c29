//! `cargo xtask test`: every test tier, in order, with a summary.
//!
//! Tiers: `lint` (fmt, clippy, rustdoc), `unit` (cargo test of every crate but the system
//! tests), `thumb` (the no_std crates built for a Cortex-M4F, so std cannot creep in),
//! `system` (the `neurocan-tests` crate), `fuzz` (every fuzz target, built unoptimised, for
//! [`FUZZ_SMOKE_SECONDS`] after replaying its checked-in regression inputs; fails, saying
//! so, without the nightly toolchain and cargo-fuzz), `qemu` (the Cortex-M4 image against
//! golden files) and `hil` (vcan scenarios in a QEMU Linux guest, then the Cortex-M4 image on
//! its CAN bus). A tier that cannot run here fails with
//! the reason; none is skipped silently. When `fuzz` runs with other tiers, it starts first
//! as a child process at nice 19 beside them (it uses the idle time of the cores) and is
//! reported at the end with its log.
use std::time::Instant;

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};

use crate::image::THUMB_TARGET;
use crate::util::{cargo, exec, free_disk_bytes, gib, root, CrossToolchain};

/// Disk a whole `cargo xtask test` from a clean `target/` needs, with margin (measured: about
/// the figure in the README under `target/` and `fuzz/target/` with `CARGO_INCREMENTAL=0`, as
/// `.ci/run` sets).
pub const DISK_NEEDED_BYTES: u64 = 8 << 30;
/// Below this much free disk a failing tier's message says the disk may be the cause.
const DISK_LOW_BYTES: u64 = 1 << 30;
/// Seconds per fuzz target in the test tier (a smoke of the unoptimised build; `cargo xtask
/// fuzz` runs longer, optimised).
pub const FUZZ_SMOKE_SECONDS: u64 = 10;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Tier {
    Lint,
    Unit,
    Thumb,
    System,
    Fuzz,
    Qemu,
    Hil,
}

impl Tier {
    const ALL: [Tier; 7] = [
        Tier::Lint,
        Tier::Unit,
        Tier::Thumb,
        Tier::System,
        Tier::Fuzz,
        Tier::Qemu,
        Tier::Hil,
    ];
}

#[derive(Debug, Args)]
pub struct TestArgs {
    /// Run only these tiers (default: all, in order).
    #[arg(long, value_enum, value_delimiter = ',')]
    tier: Vec<Tier>,
    /// Go on after a failing tier and report all of them.
    #[arg(long)]
    keep_going: bool,
}

fn lint() -> Result<()> {
    exec(cargo().args(["fmt", "--all", "--", "--check"]))?;
    exec(cargo().args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--",
        "-D",
        "warnings",
    ]))?;
    exec(cargo().env("RUSTDOCFLAGS", "-D warnings").args([
        "doc",
        "--no-deps",
        "--workspace",
        "--exclude",
        "xtask",
    ]))
}

fn unit() -> Result<()> {
    exec(cargo().args(["test", "--workspace", "--exclude", "neurocan-tests"]))
}

fn system() -> Result<()> {
    exec(cargo().args(["test", "--package", "neurocan-tests"]))
}

/// Build the no_std crates of the root workspace for the Cortex-M4F.
pub fn thumb() -> Result<()> {
    let toolchain = CrossToolchain::detect(THUMB_TARGET)?;
    let root = crate::util::root();
    let mut cmd = toolchain.cargo(&root, "build", THUMB_TARGET);
    cmd.env("CARGO_TARGET_DIR", root.join("target/thumb"))
        .args([
            "--package",
            "neurocan-shared",
            "--package",
            "neurocan-firmware",
            "--features",
            "neurocan-firmware/fast-math",
        ]);
    exec(&mut cmd)
}

fn run_tier(tier: Tier) -> Result<()> {
    match tier {
        Tier::Lint => lint(),
        Tier::Unit => unit(),
        Tier::Thumb => thumb(),
        Tier::System => system(),
        // The smoke's build is unoptimised: about 10 min of one core against the release
        // build's 25-33 min beside the QEMU tiers. It executes 10-50x fewer inputs a second
        // (csv: about 40/s against 1,400/s), so it runs twice as long as the release smoke
        // did; depth is `cargo xtask fuzz`'s job.
        Tier::Fuzz => {
            crate::fuzz::fuzz(FUZZ_SMOKE_SECONDS, &[], crate::fuzz::Build::Dev).map(|_| ())
        }
        Tier::Qemu => crate::qemu::run(Default::default()),
        Tier::Hil => crate::hil::run(Default::default()),
    }
}

/// A tier run as a child `cargo xtask test --tier T` at nice 19, its output in a log file.
/// A thread waits for the child, so the time reported is the child's own run, not the time
/// until the other tiers were done.
struct BesideTier {
    tier: Tier,
    waiter: std::thread::JoinHandle<(std::io::Result<std::process::ExitStatus>, f64)>,
    log: std::path::PathBuf,
}

impl BesideTier {
    fn start(tier: Tier) -> Result<Self> {
        let dir = root().join("target/ci");
        std::fs::create_dir_all(&dir)?;
        let name = format!("{tier:?}").to_lowercase();
        let log = dir.join(format!("{name}-tier.log"));
        let out = std::fs::File::create(&log)?;
        let err = out.try_clone()?;
        let started = Instant::now();
        let mut child = std::process::Command::new("nice")
            .args(["-n", "19"])
            .arg(std::env::current_exe()?)
            .args(["test", "--tier", &name])
            .stdout(out)
            .stderr(err)
            .spawn()?;
        let waiter = std::thread::spawn(move || {
            let status = child.wait();
            (status, started.elapsed().as_secs_f64())
        });
        Ok(Self { tier, waiter, log })
    }

    /// Wait for the child, print its log, and give its result and wall time.
    fn finish(self) -> (Result<()>, f64) {
        let (status, secs) = self.waiter.join().unwrap_or_else(|_| {
            (
                Err(std::io::Error::other("the thread waiting for it panicked")),
                f64::NAN,
            )
        });
        eprintln!(
            "\n=== tier {:?} (ran beside the others): its log, {} ===",
            self.tier,
            self.log.display()
        );
        match std::fs::read_to_string(&self.log) {
            Ok(text) => eprint!("{text}"),
            Err(e) => eprintln!("cannot read {}: {e}", self.log.display()),
        }
        let result = match status {
            Ok(s) if s.success() => Ok(()),
            Ok(s) => Err(anyhow::anyhow!(
                "the tier's run exited with {s} (its log is above)"
            )),
            Err(e) => Err(anyhow::anyhow!("cannot wait for the tier's run: {e}")),
        };
        (result, secs)
    }
}

pub fn run(args: TestArgs) -> Result<()> {
    let tiers = if args.tier.is_empty() {
        Tier::ALL.to_vec()
    } else {
        args.tier
    };
    let workspace = root();
    match free_disk_bytes(&workspace) {
        Some(free) if free < DISK_NEEDED_BYTES => eprintln!(
            "WARNING: only {} free on the disk of {}; a run from a clean target/ needs about {}: \
             tiers may fail with \"No space left on device\"",
            gib(free),
            workspace.display(),
            gib(DISK_NEEDED_BYTES)
        ),
        Some(_) => {}
        None => eprintln!(
            "WARNING: `df` cannot tell the free disk of {}",
            workspace.display()
        ),
    }
    let mut results = Vec::new();
    // The fuzz tier builds its own sanitizer workspace, so with other tiers to run it starts
    // first, beside them, at the lowest CPU priority: it takes the cores' idle time all run
    // long (test binaries that leave a core free, emulation on one vCPU) while the others
    // keep nearly all of the CPU (nice 19 against 0 is a weight of 15 against 1024; the
    // hil tier's real-time checks keep the cores they need). It is waited for at the end and
    // its log printed then. See `BesideTier`.
    let mut beside: Option<BesideTier> = None;
    if tiers.contains(&Tier::Fuzz) && tiers.len() > 1 {
        match BesideTier::start(Tier::Fuzz) {
            Ok(b) => {
                eprintln!(
                    "\n=== tier Fuzz: runs beside the other tiers (nice 19), log in {} ===",
                    b.log.display()
                );
                beside = Some(b);
            }
            Err(e) => eprintln!("tier Fuzz cannot run beside the others ({e:#}): in turn"),
        }
    }
    for &tier in &tiers {
        if tier == Tier::Fuzz && beside.is_some() {
            continue;
        }
        let free_before = free_disk_bytes(&workspace);
        let disk = free_before.map_or("disk free unknown".to_owned(), |b| {
            format!("{} free", gib(b))
        });
        eprintln!("\n=== tier {tier:?} ({disk}) ===");
        let start = Instant::now();
        let result = run_tier(tier).map_err(|e| match free_disk_bytes(&workspace) {
            Some(free) if free < DISK_LOW_BYTES => e.context(format!(
                "only {} of disk left: the disk may be the cause",
                gib(free)
            )),
            _ => e,
        });
        let secs = start.elapsed().as_secs_f64();
        match &result {
            Ok(()) => eprintln!("=== tier {tier:?}: passed in {secs:.1} s ==="),
            Err(e) => eprintln!("=== tier {tier:?}: FAILED in {secs:.1} s: {e:#} ==="),
        }
        let failed = result.is_err();
        results.push((tier, result, secs));
        if failed && !args.keep_going {
            break;
        }
    }
    if let Some(b) = beside {
        let tier = b.tier;
        let (result, secs) = b.finish();
        match &result {
            Ok(()) => eprintln!("=== tier {tier:?} (beside): passed in {secs:.1} s ==="),
            Err(e) => eprintln!("=== tier {tier:?} (beside): FAILED in {secs:.1} s: {e:#} ==="),
        }
        results.push((tier, result, secs));
    }
    eprintln!("\nsummary:");
    for (tier, result, secs) in &results {
        let verdict = match result {
            Ok(()) => "passed".to_owned(),
            Err(e) => format!("FAILED: {e:#}"),
        };
        eprintln!("  {tier:?}: {verdict} ({secs:.1} s)");
    }
    let failed = results.iter().filter(|(_, r, _)| r.is_err()).count();
    let passed = results.len() - failed;
    println!("tiers: {passed} passed, {failed} failed");
    if failed > 0 {
        bail!("{failed} test tier(s) failed");
    }
    Ok(())
}
