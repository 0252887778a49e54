//! The `keepsight` binary: the command line (`keepsight::cli`) and its
//! process shell (`keepsight::shell`).

fn main() -> std::process::ExitCode {
    keepsight::cli::main()
}
