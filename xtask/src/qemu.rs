//! `cargo xtask qemu`: the Cortex-M4F image under QEMU, compared with golden files.
//!
//! Builds `firmware/qemu` (release, for `thumbv7em-none-eabihf`, with whichever
//! [`CrossToolchain`](crate::util::CrossToolchain) this machine has), prints the image's flash and RAM sizes, runs it under
//! `qemu-system-arm -machine mps2-an386 -icount shift=0` with a timeout, and splits its
//! semihosting output into sections:
//!
//! - `## golden NAME`: compared line by line with `firmware/qemu/golden/NAME.txt` (bit
//!   patterns of every network output and closed-loop trace row); `--overwrite` rewrites
//!   them instead, deliberately. A golden file with no section in the output is an error too.
//! - `## report NAME`: measurements (instruction counts) that depend on the compiler's code
//!   generation, so they are printed and written to `target/qemu/report.txt`, not compared.
//! - `## compare NAME`: the controllers of a real training run ([`crate::trained`]) through
//!   the firmware's closed loop, compared line by line with `neurocan twin`'s run of the same
//!   files on the host (no golden file: host and target run the same code on the same
//!   files). The image embeds them through the module `neurocan twin --emit-rust` writes.
//!
//! It first checks the formatting of both image workspaces (the root's `cargo fmt --all`
//! does not reach them) and that they lock the same versions of the crates whose arithmetic
//! the traces contain (libm, micromath, nalgebra…) as the root workspace. The image exits through semihosting: non-zero when a check on the target failed or it
//! panicked, and this command fails then too. It also builds the board firmware
//! (`firmware/nucleo`) and checks its budget, unless `--skip-board`, so that the board
//! image builds in every CI run that runs this tier.
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::image::{build_image, image_size};
use crate::util::{display, exec, root};

/// Seconds QEMU may run before it is killed (the image needs a few).
const DEFAULT_TIMEOUT_SECS: u64 = 120;
/// Where `## golden` sections are kept, relative to the workspace root.
const GOLDEN_DIR: &str = "firmware/qemu/golden";
/// Start of the emulated board's RAM (`firmware/qemu/memory.x`).
const QEMU_RAM_ORIGIN: u64 = 0x2000_0000;

#[derive(Debug, Args, Default)]
pub struct QemuArgs {
    /// Rewrite the golden files from this run instead of comparing with them.
    #[arg(long)]
    overwrite: bool,
    /// Do not build the board firmware (firmware/nucleo).
    #[arg(long)]
    skip_board: bool,
    /// Seconds QEMU may run before it is killed.
    #[arg(long)]
    timeout: Option<u64>,
}

impl QemuArgs {
    /// Compare with the golden files, leave out the board build (what `cargo xtask bench`
    /// runs).
    pub fn skip_board() -> Self {
        Self {
            skip_board: true,
            ..Self::default()
        }
    }
}

/// What the image printed and how QEMU ended.
struct Run {
    stdout: String,
    success: bool,
    status: String,
}

/// `qemu-system-arm` as the emulated Cortex-M4F board: `mps2-an386`, no display, no
/// monitor, semihosting to this process's stdout. The caller adds `-serial`, `-icount` and
/// `-kernel`.
pub fn mps2_an386() -> Command {
    let mut cmd = Command::new("qemu-system-arm");
    cmd.args([
        "-cpu",
        "cortex-m4",
        "-machine",
        "mps2-an386",
        "-nographic",
        "-monitor",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
    ]);
    cmd
}

