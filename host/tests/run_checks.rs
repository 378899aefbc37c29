//! A run that fails its checks says so: a banner at the top of the report, and an error from
//! `pipeline::run` (a non-zero exit of `neurocan train`) unless the config expects it.

use neurocan_host::pipeline::{self, ExperimentConfig, PipelineError};

fn config(extra: &str) -> ExperimentConfig {
    // A short run; a torque limit of 0.5 N·m cannot catch the thesis-lab pendulum from 30°
    // (the report's LQR needs a peak of about 26 N·m), so every controller falls.
    let text = format!(
        "{extra}\n[excitation]\namplitudes = [2.0]\n[training]\nmax_epochs = 5\nrestarts = 1\n\
         [control]\ntorque_limit = 0.5\nmax_epochs = 5\ninverse_samples = 200\n\
         [demos]\nenabled = false\n"
    );
    ExperimentConfig::parse(&text, "test", std::path::Path::new(".")).unwrap()
}

#[test]
fn every_controller_falling_fails_the_run_unless_expected() {
    let dir = std::env::temp_dir().join(format!("neurocan-checks-{}", std::process::id()));
    let err = pipeline::run(config(""), &dir, false)
        .map(|_| ())
        .unwrap_err();
    let PipelineError::Checks { failures, .. } = &err else {
        panic!("expected a failed check, got {err}");
    };
    assert!(
        failures
            .iter()
            .any(|f| f.contains("every controller lets the pendulum fall")),
        "{failures:?}"
    );
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let banner = report.lines().nth(2).unwrap_or_default();
    assert!(banner.starts_with("> **Failed**: "), "{banner}");
    assert!(err.to_string().contains("failures_expected"), "{err}");

    let ctx = pipeline::run(config("failures_expected = true"), &dir, false).unwrap();
    assert!(ctx.warnings.iter().any(|w| w.fatal));
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("> **Failed**: "));
    assert_tables_are_gfm(&report);
    std::fs::remove_dir_all(&dir).ok();
}

/// Every table of `markdown` is a GFM table to a real Markdown parser (pulldown-cmark, tables
/// extension): as many tables parse as the text has delimiter rows, and every row has the
/// header's number of cells.
fn assert_tables_are_gfm(markdown: &str) {
    use pulldown_cmark::{Event, Options, Parser, Tag, TagEnd};
    let delimiter_rows = markdown
        .lines()
        .filter(|l| l.starts_with("|---") || l.starts_with("| ---"))
        .count();
    let mut tables = 0;
    let (mut header_cells, mut cells) = (0usize, 0usize);
    for event in Parser::new_ext(markdown, Options::ENABLE_TABLES) {
        match event {
            Event::Start(Tag::Table(_)) => tables += 1,
            Event::Start(Tag::TableHead) => cells = 0,
            Event::End(TagEnd::TableHead) => header_cells = cells,
            Event::Start(Tag::TableRow) => cells = 0,
            Event::End(TagEnd::TableRow) => {
                assert_eq!(cells, header_cells, "table {tables}: a row's cells");
            }
            Event::Start(Tag::TableCell) => cells += 1,
            _ => {}
        }
    }
    assert!(tables > 3, "the report has its tables ({tables})");
    assert_eq!(
        tables, delimiter_rows,
        "every delimiter row starts a table that parses"
    );
}

#[test]
fn a_pipe_in_a_cell_keeps_the_table_whole() {
    let mut section = neurocan_host::report::Section::new("s");
    section.table(
        &["law", "final |α| (rad)"],
        &[vec!["PD", "0.1"], vec!["LQR", "|x|"]],
    );
    let mut report = neurocan_host::report::Report::new("t");
    for _ in 0..4 {
        report.push(section.clone());
    }
    assert_tables_are_gfm(&report.to_markdown());
}
