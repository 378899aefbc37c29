//! Puts `memory.x` where cortex-m-rt's `link.x` finds it, points the image at the trained
//! controllers to embed, and rebuilds when any of them or an embedded golden file changes.
use std::path::PathBuf;

fn main() {
    // The trained controllers (see src/trained.rs): the module `neurocan twin --emit-rust`
    // wrote, or an empty one, so a plain build still works (`cargo xtask qemu` refuses a run
    // without trained sections).
    println!("cargo:rerun-if-env-changed=NEUROCAN_TRAINED_RS");
    let out_dir = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let trained = match std::env::var_os("NEUROCAN_TRAINED_RS") {
        Some(path) => {
            let path = PathBuf::from(path);
            println!("cargo:rerun-if-changed={}", path.display());
            path
        }
        None => {
            let stub = out_dir.join("trained-none.rs");
            std::fs::write(
                &stub,
                "pub const PLANT: FurutaParams = neurocan_shared::plant::furuta::THESIS_LAB;\n\
                 pub const ACTUATION: Actuation = Actuation::Torque;\n\
                 pub const SAMPLE_PERIOD: f64 = 0.01;\npub const SUBSTEPS: u32 = 10;\n\
                 pub const SCENARIOS: [Scenario; 0] = [];\n\
                 pub static N_U: &[u8] = &[];\npub static N_CR: &[u8] = &[];\n\
                 pub static MODEL: &[u8] = &[];\n\
                 pub static CONTROLLERS: [(&str, &[u8]); 0] = [];\n",
            )
            .expect("write the empty trained module");
            stub
        }
    };
    println!("cargo:rustc-env=NEUROCAN_TRAINED_RS={}", trained.display());
    std::fs::copy("memory.x", out_dir.join("memory.x")).expect("copy memory.x to OUT_DIR");
    println!("cargo:rustc-link-search={}", out_dir.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=../../tests/golden");
    println!("cargo:rerun-if-changed=golden");
}
