//! The one error type of the crate.

use std::path::PathBuf;

/// What went wrong in the model crate. Where a file is involved its path comes last.
#[derive(Debug, thiserror::Error)]
pub enum DoaeError {
    /// A configuration is inconsistent (e.g. `width` not divisible by `heads`); the message
    /// names the field to fix.
    #[error("invalid configuration: {what}")]
    Config { what: String },
    /// A configuration file could not be parsed; fix the field the parser names.
    #[error("cannot parse {format} configuration ({message}), in {path}")]
    ConfigParse { format: &'static str, message: String, path: PathBuf },
    /// Data handed to the model is unusable (an empty cloud, a tuple without hair queries, ...).
    #[error("{what}")]
    Data { what: String },
    /// A tuple file or the manifest could not be read.
    #[error(transparent)]
    Dataset(#[from] hairtool_dataset::DatasetError),
    /// Tuples of the dataset cannot be read (listed with their reasons, one per line).
    #[error("{count} tuples of the dataset cannot be read:{list}")]
    BadTuples { list: String, count: usize },
    /// A checkpoint is missing, incomplete or was written by another model configuration.
    #[error("checkpoint {what}, in {path}")]
    Checkpoint { what: String, path: PathBuf },
    /// burn could not save or load a record (model weights, optimiser state).
    #[error("burn record {action} failed: {message}, in {path}")]
    Record { action: &'static str, message: String, path: PathBuf },
    /// A file system operation failed.
    /// A file system operation failed (the cause is in the message, not also the `source`).
    #[error("{action} failed: {cause}, in {path}")]
    Io { action: &'static str, cause: std::io::Error, path: PathBuf },
    /// The backend named is not compiled into this build.
    #[error("backend `{name}` is not compiled in: rebuild with `--features {name}`")]
    BackendMissing { name: &'static str },
}

/// Shorthand for the crate's results.
pub type Result<T, E = DoaeError> = std::result::Result<T, E>;

/// Wraps an `std::io::Error` with what was being done and the path.
pub(crate) fn io_err(action: &'static str, path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> DoaeError {
    let path = path.into();
    move |cause| DoaeError::Io { action, cause, path }
}
