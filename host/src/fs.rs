//! Files the product writes: never half-written.
//!
//! [`write_atomic`] writes to a temporary file in the same folder, syncs it and renames it
//! over the target, so a reader sees the old file or the new one, never a prefix of the new
//! one, and a failed write leaves the old file as it was.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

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
    let tmp = temp_sibling(path).map_err(&io_error)?;
    let result = write(&tmp).and_then(|value| {
        std::fs::rename(&tmp, path)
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
