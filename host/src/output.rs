//! Output folders: a command that writes a folder (`neurocan train`, `demo`, `study`, `nets`)
//! builds it in a staging folder next to its `--out` and then publishes it there.
//!
//! # The rule a caller relies on
//!
//! A folder is replaced only when NeuroCAN can tell it is its own output: it does not exist,
//! it is empty, or its `manifest.json` (see [`crate::manifest`]) lists every file in it with
//! the size and CRC NeuroCAN wrote (a sub-folder with a manifest of its own, such as
//! `out/demos` from `neurocan demo`, is checked against that one). Anything else (a file the
//! manifest does not list, a listed file changed since, a symbolic link, a device node, a
//! path that is not a folder at all) is refused with an error naming the path and the first
//! thing that is not NeuroCAN's, and nothing is changed. [`Staging::new`] checks before the
//! run starts, so a user does not wait for a run that cannot be published, and
//! [`Staging::publish`] checks again right before it replaces the folder. The only temporary
//! names it tolerates are its own (`.tmp-PID-N-NAME`, see [`crate::fs::temp_sibling`]).
//!
//! There is no option to override the check: to reuse a folder that holds other files,
//! remove them or choose another `--out`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::manifest::{self, Entry};

/// Why an output folder cannot be used.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The path exists and is not a folder.
    #[error("{path} is {what}, not a folder NeuroCAN wrote: refusing to replace it")]
    NotAFolder {
        /// The `--out` path.
        path: PathBuf,
        /// What it is instead.
        what: &'static str,
    },
    /// The folder holds something NeuroCAN did not write.
    #[error(
        "{folder} holds {file}, which {why}: NeuroCAN replaces only a folder it wrote itself \
         (new, empty, or with every file listed unchanged in its manifest.json); nothing was \
         changed. Remove what is not NeuroCAN's or choose another --out"
    )]
    Foreign {
        /// The `--out` folder.
        folder: PathBuf,
        /// The first file or folder that is not NeuroCAN's.
        file: PathBuf,
        /// Why it is not.
        why: &'static str,
    },
    /// A file-system operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The path it failed on.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Whether `name` is one of [`crate::fs::temp_sibling`]'s temporary names.
fn is_own_temporary(name: &str) -> bool {
    let Some(rest) = name.strip_prefix(".tmp-") else {
        return false;
    };
    let mut parts = rest.splitn(3, '-');
    let digits =
        |p: Option<&str>| p.is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
    digits(parts.next()) && digits(parts.next()) && parts.next().is_some_and(|n| !n.is_empty())
}

/// Check that the folder `dir` may be replaced by a NeuroCAN run (see the module doc).
pub fn check_replaceable(dir: &Path) -> Result<(), OutputError> {
    let meta = match std::fs::symlink_metadata(dir) {
        Ok(meta) => meta,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io(dir)(e)),
    };
    if !meta.file_type().is_dir() {
        return Err(OutputError::NotAFolder {
            path: dir.to_owned(),
            what: crate::fs::describe(meta.file_type()),
        });
    }
    check_owned(dir, dir)
}

/// The manifest of `dir`, by relative path, or `None` if it has none that reads.
fn read_manifest(dir: &Path) -> Option<HashMap<String, Entry>> {
    let text = std::fs::read(dir.join(manifest::FILE)).ok()?;
    let list: Vec<Entry> = serde_json::from_slice(&text).ok()?;
    Some(list.into_iter().map(|e| (e.path.clone(), e)).collect())
}

/// Check every file under `dir` against its manifest (`top` is the `--out` folder, for
/// messages).
fn check_owned(top: &Path, dir: &Path) -> Result<(), OutputError> {
    let listed = read_manifest(dir);
    walk_checked(top, dir, dir, listed.as_ref())
}

