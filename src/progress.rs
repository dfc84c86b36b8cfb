//! Progress bars for long stages (hidden when stderr is not a terminal, so CI logs stay clean).
//!
//! With the `progress` feature (on by default) a [`Bar`] is an `indicatif` progress bar;
//! without it, every bar is hidden and costs nothing.

#[cfg(feature = "progress")]
use indicatif::{ProgressBar, ProgressStyle};
use std::borrow::Cow;

/// A progress bar: drawn on stderr when asked for and the `progress` feature is on.
#[derive(Debug, Clone)]
pub struct Bar {
    #[cfg(feature = "progress")]
    inner: ProgressBar,
}

impl Bar {
    /// A bar that draws nothing.
    pub fn hidden() -> Self {
        Self {
            #[cfg(feature = "progress")]
            inner: ProgressBar::hidden(),
        }
    }

    /// Advance by `n` steps.
    #[inline]
    pub fn inc(&self, n: u64) {
        #[cfg(feature = "progress")]
        self.inner.inc(n);
        #[cfg(not(feature = "progress"))]
        let _ = n;
    }

    /// Show `msg` after the bar.
    pub fn set_message(&self, msg: impl Into<Cow<'static, str>>) {
        #[cfg(feature = "progress")]
        self.inner.set_message(msg);
        #[cfg(not(feature = "progress"))]
        let _ = msg.into();
    }

    /// Remove the bar from the terminal.
    pub fn finish_and_clear(&self) {
        #[cfg(feature = "progress")]
        self.inner.finish_and_clear();
    }
}

/// A progress bar of `len` steps labelled `label`; a hidden one when `show` is false (or the
/// `progress` feature is off).
pub fn bar(len: u64, label: &str, show: bool) -> Bar {
    #[cfg(feature = "progress")]
    {
        if !show {
            return Bar::hidden();
        }
        let pb = ProgressBar::new(len);
        pb.set_style(
            ProgressStyle::with_template(
                "{prefix:>14} [{bar:30}] {pos}/{len} {elapsed_precise} {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        pb.set_prefix(label.to_string());
        Bar { inner: pb }
    }
    #[cfg(not(feature = "progress"))]
    {
        let _ = (len, label, show);
        Bar::hidden()
    }
}
