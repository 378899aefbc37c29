//! Helpers shared by the xtask commands: paths, running commands, the Cortex-M toolchain.
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

/// The workspace root (the parent of `xtask/`).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Run `cmd`, echoing it, and fail with its exit status if it fails.
pub fn exec(cmd: &mut Command) -> Result<()> {
    eprintln!("$ {}", display(cmd));
    let status = cmd
        .status()
        .with_context(|| format!("cannot start {}", display(cmd)))?;
    if !status.success() {
        bail!("{} failed ({status})", display(cmd));
    }
    Ok(())
}

/// A command line as a shell would show it.
pub fn display(cmd: &Command) -> String {
    let mut s = cmd.get_program().to_string_lossy().into_owned();
    for arg in cmd.get_args() {
        s.push(' ');
        s.push_str(&arg.to_string_lossy());
    }
    s
}

/// The cargo that runs this xtask (rustup's, normally).
pub fn cargo() -> Command {
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cmd.current_dir(root());
    cmd
}

/// How to build for a Cortex-M target on this machine.
///
/// If the default toolchain has the target installed (`rustup target add` worked), that is
/// the normal stable path. Otherwise Debian's second toolchain (`rustc-web`, with
/// `rust-web-src`) builds `core` from source with `-Zbuild-std`; see `../shared/ENVIRONMENT.md`.
pub enum CrossToolchain {
    /// The default toolchain has the target's standard library.
    Stable,
    /// Debian's `/usr/bin/rustc` with `-Zbuild-std=core` (needs `RUSTC_BOOTSTRAP=1`).
    BuildStd,
}

impl CrossToolchain {
    /// Pick the toolchain for `target`, or say exactly what is missing.
    pub fn detect(target: &str) -> Result<Self> {
        let sysroot = Command::new("rustc")
            .args(["--print", "sysroot"])
            .output()
            .ok()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned());
        if let Some(sysroot) = sysroot {
            if Path::new(&sysroot)
                .join("lib/rustlib")
                .join(target)
                .exists()
            {
                return Ok(Self::Stable);
            }
        }
        if Path::new("/usr/bin/rustc").exists() && Path::new("/usr/lib/rustlib/src").exists() {
            return Ok(Self::BuildStd);
        }
        bail!(
            "no toolchain can build for {target}: either `rustup target add {target}`, or \
             install Debian's rustc-web, cargo-web and rust-web-src (`cargo xtask setup`)"
        )
    }

    /// A `cargo build`-style command for `target` in the workspace at `dir`.
    pub fn cargo(&self, dir: &Path, subcommand: &str, target: &str) -> Command {
        let mut cmd;
        match self {
            Self::Stable => {
                cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
                cmd.arg(subcommand);
            }
            Self::BuildStd => {
                cmd = Command::new("/usr/bin/cargo");
                cmd.env("RUSTC", "/usr/bin/rustc")
                    .env("RUSTC_BOOTSTRAP", "1")
                    .env_remove("RUSTUP_TOOLCHAIN")
                    .arg(subcommand)
                    .arg("-Zbuild-std=core");
            }
        }
        cmd.current_dir(dir).arg("--target").arg(target);
        cmd
    }
}

/// Bytes free for an unprivileged writer on the file system holding `path`, from POSIX
/// `df -Pk` (no `statvfs` binding needed for one figure); `None` if `df` cannot tell.
pub fn free_disk_bytes(path: &Path) -> Option<u64> {
    let out = Command::new("df").arg("-Pk").arg(path).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // Second line: filesystem, 1024-blocks, used, available, capacity, mount point.
    let available_kib: u64 = text
        .lines()
        .nth(1)?
        .split_whitespace()
        .nth(3)?
        .parse()
        .ok()?;
    Some(available_kib * 1024)
}

/// `bytes` as GiB with one decimal, for log lines.
pub fn gib(bytes: u64) -> String {
    format!("{:.1} GiB", bytes as f64 / (1u64 << 30) as f64)
}
