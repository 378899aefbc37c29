//! `neurocan`: the NeuroCAN command line.
fn main() -> anyhow::Result<()> {
    neurocan_host::cli::run()
}
