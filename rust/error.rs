//! The one error type of the core. `python.rs` maps each variant to a Python exception class.

use thiserror::Error;

/// Every failure the core reports. Messages name the offending field, tensor or file.
#[derive(Debug, Error)]
pub enum CoreError {
    /// Wrong number of dimensions, wrong width or mismatched batch sizes.
    #[error("{0}")]
    Shape(String),
    /// Values outside their domain: NaN/Inf, progress outside [0, 100], bad boundaries, empty input.
    #[error("{0}")]
    Value(String),
    /// An inconsistent or out-of-range configuration.
    #[error("{0}")]
    Config(String),
    /// A model file that cannot be used: corrupt, truncated, missing tensors, unknown version.
    #[error("{0}")]
    ModelFile(String),
    /// An operating-system error while reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T> = std::result::Result<T, CoreError>;

/// Shorthand constructors, so call sites read as `shape_err!("...")`.
#[macro_export]
macro_rules! shape_err {
    ($($arg:tt)*) => { $crate::error::CoreError::Shape(format!($($arg)*)) };
}
#[macro_export]
macro_rules! value_err {
    ($($arg:tt)*) => { $crate::error::CoreError::Value(format!($($arg)*)) };
}
#[macro_export]
macro_rules! config_err {
    ($($arg:tt)*) => { $crate::error::CoreError::Config(format!($($arg)*)) };
}
#[macro_export]
macro_rules! file_err {
    ($($arg:tt)*) => { $crate::error::CoreError::ModelFile(format!($($arg)*)) };
}
