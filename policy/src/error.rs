//! [`PolicyError`]: what can go wrong building, loading or running a policy.

/// What can go wrong building, loading or running a policy.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("invalid policy architecture: {0}")]
    BadArch(String),
    #[error("weights have {got} parameters but this architecture has {expected}; the learner and actor disagree on the network")]
    WrongParamCount { expected: usize, got: usize },
    #[error("weights contain a non-finite value at index {index}")]
    NonFinite { index: usize },
    /// The numerical backend (libtorch, in the learner) failed.
    #[error("{0}")]
    Backend(String),
}
