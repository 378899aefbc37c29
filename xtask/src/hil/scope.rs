//! The scope scenario of the rig boot (issue 28): `neurocan scope` run as a person runs it,
//! in a tmux pane against the node's real-time loop, judged from what the person would see.
//!
//! The guest (`xtask/guest/rig`, "Scenario scope") deploys the first rig's design-0 LQR
//! (`scope-deploy`), captures the pane mid-run and after the run (`HIL-PANE-BEGIN name` …
//! `HIL-PANE-END name`), presses the snapshot key and dumps the snapshot's PNG as `od` hex
//! (`HIL-HEX-BEGIN scope-snapshot` … `HIL-HEX-END`), and replays the snapshot's candump log
//! headless (`[scope-replay] SCOPE …`). Checks: both panes show the running law and the CRC
//! of the controller file the deploy step uploaded; the mid-run pane has drawn traces
//! (braille cells), answer latencies and no bad frames; the PNG decodes to an image with
//! more than the background in it; the replay counts samples and answers.

use std::collections::HashSet;

use super::{fields, Report};

/// The lines between `BEGIN-tag name` and `END-tag name`.
fn section<'a>(console: &'a str, tag: &str, name: &str) -> Option<Vec<&'a str>> {
    let begin = format!("HIL-{tag}-BEGIN {name}");
    let end = format!("HIL-{tag}-END {name}");
    let mut lines = console.lines().skip_while(|l| l.trim_end() != begin);
    lines.next()?;
    let body: Vec<&str> = lines.by_ref().take_while(|l| l.trim_end() != end).collect();
    Some(body)
}

/// Drawn braille cells (a blank braille cell, U+2800, is not drawn).
fn drawn_cells(pane: &[&str]) -> usize {
    pane.iter()
        .flat_map(|l| l.chars())
        .filter(|c| ('\u{2801}'..='\u{28FF}').contains(c))
        .count()
}

/// The bytes of an `od -A n -t x1 -v` dump.
fn unhex(lines: &[&str]) -> Option<Vec<u8>> {
    lines
        .iter()
        .flat_map(|l| l.split_whitespace())
        .map(|b| u8::from_str_radix(b, 16).ok())
        .collect()
}

/// The decoded image's size and its number of distinct pixel values.
fn decode_png(bytes: &[u8]) -> Result<(u32, u32, usize), String> {
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .map_err(|e| e.to_string())?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
    let pixel = frame.color_type.samples() * usize::from(frame.bit_depth as u8).div_ceil(8);
    let distinct: HashSet<&[u8]> = buf[..frame.buffer_size()].chunks(pixel.max(1)).collect();
    Ok((frame.width, frame.height, distinct.len()))
}

/// Judge the scope scenario.
pub fn judge(console: &str, r: &mut Report) {
    let deployed = fields(console, "[scope-deploy] DEPLOY").unwrap_or_default();
    let (Some(law), Some(crc)) = (deployed.get("law"), deployed.get("crc")) else {
        r.check(
            false,
            "scope: the scenario deployed no controller (no [scope-deploy] DEPLOY line)".into(),
        );
        return;
    };
    for name in ["mid-run", "after-run"] {
        let Some(pane) = section(console, "PANE", name) else {
            r.check(false, format!("scope: no {name} pane captured"));
            continue;
        };
        let text = pane.join("\n");
        r.check(
            text.contains(&format!("ran {law}")) && text.contains(crc),
            format!("scope: the {name} pane shows the running law {law} and its file {crc}"),
        );
        if name == "mid-run" {
            let cells = drawn_cells(&pane);
            r.check(
                cells >= 50,
                format!(
                    "scope: the mid-run pane draws the traces ({cells} braille cells, at least 50)"
                ),
            );
            let latency = pane.iter().find(|l| l.contains("latency")).unwrap_or(&"");
            r.check(
                latency.contains("median"),
                format!(
                    "scope: the mid-run pane measures answer latency: {}",
                    latency.trim()
                ),
            );
            let counters = pane.iter().find(|l| l.contains("counters")).unwrap_or(&"");
            r.check(
                counters.contains("bad frames 0"),
                format!(
                    "scope: the mid-run pane counts no bad frames: {}",
                    counters.trim()
                ),
            );
        }
    }
    match section(console, "HEX", "scope-snapshot").and_then(|l| unhex(&l)) {
        None => r.check(false, "scope: no snapshot PNG dumped".into()),
        Some(bytes) => match decode_png(&bytes) {
            Ok((w, h, distinct)) => r.check(
                w > 0 && h > 0 && distinct > 2,
                format!(
                    "scope: the snapshot key wrote a PNG that decodes ({} bytes, {w}x{h}, {distinct} distinct pixel values)",
                    bytes.len()
                ),
            ),
            Err(e) => r.check(false, format!("scope: the snapshot PNG does not decode: {e}")),
        },
    }
    let replay = fields(console, "[scope-replay] SCOPE").unwrap_or_default();
    let count = |k: &str| {
        replay
            .get(k)
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    r.check(
        count("samples") > 0 && count("answered") > 0,
        format!(
            "scope: the snapshot's candump log replays headless ({} samples, {} answered)",
            count("samples"),
            count("answered")
        ),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sections_hex_and_braille_are_read_from_a_console() {
        let console = "x\nHIL-PANE-BEGIN mid-run\nlaw ran lqr\n\u{2800}\u{28ff}\u{2847}\nHIL-PANE-END mid-run\nHIL-HEX-BEGIN s\n 89 50 4e\n 47\nHIL-HEX-END s\n";
        let pane = section(console, "PANE", "mid-run").unwrap();
        assert_eq!(pane, ["law ran lqr", "\u{2800}\u{28ff}\u{2847}"]);
        assert_eq!(drawn_cells(&pane), 2);
        assert_eq!(
            unhex(&section(console, "HEX", "s").unwrap()).unwrap(),
            [0x89, 0x50, 0x4e, 0x47]
        );
        assert!(section(console, "PANE", "after-run").is_none());
        assert!(unhex(&["zz"]).is_none());
        assert!(decode_png(&[0x89, 0x50]).is_err());
    }
}
