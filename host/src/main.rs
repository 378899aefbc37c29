//! `neurocan`: the NeuroCAN command line.
//!
//! An error is printed as one line on stderr (`neurocan: <what>: <why>: <cause>`, the
//! anyhow chain joined with `: `, each cause once: [`neurocan_host::cli::error_line`]) and the
//! exit status is 1.
use std::process::ExitCode;

fn main() -> ExitCode {
    match neurocan_host::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("neurocan: {}", neurocan_host::cli::error_line(&e));
            ExitCode::FAILURE
        }
    }
}
