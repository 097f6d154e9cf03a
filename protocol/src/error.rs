//! Errors of the protocol crate (encoding and service set-up; never on the hot path except the
//! `Copy` encoding errors).

use thiserror::Error;

/// Why a payload could not be built or a service could not be opened.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ProtocolError {
    /// A string does not fit its fixed-size field.
    #[error("text of {len} bytes does not fit a field of {capacity} bytes")]
    TextTooLong { len: usize, capacity: usize },
    /// A string field holds bytes that are not UTF-8.
    #[error("text field is not valid UTF-8")]
    TextNotUtf8,
    /// More points than the fixed capacity of the payload.
    #[error("too many points: the payload holds at most {capacity}")]
    TooManyPoints { capacity: usize },
    /// The service prefix is empty, too long or holds characters other than [A-Za-z0-9_.-].
    #[error("invalid service prefix `{prefix}`: {reason}")]
    InvalidPrefix {
        prefix: String,
        reason: &'static str,
    },
    /// iceoryx2 refused a service name.
    #[error("invalid service name `{name}`")]
    InvalidServiceName { name: String },
    /// iceoryx2 could not open or create a service (the daemon is not running for an
    /// open-only service, or the existing service has incompatible limits or types).
    #[error("cannot open service `{name}`: {reason}")]
    Service { name: String, reason: String },
}
