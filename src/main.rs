//! The `keepsight` binary: parse the command line, run, print errors.

use std::process::ExitCode;

fn main() -> ExitCode {
    match keepsight::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
