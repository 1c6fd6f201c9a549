/// A setting that cannot be used: the key at fault, and a message naming
/// the key and the value (what a user reads).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct Invalid {
    /// The key as the user writes it, e.g. `intrinsics.fx` or `x_min_mm`.
    pub key: &'static str,
    pub message: String,
}

impl Invalid {
    pub fn new(key: &'static str, message: impl Into<String>) -> Invalid {
        Invalid {
            key,
            message: message.into(),
        }
    }
}