/// Run the image under QEMU, killing it after `timeout`.
fn run_qemu(elf: &Path, timeout: Duration) -> Result<Run> {
    let mut cmd = mps2_an386();
    cmd.args(["-serial", "none", "-icount", "shift=0", "-kernel"])
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    eprintln!("$ {}", display(&cmd));
    let mut child = cmd.spawn().with_context(|| {
        "cannot start qemu-system-arm: install it with `cargo xtask setup` \
         (package qemu-system-arm from bookworm-backports)"
    })?;
    let mut pipe = child.stdout.take().context("QEMU's stdout is not piped")?;
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        pipe.read_to_string(&mut text).map(|_| text)
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if start.elapsed() > timeout {
            // Best effort: the process may have exited in between.
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "QEMU did not exit within {} s (the image hung or the timeout is too short; \
                 --timeout raises it)",
                timeout.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = reader
        .join()
        .map_err(|_| anyhow::anyhow!("the thread reading QEMU's output panicked"))?
        .context("QEMU's output is not UTF-8")?;
    Ok(Run {
        stdout,
        success: status.success(),
        status: status.to_string(),
    })
}

/// Output sections by kind and name, each the lines that follow its `## KIND NAME` header.
#[derive(Debug, Default)]
struct Sections {
    golden: BTreeMap<String, String>,
    report: BTreeMap<String, String>,
    compare: BTreeMap<String, String>,
}

impl Sections {
    fn map(&mut self, kind: Kind) -> &mut BTreeMap<String, String> {
        match kind {
            Kind::Golden => &mut self.golden,
            Kind::Report => &mut self.report,
            Kind::Compare => &mut self.compare,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Golden,
    Report,
    Compare,
}

fn split_sections(stdout: &str) -> Result<Sections> {
    let mut sections = Sections::default();
    let mut current: Option<(Kind, String)> = None;
    for (number, line) in stdout.lines().enumerate() {
        if let Some(header) = line.strip_prefix("## ") {
            let (kind, name) = header
                .split_once(' ')
                .with_context(|| format!("QEMU output line {}: bad header {line:?}", number + 1))?;
            let kind = match kind {
                "golden" => Kind::Golden,
                "report" => Kind::Report,
                "compare" => Kind::Compare,
                _ => bail!(
                    "QEMU output line {}: unknown section kind {kind:?}",
                    number + 1
                ),
            };
            if !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                bail!("QEMU output line {}: bad section name {name:?}", number + 1);
            }
            if sections
                .map(kind)
                .insert(name.to_owned(), String::new())
                .is_some()
            {
                bail!("QEMU output line {}: section {name} twice", number + 1);
            }
            current = Some((kind, name.to_owned()));
            continue;
        }
        let Some((kind, name)) = &current else {
            bail!(
                "QEMU output line {}: text before any section: {line:?}",
                number + 1
            );
        };
        if let Some(text) = sections.map(*kind).get_mut(name) {
            text.push_str(line);
            text.push('\n');
        }
    }
    Ok(sections)
}

/// The first line where `actual` differs from `expected`, described for a human.
fn first_difference(expected: &str, actual: &str) -> Option<String> {
    let mut expected_lines = expected.lines();
    let mut actual_lines = actual.lines();
    for number in 1.. {
        match (expected_lines.next(), actual_lines.next()) {
            (None, None) => return None,
            (e, a) if e == a => continue,
            (e, a) => {
                return Some(format!(
                    "line {number}: expected {:?}, got {:?}",
                    e.unwrap_or("<end of file>"),
                    a.unwrap_or("<end of output>")
                ))
            }
        }
    }
    None
}

/// Compare (or with `overwrite`, write) every golden section; returns the failures.
fn check_golden(sections: &Sections, overwrite: bool) -> Result<Vec<String>> {
    let dir = root().join(GOLDEN_DIR);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut failures = Vec::new();
    for (name, text) in &sections.golden {
        let path = dir.join(format!("{name}.txt"));
        if overwrite {
            std::fs::write(&path, text)
                .with_context(|| format!("cannot write {}", path.display()))?;
            eprintln!("wrote {}", path.display());
            continue;
        }
        let expected = match std::fs::read_to_string(&path) {
            Ok(expected) => expected,
            Err(e) => {
                failures.push(format!(
                    "{}: cannot read ({e}); `cargo xtask qemu --overwrite` creates it",
                    path.display()
                ));
                continue;
            }
        };
        match first_difference(&expected, text) {
            None => eprintln!(
                "golden {name}: {} lines identical to {}",
                text.lines().count(),
                path.display()
            ),
            Some(diff) => failures.push(format!("{}: {diff}", path.display())),
        }
    }
    for entry in
        std::fs::read_dir(&dir).with_context(|| format!("cannot list {}", dir.display()))?
    {
        let path = entry?.path();
        let Some(name) = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(".txt"))
        else {
            continue;
        };
        if !sections.golden.contains_key(name) {
            let fix = if overwrite {
                "delete it if the section is gone for good"
            } else {
                "the image no longer prints this section"
            };
            failures.push(format!(
                "{}: no such section in the output ({fix})",
                path.display()
            ));
        }
    }
    Ok(failures)
}

/// Crates whose arithmetic is in the traces: the image workspaces must lock the versions the
/// root workspace (the host side of the twin) locks, or host and target could differ for a
/// reason that is not code at all.
const ARITHMETIC_CRATES: &[&str] = &["libm", "micromath", "nalgebra", "simba", "num-traits"];

/// `(name, version)` of every package in a `Cargo.lock`.
fn locked_versions(lock: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut name: Option<String> = None;
    for line in lock.lines() {
        if let Some(value) = line.strip_prefix("name = ") {
            name = Some(value.trim_matches('"').to_owned());
        } else if let Some(value) = line.strip_prefix("version = ") {
            if let Some(name) = name.take() {
                out.push((name, value.trim_matches('"').to_owned()));
            }
        }
    }
    out
}

/// Fail if an image workspace locks another version of an [`ARITHMETIC_CRATES`] crate than
/// the root workspace.
fn check_locked_arithmetic(dirs: &[&Path]) -> Result<()> {
    let read = |path: PathBuf| {
        std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))
    };
    let root_lock = locked_versions(&read(root().join("Cargo.lock"))?);
    for dir in dirs {
        let lock_path = dir.join("Cargo.lock");
        let lock = locked_versions(&read(lock_path.clone())?);
        for (name, version) in lock
            .iter()
            .filter(|(n, _)| ARITHMETIC_CRATES.contains(&n.as_str()))
        {
            let host: Vec<&str> = root_lock
                .iter()
                .filter(|(n, _)| n == name)
                .map(|(_, v)| v.as_str())
                .collect();
            if !host.is_empty() && !host.contains(&version.as_str()) {
                bail!(
                    "{} locks {name} {version} but the root workspace locks {}: the target would \
                     not run the host's arithmetic; in {} run `cargo update -p {name} --precise {}`",
                    lock_path.display(),
                    host.join(", "),
                    dir.display(),
                    host[0]
                );
            }
        }
    }
    Ok(())
}

