//! Helpers shared by the end-to-end tests of the `cuniform` binary.

use std::process::{Command, Output};

/// Run the binary with `args`.
pub fn cuniform(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cuniform"))
        .args(args)
        .output()
        .expect("binary runs")
}

/// The one JSON object a successful command printed (panics with its stderr otherwise).
pub fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}
