//! Crate-wide error type.
//!
//! Every failure a user can cause (bad config, bad file, impossible parameter) maps to a variant
//! that names the offending field or file, so the CLI can print it and exit with code 2.

use std::path::PathBuf;

/// All errors produced by the library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value is missing, malformed or out of range.
    #[error("invalid config field `{field}`: {message}")]
    Config {
        /// Dotted path of the offending field, e.g. `grid.heading_bins`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// A TOML document could not be parsed.
    #[error("cannot parse config {path}: {message}")]
    Parse {
        /// File being parsed (or `<string>`).
        path: PathBuf,
        /// Parser message (includes the field and line).
        message: String,
    },
    /// A binary file has the wrong magic, version or layout.
    #[error("bad file {path}: {message}")]
    Format {
        /// File being read.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// An argument or input value is invalid (NaN state, empty set, impossible request).
    #[error("invalid input: {0}")]
    Input(String),
    /// An artefact (level sets, flow, model, bank) was made for another vehicle or time step
    /// than the one it is used with; the message names both.
    #[error("vehicle mismatch: {0}")]
    Mismatch(String),
    /// An I/O error, with the path involved.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// File or directory involved.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
}

impl Error {
    /// Shorthand for a [`Error::Config`] error.
    pub fn config(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Config {
            field: field.into(),
            message: message.into(),
        }
    }

    /// Shorthand for a [`Error::Format`] error.
    pub fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            message: message.into(),
        }
    }

    /// Shorthand for an [`Error::Io`] error.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result alias used throughout the crate.
pub type Result<T> = std::result::Result<T, Error>;
