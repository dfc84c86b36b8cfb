//! The `cuniform` binary: parses arguments and calls the library (see [`cuniform::cli`]).

fn main() -> std::process::ExitCode {
    cuniform::cli::main()
}
