//! `manifest.json`: what an output folder holds, file by file (path, role, size, CRC-32).
//!
//! `neurocan train` writes it last, over the folder as the run left it, so every file in the
//! folder is listed and nothing listed is missing. A model or controller file's role is read
//! from its contents (its kind and name), not from its file name; its CRC is the one stored in
//! the file (what `neurocan status` shows once it is deployed), other files get the CRC-32 of
//! their bytes.

use std::path::{Path, PathBuf};

use neurocan_shared::model::{self, FILE_CRC};
use serde::{Deserialize, Serialize};

/// The manifest's file name.
pub const FILE: &str = "manifest.json";

/// One file of the folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    /// Path relative to the folder, `/`-separated.
    pub path: String,
    /// What it is: `model: KIND NAME`, `controller`, `report`, `figure`, `data`, `json`, `other`.
    pub role: String,
    /// Bytes.
    pub bytes: u64,
    /// The file's own CRC-32 for model files, else the CRC-32 of its bytes.
    pub crc: String,
}

fn role_of(path: &Path, bytes: &[u8]) -> (String, u32) {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext == "ncan" {
        if let Ok(file) = model::decode(bytes) {
            return (
                format!("model: {} {}", file.header.kind, file.header.name),
                file.crc,
            );
        }
        if let Ok(model::NetworkKind::Controller) = model::file_kind(bytes) {
            let crc = bytes
                .len()
                .checked_sub(4)
                .and_then(|at| bytes.get(at..))
                .and_then(|b| b.try_into().ok())
                .map_or(FILE_CRC.checksum(bytes), u32::from_le_bytes);
            return ("controller".to_owned(), crc);
        }
        return ("unreadable model file".to_owned(), FILE_CRC.checksum(bytes));
    }
    let role = match ext {
        "md" => "report",
        "png" | "svg" => "figure",
        "csv" => "data",
        "json" => "json",
        _ => "other",
    };
    (role.to_owned(), FILE_CRC.checksum(bytes))
}

/// `path` relative to `root`, `/`-separated (as the manifest lists it).
pub fn relative_path(root: &Path, path: &Path) -> String {
    let relative = path.strip_prefix(root).unwrap_or(path);
    relative
        .components()
        .map(|c| c.as_os_str().to_string_lossy())
        .collect::<Vec<_>>()
        .join("/")
}

/// The manifest entry of the file at `path` (under `root`) holding `bytes`.
pub fn entry_of(root: &Path, path: &Path, bytes: &[u8]) -> Entry {
    let (role, crc) = role_of(path, bytes);
    Entry {
        path: relative_path(root, path),
        role,
        bytes: bytes.len() as u64,
        crc: format!("{crc:#010x}"),
    }
}

fn walk(root: &Path, dir: &Path, out: &mut Vec<Entry>) -> std::io::Result<()> {
    let mut entries: Vec<_> = std::fs::read_dir(dir)?.collect::<Result<_, _>>()?;
    entries.sort_by_key(|e| e.file_name());
    for entry in entries {
        let path = entry.path();
        let name = entry.file_name();
        let hidden = name.to_string_lossy().starts_with('.');
        if hidden || name == FILE {
            continue;
        }
        if entry.file_type()?.is_dir() {
            walk(root, &path, out)?;
            continue;
        }
        let bytes = std::fs::read(&path)?;
        out.push(entry_of(root, &path, &bytes));
    }
    Ok(())
}

/// List every file under `dir` (hidden files and the manifest itself excepted).
pub fn entries(dir: &Path) -> std::io::Result<Vec<Entry>> {
    let mut out = Vec::new();
    walk(dir, dir, &mut out)?;
    Ok(out)
}

/// Write `dir/manifest.json` (atomically) and return its path.
pub fn write(dir: &Path) -> std::io::Result<PathBuf> {
    let list = entries(dir)?;
    let json = serde_json::to_vec_pretty(&list).map_err(std::io::Error::other)?;
    let path = dir.join(FILE);
    crate::fs::write_atomic(&path, &json)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::ReferenceMlp;
    use neurocan_shared::model::Activation;

    #[test]
    fn lists_every_file_with_its_role_and_the_model_s_own_crc() {
        let dir = std::env::temp_dir().join(format!("neurocan-manifest-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("data")).unwrap();
        let net = ReferenceMlp::zeros(5, 5, 2, Activation::Tanh, false);
        let file = net.to_model_file("identifier", "test");
        let bytes = file.to_bytes().unwrap();
        std::fs::write(dir.join("identifier.ncan"), &bytes).unwrap();
        std::fs::write(dir.join("report.md"), "# r\n").unwrap();
        std::fs::write(dir.join("data/cycle-1.csv"), "t\n").unwrap();
        std::fs::write(dir.join("broken.ncan"), b"NCAN").unwrap();
        write(&dir).unwrap();
        let listed = entries(&dir).unwrap();
        let paths: Vec<&str> = listed.iter().map(|e| e.path.as_str()).collect();
        assert_eq!(
            paths,
            [
                "broken.ncan",
                "data/cycle-1.csv",
                "identifier.ncan",
                "report.md"
            ]
        );
        let model = &listed[2];
        let decoded = model::decode(&bytes).unwrap();
        assert_eq!(model.crc, format!("{:#010x}", decoded.crc));
        assert!(model.role.starts_with("model: ") && model.role.ends_with("identifier"));
        assert_eq!(listed[0].role, "unreadable model file");
        assert_eq!(
            listed[3].crc,
            format!("{:#010x}", FILE_CRC.checksum(b"# r\n"))
        );
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(FILE)).unwrap()).unwrap();
        assert_eq!(json.as_array().unwrap().len(), 4);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
