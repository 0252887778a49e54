//! Why the station could not start: [`StationError`], shared by every file
//! of the station that declares something.

/// A problem starting the station.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// The station config is invalid; the message names the field.
    #[error("invalid station config: {0}")]
    Config(String),
    /// The controller parameters are invalid.
    #[error(transparent)]
    Params(#[from] crate::config::ConfigError),
    /// A key is invalid.
    #[error(transparent)]
    Key(#[from] crate::wire::keys::KeyError),
    /// The session could not be opened.
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    /// A Zenoh declaration failed.
    #[error("zenoh: cannot declare {what}: {message}")]
    Declare {
        /// What was being declared.
        what: String,
        /// Zenoh's message.
        message: String,
    },
}

/// A failed Zenoh declaration of `what`.
pub(super) fn declare_err(what: &str, e: impl std::fmt::Display) -> StationError {
    StationError::Declare {
        what: what.to_owned(),
        message: e.to_string(),
    }
}