/// The image workspaces are outside the root workspace, so `cargo fmt --all` there does not
/// reach them: check their formatting here.
fn check_format(dirs: &[&Path]) -> Result<()> {
    for dir in dirs {
        let mut cmd = crate::util::cargo();
        cmd.current_dir(dir).args(["fmt", "--check"]);
        exec(&mut cmd).with_context(|| format!("run `cargo fmt` in {}", dir.display()))?;
    }
    Ok(())
}

/// Compare the target's `compare` sections with the host twin's; returns the failures.
fn check_compare(target: &Sections, host: &Sections) -> Vec<String> {
    let mut failures = Vec::new();
    if host.compare.is_empty() {
        failures.push("the host twin printed no trained run".to_owned());
    }
    for (name, expected) in &host.compare {
        match target.compare.get(name) {
            None => failures.push(format!("{name}: the image did not run it")),
            Some(actual) => match first_difference(expected, actual) {
                None => eprintln!(
                    "compare {name}: {} lines identical on the host twin and the Cortex-M4",
                    actual.lines().count()
                ),
                Some(diff) => failures.push(format!("{name} (host vs Cortex-M4): {diff}")),
            },
        }
    }
    for name in target.compare.keys() {
        if !host.compare.contains_key(name) {
            failures.push(format!("{name}: the host twin has no such run"));
        }
    }
    failures
}

