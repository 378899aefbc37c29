//! Cortex-M images: building a thumb binary with this machine's cross toolchain, and its
//! flash and RAM footprint. `cargo xtask qemu` (the QEMU image), `cargo xtask flash` (the
//! board image) and the thumb build tier use it; it uses nothing of theirs.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use object::{Object, ObjectSection, SectionFlags, SectionKind};

use crate::util::{exec, root, CrossToolchain};

/// The Cortex-M target the no_std crates must build for.
pub const THUMB_TARGET: &str = "thumbv7em-none-eabihf";

/// Bytes an image occupies in flash and in RAM, from its ELF section headers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageSize {
    /// Code and read-only data plus the initial values of `.data`: what is programmed.
    pub flash: u64,
    /// Statically allocated RAM (`.data`, `.bss`, `.uninit`); the stack comes on top.
    pub ram: u64,
}

/// Read the flash and RAM footprint of the ELF at `path`; sections at or above
/// `ram_origin` count as RAM.
pub fn image_size(path: &Path, ram_origin: u64) -> Result<ImageSize> {
    let data = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let file = object::File::parse(&*data)
        .with_context(|| format!("{} is not an ELF file", path.display()))?;
    let mut size = ImageSize { flash: 0, ram: 0 };
    for section in file.sections() {
        let SectionFlags::Elf { sh_flags } = section.flags() else {
            continue;
        };
        if sh_flags & u64::from(object::elf::SHF_ALLOC) == 0 {
            continue;
        }
        let in_ram = section.address() >= ram_origin;
        let has_bytes = section.kind() != SectionKind::UninitializedData;
        if has_bytes {
            size.flash += section.size();
        }
        if in_ram {
            size.ram += section.size();
        }
    }
    Ok(size)
}

/// Build binary `bin` of the workspace at `dir` for the thumb target in release mode, with
/// the toolchain this machine has; returns its path.
///
/// Both image workspaces build into one target directory (`target/thumb-images`), so the
/// second reuses what they share (`core` built from source, nalgebra, libm, the firmware).
pub fn build_image(dir: &Path, bin: &str, envs: &[(&str, &Path)]) -> Result<PathBuf> {
    let toolchain = CrossToolchain::detect(THUMB_TARGET)?;
    let target_dir = root().join("target/thumb-images");
    let mut cmd = toolchain.cargo(dir, "build", THUMB_TARGET);
    cmd.args(["--release", "--bin", bin])
        .env("CARGO_TARGET_DIR", &target_dir);
    for (key, value) in envs {
        cmd.env(key, value);
    }
    exec(&mut cmd)?;
    let elf = target_dir.join(THUMB_TARGET).join("release").join(bin);
    if !elf.exists() {
        bail!("the build succeeded but {} is missing", elf.display());
    }
    Ok(elf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_size_reads_a_real_elf() {
        // The test binary itself is an ELF file: with RAM "starting" above every address
        // its allocated sections count as flash only; with RAM at 0, `.bss` counts as RAM.
        let exe = std::env::current_exe().unwrap();
        let all_flash = image_size(&exe, u64::MAX).unwrap();
        assert!(all_flash.flash > 0);
        assert_eq!(all_flash.ram, 0);
        let all_ram = image_size(&exe, 0).unwrap();
        assert_eq!(all_ram.flash, all_flash.flash);
        assert!(all_ram.ram >= all_ram.flash, "RAM also counts .bss");
        assert!(image_size(Path::new("Cargo.toml"), 0).is_err());
    }
}