fn walk_checked(
    top: &Path,
    root: &Path,
    dir: &Path,
    listed: Option<&HashMap<String, Entry>>,
) -> Result<(), OutputError> {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .map_err(io(dir))?
        .collect::<Result<_, _>>()
        .map_err(io(dir))?;
    entries.sort_by_key(|e| e.file_name());
    let foreign = |path: PathBuf, why| OutputError::Foreign {
        folder: top.to_owned(),
        file: path,
        why,
    };
    for entry in entries {
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if is_own_temporary(&name) || (dir == root && name == manifest::FILE) {
            continue;
        }
        let kind = entry.file_type().map_err(io(&path))?;
        if kind.is_symlink() {
            return Err(foreign(path, "is a symbolic link"));
        }
        if kind.is_dir() {
            if read_manifest(&path).is_some() {
                // A folder published on its own (`neurocan demo --out out/demos`).
                check_owned(top, &path)?;
            } else {
                walk_checked(top, root, &path, listed)?;
            }
            continue;
        }
        if !kind.is_file() {
            return Err(foreign(path, "is not a regular file"));
        }
        let Some(listed) = listed else {
            return Err(foreign(path, "is not listed in a NeuroCAN manifest.json"));
        };
        let relative = manifest::relative_path(root, &path);
        let Some(expected) = listed.get(&relative) else {
            return Err(foreign(path, "is not listed in the folder's manifest.json"));
        };
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        let actual = manifest::entry_of(root, &path, &bytes);
        if actual.bytes != expected.bytes || actual.crc != expected.crc {
            return Err(foreign(path, "was changed since NeuroCAN wrote it"));
        }
    }
    Ok(())
}

/// A folder being written, to be published over its `--out` when the run succeeds.
#[derive(Debug)]
pub struct Staging {
    out: PathBuf,
    staging: PathBuf,
}

