//! The crate's error type and its mapping to `stdgen_status` codes of the C ABI.
//!
//! Every error carries a message that names the offending value; the variant decides the status code.
//! Status codes live in blocks that are never renumbered (see `ffi`).

use std::fmt;

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong, with a message that names the offending value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Error {
    /// An argument is out of range or malformed (grid size, layer name, NULL pointer, ...).
    InvalidArgument(String),
    /// The request would exceed the caller's memory budget or a device limit.
    OverBudget(String),
    /// Host or device memory could not be allocated.
    OutOfMemory(String),
    /// No Vulkan device is available or the requested one does not exist.
    NoDevice(String),
    /// A Vulkan call failed; the message names the call and the `VkResult`.
    Vulkan(String),
    /// The device was lost while running (driver reset, TDR).
    DeviceLost(String),
    /// A file could not be read or written.
    Io(String),
    /// Input data (weights, checkpoint, image, safetensors) is malformed.
    Format(String),
    /// Weights do not match the model layout (missing, unexpected or mis-shaped tensors).
    WeightMismatch(String),
    /// The caller compiled against a different ABI version.
    AbiMismatch(String),
    /// The caller's progress callback asked to stop.
    Cancelled,
    /// A bug: an invariant of stdgen itself was violated.
    Internal(String),
}

impl Error {
    /// Shorthand for [`Error::InvalidArgument`].
    pub fn invalid(msg: impl Into<String>) -> Self {
        Error::InvalidArgument(msg.into())
    }

    /// Shorthand for [`Error::Format`].
    pub fn format(msg: impl Into<String>) -> Self {
        Error::Format(msg.into())
    }

    /// Shorthand for [`Error::Internal`].
    pub fn internal(msg: impl Into<String>) -> Self {
        Error::Internal(msg.into())
    }

    /// An I/O error on `path`.
    pub fn io(path: impl fmt::Display, err: impl fmt::Display) -> Self {
        Error::Io(format!("{path}: {err}"))
    }

    /// The message without the category.
    pub fn message(&self) -> &str {
        match self {
            Error::InvalidArgument(m)
            | Error::OverBudget(m)
            | Error::OutOfMemory(m)
            | Error::NoDevice(m)
            | Error::Vulkan(m)
            | Error::DeviceLost(m)
            | Error::Io(m)
            | Error::Format(m)
            | Error::WeightMismatch(m)
            | Error::AbiMismatch(m)
            | Error::Internal(m) => m,
            Error::Cancelled => "cancelled by the progress callback",
        }
    }

    /// A short category name, used as the prefix of the display form.
    pub fn kind(&self) -> &'static str {
        match self {
            Error::InvalidArgument(_) => "invalid argument",
            Error::OverBudget(_) => "over budget",
            Error::OutOfMemory(_) => "out of memory",
            Error::NoDevice(_) => "no device",
            Error::Vulkan(_) => "vulkan error",
            Error::DeviceLost(_) => "device lost",
            Error::Io(_) => "i/o error",
            Error::Format(_) => "format error",
            Error::WeightMismatch(_) => "weight mismatch",
            Error::AbiMismatch(_) => "abi mismatch",
            Error::Cancelled => "cancelled",
            Error::Internal(_) => "internal error",
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Cancelled => f.write_str("cancelled by the progress callback"),
            e => write!(f, "{}: {}", e.kind(), e.message()),
        }
    }
}

impl std::error::Error for Error {}

impl From<std::io::Error> for Error {
    fn from(e: std::io::Error) -> Self {
        Error::Io(e.to_string())
    }
}
