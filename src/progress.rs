//! Progress bars for long stages (hidden when stderr is not a terminal, so CI logs stay clean).

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar of `len` steps labelled `label`; a hidden one when `show` is false.
pub fn bar(len: u64, label: &str, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} {elapsed_precise} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}