impl Staging {
    /// Check that `out` may be replaced, create its parent folders and an empty staging
    /// folder next to it.
    pub fn new(out: &Path) -> Result<Self, OutputError> {
        check_replaceable(out)?;
        if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(io(parent))?;
        }
        let staging = crate::fs::temp_sibling(out).map_err(io(out))?;
        std::fs::create_dir(&staging).map_err(io(&staging))?;
        Ok(Self {
            out: out.to_owned(),
            staging,
        })
    }

    /// Where the run writes.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// The folder it will be published to.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Write the staging folder's manifest (for commands whose run does not write one).
    pub fn write_manifest(&self) -> Result<(), OutputError> {
        manifest::write(&self.staging)
            .map(|_| ())
            .map_err(io(&self.staging.join(manifest::FILE)))
    }

    /// Replace `out` with the staging folder (checked again first; the old folder is moved
    /// aside, the new one put in place, then the old one removed, so `out` is always either
    /// the old run or the new one).
    pub fn publish(self) -> Result<PathBuf, OutputError> {
        let out = self.out.clone();
        self.publish_to(&out)
    }

    /// Publish to `target` instead of `out` (a failed run's `out.failed`). On an error the
    /// staging folder is left where it is, and the error says so through its path.
    pub fn publish_to(self, target: &Path) -> Result<PathBuf, OutputError> {
        check_replaceable(target)?;
        if std::fs::symlink_metadata(target).is_ok() {
            let old = crate::fs::temp_sibling(target).map_err(io(target))?;
            std::fs::rename(target, &old).map_err(io(target))?;
            if let Err(e) = std::fs::rename(&self.staging, target) {
                // Put the old run back where it was.
                let _ = std::fs::rename(&old, target);
                return Err(io(target)(e));
            }
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        } else {
            std::fs::rename(&self.staging, target).map_err(io(target))?;
        }
        Ok(target.to_owned())
    }

    /// Remove the staging folder (a run that wrote nothing worth keeping).
    pub fn discard(self) -> Result<(), OutputError> {
        std::fs::remove_dir_all(&self.staging).map_err(io(&self.staging))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("neurocan-output-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn run_into(out: &Path, files: &[(&str, &str)]) -> Result<PathBuf, OutputError> {
        let staging = Staging::new(out)?;
        for (name, text) in files {
            let path = staging.path().join(name);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, text).unwrap();
        }
        staging.write_manifest()?;
        staging.publish()
    }

    fn listing(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_new_or_empty_or_own_folder_is_replaced_whole() {
        let dir = scratch("own");
        let out = dir.join("run");
        run_into(&out, &[("report.md", "one"), ("data/a.csv", "1")]).unwrap();
        assert_eq!(listing(&out), ["data", "manifest.json", "report.md"]);
        run_into(&out, &[("report.md", "two")]).unwrap();
        assert_eq!(listing(&out), ["manifest.json", "report.md"]);
        assert_eq!(
            std::fs::read_to_string(out.join("report.md")).unwrap(),
            "two"
        );
        // An empty folder is free to use.
        let empty = dir.join("empty");
        std::fs::create_dir(&empty).unwrap();
        run_into(&empty, &[("report.md", "x")]).unwrap();
        // No staging folder is left behind.
        assert_eq!(listing(&dir), ["empty", "run"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_user_s_folder_is_refused_and_left_as_it_was() {
        let dir = scratch("foreign");
        let out = dir.join("thatfolder");
        std::fs::create_dir_all(out.join("src")).unwrap();
        std::fs::write(out.join("precious.txt"), "mine").unwrap();
        std::fs::write(out.join("src/main.c"), "int main;").unwrap();
        let err = run_into(&out, &[("report.md", "x")]).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("precious.txt") && text.contains("nothing was changed"),
            "{text}"
        );
        assert_eq!(listing(&out), ["precious.txt", "src"]);
        assert_eq!(
            std::fs::read_to_string(out.join("src/main.c")).unwrap(),
            "int main;"
        );
        assert_eq!(listing(&dir), ["thatfolder"], "no staging folder left");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_own_folder_with_a_user_s_file_added_or_a_file_changed_is_refused() {
        let dir = scratch("mixed");
        let out = dir.join("run");
        run_into(&out, &[("report.md", "one"), ("data/a.csv", "1")]).unwrap();
        std::fs::write(out.join("data/notes.txt"), "mine").unwrap();
        let err = check_replaceable(&out).unwrap_err().to_string();
        assert!(
            err.contains("notes.txt") && err.contains("not listed"),
            "{err}"
        );
        std::fs::remove_file(out.join("data/notes.txt")).unwrap();
        check_replaceable(&out).unwrap();
        std::fs::write(out.join("report.md"), "edited by hand").unwrap();
        let err = check_replaceable(&out).unwrap_err().to_string();
        assert!(
            err.contains("report.md") && err.contains("changed"),
            "{err}"
        );
        // A deleted file is not a problem: nothing of the user's is lost.
        std::fs::remove_file(out.join("report.md")).unwrap();
        check_replaceable(&out).unwrap();
        // A hidden file that is not one of NeuroCAN's temporaries is the user's.
        std::fs::write(out.join(".gitignore"), "*").unwrap();
        assert!(check_replaceable(&out).is_err());
        std::fs::remove_file(out.join(".gitignore")).unwrap();
        std::fs::write(out.join(".tmp-12-3-report.md"), "half").unwrap();
        check_replaceable(&out).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_nested_published_folder_counts_as_own() {
        let dir = scratch("nested");
        let out = dir.join("out");
        run_into(&out, &[("report.md", "train")]).unwrap();
        run_into(&out.join("demos"), &[("report.md", "demos")]).unwrap();
        check_replaceable(&out).unwrap();
        std::fs::write(out.join("demos/mine.txt"), "x").unwrap();
        assert!(check_replaceable(&out).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn links_files_and_non_folders_are_refused() {
        let dir = scratch("links");
        let target = dir.join("elsewhere");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("keep.txt"), "x").unwrap();
        let link = dir.join("link");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let err = check_replaceable(&link).unwrap_err().to_string();
        assert!(err.contains("symbolic link"), "{err}");
        let file = dir.join("file.txt");
        std::fs::write(&file, "x").unwrap();
        let err = check_replaceable(&file).unwrap_err().to_string();
        assert!(err.contains("regular file"), "{err}");
        // A link inside an own folder is not the program's either.
        let out = dir.join("run");
        run_into(&out, &[("report.md", "x")]).unwrap();
        std::os::unix::fs::symlink(&target, out.join("data")).unwrap();
        assert!(check_replaceable(&out).is_err());
        assert_eq!(listing(&target), ["keep.txt"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn own_temporary_names_are_recognised() {
        assert!(is_own_temporary(".tmp-123-0-report.md"));
        assert!(!is_own_temporary(".tmp-abc-0-report.md"));
        assert!(!is_own_temporary(".tmp-1-2-"));
        assert!(!is_own_temporary(".tmpfile"));
        assert!(!is_own_temporary("tmp-1-2-x"));
    }
}
