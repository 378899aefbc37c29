//! Files the product writes: never half-written, and never over something that is not a file.
//!
//! [`write_atomic`] writes to a temporary file in the same folder, syncs it and renames it
//! over the target, so a reader sees the old file or the new one, never a prefix of the new
//! one, and a failed write leaves the old file as it was.
//!
//! # The rule a caller relies on
//!
//! Every writer here first checks its target with [`file_target`]: a target may be a regular
//! file (replaced), a symbolic link to a regular file (the file it points to is replaced, the
//! link stays), or a new name in an existing folder. Anything else (a device node such as
//! `/dev/full`, a FIFO, a socket, a folder, a link to one of those, a path whose folder does
//! not exist) is refused with an error that names the path and what it is, before anything
//! is written: as root a rename would otherwise replace a device node with a regular file. A
//! write that fails (a full disk) removes its temporary file and reports the error; the
//! caller names the file in its message.

use std::fs::FileType;
use std::io::{Error, ErrorKind, Write};
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// What a file type is, in words, for refusals.
pub fn describe(kind: FileType) -> &'static str {
    if kind.is_dir() {
        "a folder"
    } else if kind.is_symlink() {
        "a symbolic link"
    } else if kind.is_char_device() {
        "a character device"
    } else if kind.is_block_device() {
        "a block device"
    } else if kind.is_fifo() {
        "a FIFO"
    } else if kind.is_socket() {
        "a socket"
    } else if kind.is_file() {
        "a regular file"
    } else {
        "not a regular file"
    }
}

fn refused(what: impl std::fmt::Display) -> Error {
    Error::new(
        ErrorKind::InvalidInput,
        format!("it is {what}, not a regular file: refusing to write over it"),
    )
}

/// The path a writer may write `path` through (see the module doc): `path` itself for a
/// regular file or a new name in an existing folder, the file a symbolic link points to for
/// a link to a regular file; for anything else an error saying what the target is (the
/// caller names the path).
pub fn file_target(path: &Path) -> std::io::Result<PathBuf> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_file() => Ok(path.to_owned()),
        Ok(meta) if meta.file_type().is_symlink() => match std::fs::metadata(path) {
            Ok(target) if target.is_file() => std::fs::canonicalize(path),
            Ok(target) => Err(refused(format!(
                "a symbolic link to {}",
                describe(target.file_type())
            ))),
            Err(e) => Err(Error::new(
                e.kind(),
                format!("it is a symbolic link that cannot be followed: {e}"),
            )),
        },
        Ok(meta) => Err(refused(describe(meta.file_type()))),
        Err(e) if e.kind() == ErrorKind::NotFound => {
            let dir = path
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            match std::fs::metadata(dir) {
                Ok(meta) if meta.is_dir() => Ok(path.to_owned()),
                Ok(meta) => Err(Error::new(
                    ErrorKind::NotADirectory,
                    format!(
                        "{} is {}, not a folder",
                        dir.display(),
                        describe(meta.file_type())
                    ),
                )),
                Err(e) => Err(Error::new(
                    e.kind(),
                    format!("its folder {} cannot be used: {e}", dir.display()),
                )),
            }
        }
        Err(e) => Err(e),
    }
}

/// Create (or truncate) the file at `path` for a writer that streams into it (a capture
/// that must keep what it caught when interrupted), after the checks of [`file_target`].
pub fn create_streamed(path: &Path) -> std::io::Result<std::fs::File> {
    std::fs::File::create(file_target(path)?)
}

/// A fresh temporary path next to `path`: `.tmp-PID-N-NAME`, so it is in the same folder
/// (a rename is atomic), hidden, and keeps the extension (plotters picks the image format
/// from it).
pub fn temp_sibling(path: &Path) -> std::io::Result<PathBuf> {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other(format!("{}: no file name", path.display())))?;
    let mut tmp_name = std::ffi::OsString::from(format!(
        ".tmp-{}-{}-",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    tmp_name.push(name);
    Ok(dir.join(tmp_name))
}

/// Let `write` create the file at a temporary path next to `path`, then rename it over
/// `path`; if `write` or the rename fails the temporary file is removed and `path` is left
/// as it was. For writers that want a path (image encoders, streaming logs); `io_error`
/// turns a failure to name or rename the file into the writer's error.
pub fn replace_with<T, E>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<T, E>,
    io_error: impl Fn(std::io::Error) -> E,
) -> Result<T, E> {
    let path = file_target(path).map_err(&io_error)?;
    let tmp = temp_sibling(&path).map_err(&io_error)?;
    let result = write(&tmp).and_then(|value| {
        std::fs::rename(&tmp, &path)
            .map(|()| value)
            .map_err(&io_error)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Write `bytes` to `path` atomically (see the module doc).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    replace_with(
        path,
        |tmp| {
            let mut file = std::fs::File::create(tmp)?;
            file.write_all(bytes)?;
            file.sync_all()
        },
        |e| e,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("neurocan-fs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.bin");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new contents").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new contents");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        // A folder that does not exist: an error, nothing written.
        assert!(write_atomic(&dir.join("missing/a.bin"), b"x").is_err());
        // A writer that fails part-way leaves the old file whole and no temporary.
        let failed: std::io::Result<()> = replace_with(
            &path,
            |tmp| {
                std::fs::write(tmp, b"half")?;
                Err(std::io::Error::other("disk full"))
            },
            |e| e,
        );
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"new contents");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        // The temporary keeps the extension.
        let tmp = temp_sibling(&path).unwrap();
        assert_eq!(tmp.extension().unwrap(), "bin");
        assert_eq!(tmp.parent(), path.parent());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
