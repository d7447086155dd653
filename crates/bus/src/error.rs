//! Errors of the bus library.

/// Why a bus operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Zenoh refused or failed an operation on a key.
    #[error("{what} on '{key}': {source}")]
    Zenoh {
        /// The operation (declare publisher, put, …).
        what: &'static str,
        /// The key expression involved.
        key: String,
        /// Zenoh's error.
        source: zenoh::Error,
    },
    /// A message could not be encoded.
    #[error("encoding a message for '{key}': {source}")]
    Encode {
        /// The key it was meant for.
        key: String,
        /// The codec's error.
        source: ugrasp_msgs::Error,
    },
    /// A reply did not decode.
    #[error("reply on '{key}' does not decode as {type_name}: {source}")]
    Decode {
        /// The key of the reply.
        key: String,
        /// The type expected.
        type_name: &'static str,
        /// The codec's error.
        source: ugrasp_msgs::Error,
    },
    /// A queryable answered with an error.
    #[error("'{key}' answered with an error: {reason}")]
    Refused {
        /// The queried key.
        key: String,
        /// The queryable's reason.
        reason: String,
    },
    /// No queryable answered in time.
    #[error("no answer on '{key}' within {timeout:?}: is the node that serves it running?")]
    NoReply {
        /// The queried key.
        key: String,
        /// How long we waited.
        timeout: std::time::Duration,
    },
}

/// Result of bus operations.
pub type Result<T> = std::result::Result<T, Error>;

pub(crate) fn zenoh_err<'a>(what: &'static str, key: &'a str) -> impl FnOnce(zenoh::Error) -> Error + 'a {
    move |source| Error::Zenoh { what, key: key.to_owned(), source }
}
