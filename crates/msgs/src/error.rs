//! Errors of encoding and decoding messages.

/// Why a message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The buffer ends before a field that needs `needed` more bytes at `offset`.
    #[error("truncated: {needed} bytes needed at offset {offset}, {available} left")]
    Truncated {
        /// Bytes the next field needs.
        needed: usize,
        /// Offset of that field in the buffer.
        offset: usize,
        /// Bytes left in the buffer from `offset`.
        available: usize,
    },
    /// The encapsulation header is not one of CDR's.
    #[error("not CDR: encapsulation header {0:02x?}, expected 00 01 00 00")]
    BadHeader([u8; 4]),
    /// The payload is big-endian CDR, which ugrasp does not read.
    #[error("big-endian CDR is not supported (header 00 00 00 00)")]
    BigEndian,
    /// Bytes remain after the whole message was read.
    #[error("{0} bytes left over after the message: wrong type for this payload")]
    TrailingBytes(usize),
    /// A bool field holds neither 0 nor 1.
    #[error("bool at offset {offset} is {value}, not 0 or 1")]
    InvalidBool {
        /// Offset of the field.
        offset: usize,
        /// The byte found.
        value: u8,
    },
    /// A string is not terminated by NUL.
    #[error("string at offset {offset} is not NUL-terminated")]
    UnterminatedString {
        /// Offset of the string's length.
        offset: usize,
    },
    /// A string is not UTF-8.
    #[error("string at offset {offset} is not UTF-8")]
    InvalidUtf8 {
        /// Offset of the string's length.
        offset: usize,
    },
    /// A string or sequence is longer than CDR's 32-bit length allows.
    #[error("length {0} does not fit CDR's uint32")]
    TooLong(usize),
    /// The Rust type uses a serde feature that CDR cannot express.
    #[error("CDR cannot express {0}")]
    Unsupported(&'static str),
    /// A field's value breaks the message's own rules.
    #[error("{0}")]
    Custom(String),
}

impl serde::ser::Error for Error {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Error::Custom(msg.to_string())
    }
}

impl serde::de::Error for Error {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Error::Custom(msg.to_string())
    }
}

/// Result of encoding or decoding.
pub type Result<T> = std::result::Result<T, Error>;
