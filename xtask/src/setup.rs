//! `cargo xtask setup`: install, on a fresh Debian 12 machine, what the test tiers need.
//!
//! Idempotent: a package already installed is not installed again. Needs root (CI runs as
//! root). The QEMU packages come from bookworm-backports, whose sources file this writes,
//! because bookworm's own QEMU conflicts with the image's `qemu-utils`. The fuzz tier's
//! tools come last: rustup's nightly toolchain (if rustup lacks it) and cargo-fuzz from
//! crates.io, at the version measured to work; then emlearn from PyPI for the C-MLP
//! comparison of `cargo xtask bench` ([`emlearn_include_dir`]).
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::util::exec;

#[derive(Debug, Args, Default)]
pub struct SetupArgs {}

/// Debian packages from bookworm main, with the file that shows each is installed.
const MAIN_PACKAGES: &[(&str, &str)] = &[
    ("rustc-web", "/usr/bin/rustc"),
    ("cargo-web", "/usr/bin/cargo"),
    ("rust-web-src", "/usr/lib/rustlib/src"),
    ("lld", "/usr/bin/ld.lld"),
    ("busybox-static", "/bin/busybox"),
    ("can-utils", "/usr/bin/candump"),
    ("cpio", "/usr/bin/cpio"),
    // The vcan boot runs `neurocan scope` in a tmux pane, as a person would (issue 28).
    ("tmux", "/usr/bin/tmux"),
    // The emlearn C benchmark of `cargo xtask bench` (gcc -O3).
    ("gcc", "/usr/bin/gcc"),
    ("gcc-arm-none-eabi", "/usr/bin/arm-none-eabi-objdump"),
    // Report plots: plotters' `ttf` feature links fontconfig/freetype and needs a font.
    ("libfontconfig1-dev", "/usr/include/fontconfig/fontconfig.h"),
    ("libfreetype-dev", "/usr/include/freetype2/ft2build.h"),
    (
        "fonts-dejavu-core",
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    ),
];

/// Packages from bookworm-backports.
const BACKPORTS_PACKAGES: &[(&str, &str)] = &[
    ("qemu-system-arm", "/usr/bin/qemu-system-arm"),
    ("qemu-system-x86", "/usr/bin/qemu-system-x86_64"),
];

const BACKPORTS_SOURCES: &str = "/etc/apt/sources.list.d/backports.sources";
const BACKPORTS: &str = "Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
";

fn missing(list: &[(&'static str, &str)]) -> Vec<&'static str> {
    list.iter()
        .filter(|(_, file)| !Path::new(file).exists())
        .map(|(pkg, _)| *pkg)
        .collect()
}

fn apt_install(packages: &[&str], backports: bool) -> Result<()> {
    let mut cmd = Command::new("apt-get");
    cmd.env("DEBIAN_FRONTEND", "noninteractive")
        .args(["install", "-y", "--no-install-recommends"]);
    if backports {
        cmd.args(["-t", "bookworm-backports"]);
    }
    exec(cmd.args(packages))
}

/// The cargo-fuzz release the fuzz tier was measured with.
const CARGO_FUZZ_VERSION: &str = "0.13.2";

fn answers(program: &str, args: &[&str]) -> bool {
    Command::new(program)
        .args(args)
        .env_remove("RUSTUP_TOOLCHAIN")
        .env_remove("CARGO")
        .env_remove("RUSTC")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// The nightly toolchain and cargo-fuzz for `cargo xtask fuzz` and the fuzz tier.
fn fuzz_tools() -> Result<()> {
    if !answers("cargo", &["+nightly", "--version"]) {
        exec(Command::new("rustup").args([
            "toolchain",
            "install",
            "nightly",
            "--profile",
            "minimal",
        ]))?;
    }
    if !answers("cargo", &["+nightly", "fuzz", "--version"]) {
        exec(
            Command::new("cargo")
                .env_remove("RUSTUP_TOOLCHAIN")
                .env_remove("CARGO")
                .env_remove("RUSTC")
                .args([
                    "install",
                    "cargo-fuzz",
                    "--locked",
                    "--version",
                    CARGO_FUZZ_VERSION,
                ]),
        )?;
    }
    Ok(())
}

/// The emlearn release the C-MLP comparison was measured with (its headers ship in the
/// Python package).
const EMLEARN_VERSION: &str = "0.23.2";

/// emlearn's C include directory (`emlearn.includedir`), or `None` if Python cannot import it.
fn emlearn_dir() -> Option<PathBuf> {
    let out = Command::new("python3")
        .args(["-c", "import emlearn; print(emlearn.includedir)"])
        .current_dir(std::env::temp_dir())
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    let dir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    (out.status.success() && dir.join("eml_net.h").is_file()).then_some(dir)
}

/// emlearn's C include directory, installing emlearn with pip first if Python lacks it.
pub fn emlearn_include_dir() -> Result<PathBuf> {
    if let Some(dir) = emlearn_dir() {
        return Ok(dir);
    }
    let package = format!("emlearn=={EMLEARN_VERSION}");
    exec(Command::new("python3").args(["-m", "pip", "install", "--quiet", &package]))
        .with_context(|| format!("cannot install {package} with pip"))?;
    emlearn_dir().with_context(|| {
        format!("pip installed {package}, but `import emlearn` still fails or has no eml_net.h")
    })
}

pub fn run(_args: SetupArgs) -> Result<()> {
    packages()?;
    fuzz_tools()?;
    // Only `cargo xtask bench` needs emlearn, no test tier: a failed install is said loudly
    // and does not stop the setup (the bench then fails on it with the same message).
    match emlearn_include_dir() {
        Ok(dir) => eprintln!("setup: emlearn's C headers in {}", dir.display()),
        Err(e) => eprintln!(
            "setup: WARNING: {e:#}; `cargo xtask bench` cannot compare with emlearn until it \
             installs (the test tiers do not need it)"
        ),
    }
    Ok(())
}

fn packages() -> Result<()> {
    let main = missing(MAIN_PACKAGES);
    let backports = missing(BACKPORTS_PACKAGES);
    if main.is_empty() && backports.is_empty() {
        eprintln!("setup: every package is installed");
        return Ok(());
    }
    let is_root = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false);
    if !is_root {
        bail!(
            "setup needs root to install: {} {}",
            main.join(" "),
            backports.join(" ")
        );
    }
    if !backports.is_empty() && !Path::new(BACKPORTS_SOURCES).exists() {
        std::fs::write(BACKPORTS_SOURCES, BACKPORTS)?;
    }
    exec(Command::new("apt-get").arg("update"))?;
    if !main.is_empty() {
        apt_install(&main, false)?;
    }
    if !backports.is_empty() {
        apt_install(&backports, true)?;
    }
    Ok(())
}
