//! The `cuniform` binary: parses arguments (the [`cli`] module) and calls the library.

mod cli;

fn main() -> std::process::ExitCode {
    restore_sigpipe();
    cli::main()
}

/// Let a closed pipe (`cuniform ... | head`) end the process quietly, as command-line tools do,
/// instead of Rust's default of ignoring SIGPIPE and panicking on the failed write.
#[cfg(unix)]
fn restore_sigpipe() {
    unsafe extern "C" {
        fn signal(signum: i32, handler: usize) -> usize;
    }
    const SIGPIPE: i32 = 13;
    const SIG_DFL: usize = 0;
    // SAFETY: installing the default disposition for SIGPIPE at start-up, before any thread
    // exists, is what every C program starts with; no Rust state depends on it.
    unsafe {
        signal(SIGPIPE, SIG_DFL);
    }
}

#[cfg(not(unix))]
fn restore_sigpipe() {}
