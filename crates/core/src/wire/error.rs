//! Why a payload from the wire was refused: [`WireError`], the one error
//! of every decoder and validation of the wire contract (`messages`,
//! `refusal`, `change`), naming the field at fault. Data only.

/// Why a payload was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// The payload exceeds [`MAX_PAYLOAD_BYTES`](super::messages::MAX_PAYLOAD_BYTES).
    #[error("payload of {len} bytes exceeds the {max}-byte cap")]
    TooLarge {
        /// Its length, bytes.
        len: usize,
        /// The cap, bytes.
        max: usize,
    },
    /// Not JSON, or JSON of the wrong shape; serde's message names the field
    /// (unknown, missing, duplicated or mistyped).
    #[error("malformed {message_kind} message: {reason}")]
    Malformed {
        /// Which message was expected (`pixels`, `state`, `cmd`, ...).
        message_kind: &'static str,
        /// The parser's reason.
        reason: String,
    },
    /// `schema` is not [`SCHEMA`](super::messages::SCHEMA).
    #[error("unsupported schema {0} (expected 1)")]
    Schema(u32),
    /// A number is NaN or infinite.
    #[error("`{0}` is not a finite number")]
    NotFinite(&'static str),
    /// A value lies outside its admissible range.
    #[error("`{field}` = {value} is out of range: {reason}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The admissible range.
        reason: &'static str,
    },
    /// A field required in this combination is absent.
    #[error("`{0}` is required: {1}")]
    Missing(&'static str, &'static str),
}
