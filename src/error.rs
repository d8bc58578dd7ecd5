//! The one error type of the engine.
//!
//! Every fallible entry point returns [`Result`]. The Python layer maps each variant to
//! exactly one Python exception class in one place (`src/python/errors.rs`):
//! [`Error::Type`] → `TypeError`, [`Error::Memory`] → `MemoryError`, [`Error::Io`] →
//! `OSError`, [`Error::Connection`] → `ConnectionError`, [`Error::Unauthenticated`] →
//! `PermissionError`, [`Error::Interrupted`] → `KeyboardInterrupt` (or whatever the
//! interpreter's SIGINT handler raised), every other variant → `ValueError`.

use std::fmt;

/// Engine result alias.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything that can go wrong when building or stepping a scenario.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A value has the wrong type (a string where a number is expected, …).
    Type {
        /// Dotted key of the offending value, e.g. `formation.mass`.
        key: String,
        /// What was expected.
        expected: String,
        /// A short rendering of what was given.
        got: String,
    },
    /// A value has the right type but is not acceptable (NaN, negative, out of range, …).
    Value {
        /// Dotted key of the offending value.
        key: String,
        /// What is wrong, including the value.
        message: String,
    },
    /// A key that the schema does not know (a misspelling is never silently ignored).
    UnknownKey {
        /// Dotted key.
        key: String,
        /// The keys allowed at that place.
        allowed: Vec<&'static str>,
    },
    /// A required key is missing.
    MissingKey {
        /// Dotted key.
        key: String,
    },
    /// A request needs more memory than the system can give (checked before allocating).
    Memory {
        /// What needs it, e.g. `simulate` or `num_envs`.
        what: String,
        /// How much, and how much is available.
        message: String,
    },
    /// The operating system refused (a port in use, a certificate file, a thread).
    Io {
        /// What was being done, e.g. `bind 127.0.0.1:50051`.
        what: String,
        /// The system's message.
        message: String,
    },
    /// A client's stream to an environment server broke or could not open.
    Connection {
        /// Which server or connection.
        what: String,
        /// What happened, with the gRPC status.
        message: String,
    },
    /// An environment server refused the client's token.
    Unauthenticated {
        /// Which server.
        what: String,
        /// The server's message.
        message: String,
    },
    /// A long call stopped because it was interrupted (Ctrl-C, see `crate::interrupt`);
    /// the state is that of a failed step.
    Interrupted,
    /// A scenario text could not be parsed (TOML or JSON syntax).
    Parse {
        /// `"toml"` or `"json"`.
        format: &'static str,
        /// The parser's message.
        message: String,
    },
}

impl Error {
    /// A [`Error::Value`] for `key`.
    pub fn value(key: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Value {
            key: key.into(),
            message: message.into(),
        }
    }
    /// A [`Error::Type`] for `key`.
    pub fn ty(key: impl Into<String>, expected: impl Into<String>, got: impl Into<String>) -> Self {
        Error::Type {
            key: key.into(),
            expected: expected.into(),
            got: got.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Type { key, expected, got } => {
                write!(f, "{key}: expected {expected}, got {got}")
            }
            Error::Value { key, message } => write!(f, "{key}: {message}"),
            Error::UnknownKey { key, allowed } => {
                write!(
                    f,
                    "{key}: unknown key (allowed here: {})",
                    allowed.join(", ")
                )
            }
            Error::MissingKey { key } => write!(f, "{key}: required key is missing"),
            Error::Parse { format, message } => write!(f, "cannot parse {format}: {message}"),
            Error::Interrupted => write!(f, "interrupted"),
            Error::Memory { what, message }
            | Error::Io { what, message }
            | Error::Connection { what, message }
            | Error::Unauthenticated { what, message } => write!(f, "{what}: {message}"),
        }
    }
}

impl std::error::Error for Error {}
