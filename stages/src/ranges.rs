//! Checks shared by the parameter sets of the label stages.

/// `r` must be an increasing pair of finite numbers, the first at least `lo`; the message names
/// the field.
pub fn check(name: &str, r: [f64; 2], lo: f64) -> Result<(), String> {
    if !(r[0].is_finite() && r[1].is_finite() && r[0] >= lo && r[0] <= r[1]) {
        return Err(format!("{name} must be an increasing range of numbers >= {lo}, got {r:?}"));
    }
    Ok(())
}
