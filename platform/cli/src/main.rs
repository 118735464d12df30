//! The `oclab` binary: everything is in the library, so tests run the same code.
fn main() -> std::process::ExitCode {
    std::process::ExitCode::from(oclab_cli::run(std::env::args_os()))
}
