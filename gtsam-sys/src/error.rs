/// A failed GTSAM call: which operation, and the message of the exception it threw.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("GTSAM {operation}: {message}")]
pub struct Error {
    pub operation: &'static str,
    pub message: String,
}

pub type Result<T> = std::result::Result<T, Error>;

/// Attaches the operation's name to a C++ exception.
pub(crate) trait Context<T> {
    fn during(self, operation: &'static str) -> Result<T>;
}

impl<T> Context<T> for std::result::Result<T, cxx::Exception> {
    fn during(self, operation: &'static str) -> Result<T> {
        self.map_err(|e| Error {
            operation,
            message: e.what().to_string(),
        })
    }
}
