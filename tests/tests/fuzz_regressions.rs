//! Every checked-in fuzz input (`fuzz/regressions/TARGET/`: seeds and the inputs of crashes
//! found and fixed) through its harness on the stable toolchain: each harness panics where
//! its invariant fails, so a crash found once stays fixed here as well as in the fuzz tier.

use std::path::Path;

use neurocan_tests::fuzz::TARGETS;

#[test]
fn every_regression_input_passes_its_harness() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/regressions");
    for (name, run) in TARGETS {
        let dir = root.join(name);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e} (every target keeps its inputs)", dir.display()))
            .map(|entry| entry.unwrap().path())
            .collect();
        inputs.sort();
        assert!(
            !inputs.is_empty(),
            "{}: no regression inputs",
            dir.display()
        );
        for input in inputs {
            let bytes = std::fs::read(&input).unwrap();
            let outcome = std::panic::catch_unwind(|| run(&bytes));
            assert!(
                outcome.is_ok(),
                "{name}: {} fails its harness",
                input.display()
            );
        }
    }
}

#[test]
fn every_fuzz_target_has_a_harness() {
    // The binaries `fuzz/Cargo.toml` declares are the harnesses `TARGETS` lists.
    let manifest =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/Cargo.toml"))
            .unwrap();
    let mut declared: Vec<&str> = manifest
        .lines()
        .filter_map(|l| l.strip_prefix("name = \""))
        .filter_map(|l| l.strip_suffix('"'))
        .filter(|n| *n != "neurocan-fuzz")
        .collect();
    declared.sort_unstable();
    let mut listed: Vec<&str> = TARGETS.iter().map(|(n, _)| *n).collect();
    listed.sort_unstable();
    assert_eq!(declared, listed);
}
