//! Parameter checks. Every `*Params` of a stage validates itself and names the key at fault, so
//! a recipe error reads `at `rigid.params.friction`: ...` whichever stage owns the key.

/// A parameter value a stage cannot run with: its key (relative to the parameter set; see
/// [`ParamError::within`]) and why.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("at `{key}`: {reason}")]
pub struct ParamError {
    /// The key at fault, relative to the parameter set.
    pub key: String,
    /// Why its value cannot be used.
    pub reason: String,
}

impl ParamError {
    /// An error at `key`.
    pub fn new(key: &str, reason: impl Into<String>) -> ParamError {
        ParamError { key: key.into(), reason: reason.into() }
    }

    /// The same error with its key inside `section` (the parameter set's path in a recipe).
    pub fn within(self, section: &str) -> ParamError {
        let key = if self.key.is_empty() { section.to_string() } else { format!("{section}.{}", self.key) };
        ParamError { key, ..self }
    }
}

/// Fails with `reason` at `key` unless `ok`.
pub(crate) fn require(ok: bool, key: &str, reason: impl FnOnce() -> String) -> Result<(), ParamError> {
    if ok {
        Ok(())
    } else {
        Err(ParamError::new(key, reason()))
    }
}

/// `r` must be an increasing pair of finite numbers, the first at least `lo`.
pub fn range(key: &str, r: [f64; 2], lo: f64) -> Result<(), ParamError> {
    require(r[0].is_finite() && r[1].is_finite() && r[0] >= lo && r[0] <= r[1], key, || {
        format!("must be an increasing range of numbers >= {lo}, got {r:?}")
    })
}
