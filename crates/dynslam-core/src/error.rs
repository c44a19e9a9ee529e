//! The error type of the core. Every fallible public function returns [`Result`].

use thiserror::Error;

/// Everything that can go wrong in the core, each variant naming the input at fault.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CoreError {
    /// Two arrays that must pair up element by element have different lengths.
    #[error("{what}: {left_name} has {left} elements but {right_name} has {right}")]
    LengthMismatch {
        /// What was being built.
        what: &'static str,
        /// Name of the first array.
        left_name: &'static str,
        /// Its length.
        left: usize,
        /// Name of the second array.
        right_name: &'static str,
        /// Its length.
        right: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{field} is not finite ({value})")]
    NotFinite {
        /// Which field, for example `pose.theta`.
        field: String,
        /// The offending value.
        value: f64,
    },
    /// A value lies outside the range its field allows.
    #[error("{field} = {value} is out of range: {expected}")]
    OutOfRange {
        /// Which field, for example `lidar.step_deg`.
        field: String,
        /// The offending value.
        value: f64,
        /// What the field allows, in words.
        expected: String,
    },
    /// A world or scenario description that cannot be read.
    #[error("world {source_name}: {message}")]
    World {
        /// The file or built-in scenario the description came from.
        source_name: String,
        /// What is wrong, with line and column where the parser gives them.
        message: String,
    },
    /// A configuration that cannot be read.
    #[error("{source_name}: {message}")]
    Config {
        /// Where the configuration came from.
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// A scan or measurement older than the one before it.
    #[error("scan {index}: stamp {stamp} is earlier than the previous stamp {previous}")]
    TimeWentBack {
        /// The previous stamp.
        previous: f64,
        /// The offending stamp.
        stamp: f64,
        /// Index of the offending scan.
        index: usize,
    },
    /// A built-in scenario name that does not exist.
    #[error("unknown scenario {name:?}; known: {known}")]
    UnknownScenario {
        /// The name asked for.
        name: String,
        /// The names that exist, comma separated.
        known: String,
    },
}

/// Shorthand for results of the core.
pub type Result<T> = std::result::Result<T, CoreError>;

/// Returns `value` if it is finite, or a [`CoreError::NotFinite`] naming `field`.
pub fn finite(field: &str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(CoreError::NotFinite { field: field.to_string(), value })
    }
}