pub fn run(args: QemuArgs) -> Result<()> {
    let dir = root().join("firmware/qemu");
    let board = root().join("firmware/nucleo");
    check_format(&[&dir, &board])?;
    check_locked_arithmetic(&[&dir, &board])?;
    let host = crate::trained::build_host()?;
    let trained = crate::trained::artefacts(&host)?;
    let module = root().join("target/qemu/trained.rs");
    std::fs::create_dir_all(root().join("target/qemu"))?;
    let mut twin = Command::new(&host.neurocan);
    twin.arg("twin")
        .arg("--dir")
        .arg(&trained)
        .arg("--emit-rust")
        .arg(&module);
    eprintln!("$ {}", display(&twin));
    let twin_out = twin.output().context("cannot run neurocan twin")?;
    if !twin_out.status.success() {
        bail!(
            "neurocan twin failed: {}",
            String::from_utf8_lossy(&twin_out.stderr).trim()
        );
    }
    let host_sections = split_sections(&String::from_utf8_lossy(&twin_out.stdout))
        .context("neurocan twin's output")?;
    let elf = build_image(&dir, "neurocan-qemu", &[("NEUROCAN_TRAINED_RS", &module)])?;
    let size = image_size(&elf, QEMU_RAM_ORIGIN)?;
    let timeout = Duration::from_secs(args.timeout.unwrap_or(DEFAULT_TIMEOUT_SECS));
    let run = run_qemu(&elf, timeout)?;
    let sections = split_sections(&run.stdout);
    if !run.success {
        eprintln!("{}", run.stdout);
        bail!(
            "the image failed under QEMU ({}); its output is above",
            run.status
        );
    }
    let sections = sections?;

    let mut report = format!(
        "image {}\nflash {} bytes, static RAM {} bytes (stack on top)\n",
        elf.strip_prefix(root()).unwrap_or(&elf).display(),
        size.flash,
        size.ram
    );
    for (name, text) in &sections.report {
        report.push_str(&format!("\n[{name}]\n{text}"));
    }
    let report_path = root().join("target/qemu/report.txt");
    if let Some(parent) = report_path.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    std::fs::write(&report_path, &report)
        .with_context(|| format!("cannot write {}", report_path.display()))?;
    println!("{report}(written to {})", report_path.display());

    let mut failures = check_golden(&sections, args.overwrite)?;
    failures.extend(check_compare(&sections, &host_sections));
    if !args.skip_board {
        crate::flash::build_board()?;
    }
    if !failures.is_empty() {
        for failure in &failures {
            eprintln!("mismatch: {failure}");
        }
        bail!(
            "{} check(s) failed: the QEMU run differs from a golden file or from the host \
             twin; a golden change that is intended is `cargo xtask qemu --overwrite` (review \
             the diff), a host/target difference is a bug",
            failures.len()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sections_split_by_kind_and_name() {
        let out = "## golden a\n1\n2\n## report b\nx\n## golden c\n";
        let s = split_sections(out).unwrap();
        assert_eq!(s.golden["a"], "1\n2\n");
        assert_eq!(s.golden["c"], "");
        assert_eq!(s.report["b"], "x\n");
    }

    #[test]
    fn text_outside_sections_and_duplicates_are_errors() {
        assert!(split_sections("stray\n## golden a\n").is_err());
        assert!(split_sections("## golden a\n## golden a\n").is_err());
        assert!(split_sections("## weird a\n").is_err());
    }

    #[test]
    fn lock_files_are_read_by_name_and_version() {
        let lock = "[[package]]\nname = \"libm\"\nversion = \"0.2.16\"\nsource = \"x\"\n\n\
                    [[package]]\nname = \"nalgebra\"\nversion = \"0.34.2\"\n";
        assert_eq!(
            locked_versions(lock),
            vec![
                ("libm".to_owned(), "0.2.16".to_owned()),
                ("nalgebra".to_owned(), "0.34.2".to_owned())
            ]
        );
    }

    #[test]
    fn first_difference_names_the_line() {
        assert_eq!(first_difference("a\nb\n", "a\nb\n"), None);
        let diff = first_difference("a\nb\n", "a\nc\n").unwrap();
        assert!(diff.starts_with("line 2"), "{diff}");
        let diff = first_difference("a\n", "a\nb\n").unwrap();
        assert!(diff.contains("<end of file>"), "{diff}");
    }
}
