//! One error type for the whole core. Every variant names the offending argument, field or file,
//! so the Python bindings can turn it into a `ValueError` / `OSError` that tells the user what to fix.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A caller-supplied argument is malformed (shape, range, non-finite value).
    #[error("{name}: {msg}")]
    InvalidArgument { name: String, msg: String },
    /// A file could not be read.
    #[error("{}: {msg}", path.display())]
    Io { path: PathBuf, msg: String },
    /// A file was read but its content is malformed.
    #[error("{}: {msg}", path.display())]
    Parse { path: PathBuf, msg: String },
}

impl Error {
    pub fn arg(name: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::InvalidArgument {
            name: name.into(),
            msg: msg.into(),
        }
    }
    pub fn io(path: impl Into<PathBuf>, msg: impl std::fmt::Display) -> Self {
        Error::Io {
            path: path.into(),
            msg: msg.to_string(),
        }
    }
    pub fn parse(path: impl Into<PathBuf>, msg: impl std::fmt::Display) -> Self {
        Error::Parse {
            path: path.into(),
            msg: msg.to_string(),
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;

/// The message carried by a caught panic payload (`std::panic::catch_unwind`), for reporting it as an error.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}
