//! Validation errors for configuration structs (domains, planner, MFMC,
//! search). Every error names the offending field.

/// A configuration value that is out of range or inconsistent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid `{field}`: {reason}")]
pub struct ConfigError {
    /// The offending setting, as it is spelled in settings and files
    /// (`"grid_x"`, `"distance.weights"`).
    pub field: String,
    /// What is wrong with it (`"must be >= 2"`).
    pub reason: String,
}

impl ConfigError {
    /// An error naming `field`.
    pub fn new(field: &str, reason: impl Into<String>) -> Self {
        Self {
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}

/// `Ok(())` if `ok`, else a [`ConfigError`] for `field`.
pub fn check(ok: bool, field: &str, reason: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::new(field, reason))
    }
}
