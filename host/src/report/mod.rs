//! The experiment report: Markdown sections with tables and PNG figures, written into one
//! output folder.
//!
//! Every pipeline stage appends its own [`Section`] (identification now, controllers
//! later) and draws its plots with [`plot`]; [`Report::write`] writes `report.md` next to the
//! figures, which it links by file name, so the folder can be moved as a whole.

pub mod plot;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A figure: a PNG in the output folder and its caption.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File name inside the output folder.
    pub file: String,
    /// One-line caption.
    pub caption: String,
}

/// One section of the report.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Section {
    /// Heading (level 2).
    pub title: String,
    /// Markdown body.
    pub body: String,
    /// Figures shown after the body.
    pub figures: Vec<Figure>,
}

impl Section {
    /// An empty section with a title.
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            ..Self::default()
        }
    }

    /// Append a paragraph.
    pub fn paragraph(&mut self, text: impl AsRef<str>) -> &mut Self {
        self.body.push_str(text.as_ref().trim_end());
        self.body.push_str("\n\n");
        self
    }

    /// Append a table; every row must have as many cells as the header.
    pub fn table<S: AsRef<str>>(&mut self, header: &[&str], rows: &[Vec<S>]) -> &mut Self {
        self.body.push_str(&markdown_table(header, rows));
        self.body.push('\n');
        self
    }

    /// Append a figure.
    pub fn figure(&mut self, file: impl Into<String>, caption: impl Into<String>) -> &mut Self {
        self.figures.push(Figure {
            file: file.into(),
            caption: caption.into(),
        });
        self
    }
}

/// A cell as GFM table text: a `|` in it (as in `|α|`) would end the cell, so it is escaped.
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// A GitHub-flavoured Markdown table; `|` inside a cell is escaped, so every row has the
/// header's number of cells.
pub fn markdown_table<S: AsRef<str>>(header: &[&str], rows: &[Vec<S>]) -> String {
    let mut out = String::new();
    let header: Vec<String> = header.iter().map(|h| cell(h)).collect();
    let _ = writeln!(out, "| {} |", header.join(" | "));
    let _ = writeln!(
        out,
        "|{}|",
        header.iter().map(|_| "---").collect::<Vec<_>>().join("|")
    );
    for row in rows {
        let cells: Vec<String> = row.iter().map(|c| cell(c.as_ref())).collect();
        let _ = writeln!(out, "| {} |", cells.join(" | "));
    }
    out
}

/// The whole report.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// Level-1 title.
    pub title: String,
    /// Warnings shown first, under the title, one per line.
    pub banner: Vec<String>,
    /// Text under the title.
    pub preamble: String,
    /// Sections in order.
    pub sections: Vec<Section>,
}

impl Report {
    /// An empty report.
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            ..Self::default()
        }
    }

    /// Append a section (stages call this).
    pub fn push(&mut self, section: Section) {
        self.sections.push(section);
    }

    /// The Markdown text.
    pub fn to_markdown(&self) -> String {
        let mut out = format!("# {}\n\n", self.title);
        for line in &self.banner {
            let _ = writeln!(out, "> {line}\n>");
        }
        if !self.banner.is_empty() {
            out.push('\n');
        }
        if !self.preamble.is_empty() {
            out.push_str(self.preamble.trim_end());
            out.push_str("\n\n");
        }
        for s in &self.sections {
            let _ = write!(out, "## {}\n\n{}", s.title, s.body);
            for f in &s.figures {
                let _ = write!(out, "![{}]({})\n\n*{}*\n\n", f.caption, f.file, f.caption);
            }
        }
        out
    }

    /// Write `report.md` into `dir` and return its path.
    pub fn write(&self, dir: &Path) -> std::io::Result<PathBuf> {
        let path = dir.join("report.md");
        std::fs::write(&path, self.to_markdown())?;
        Ok(path)
    }
}

/// A number for a table: 3 significant digits, scientific when small or large.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e4).contains(&a) {
        format!("{v:.2e}")
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_has_sections_tables_and_figures() {
        let mut r = Report::new("T");
        let mut s = Section::new("Identification");
        s.paragraph("Text.")
            .table(&["a", "b"], &[vec!["1".to_string(), "2".to_string()]])
            .figure("x.png", "Caption");
        r.push(s);
        let md = r.to_markdown();
        assert!(md.contains("## Identification\n\nText.\n\n| a | b |\n|---|---|\n| 1 | 2 |\n"));
        assert!(md.contains("![Caption](x.png)"));
        assert_eq!(num(0.00001234), "1.23e-5");
        assert_eq!(num(12.3456), "12.346");
    }
}
