//! Time limits for stages. A stage that could run long on hostile input (a huge soup through the
//! winding field, a body that never settles) takes a [`Deadline`] and checks it between units of
//! work: a slab of samples, a labelling attempt, a simulation step. It then stops within one unit
//! of its limit with [`TimedOut`], which the pipeline records as the item's failure and never
//! caches (a rerun on a faster machine may finish).
//!
//! The check is cooperative: a single call into Python (one mesh parse, one manifold3d boolean)
//! is not interrupted, and is bounded by the input limits instead (`objects.max_input_faces`,
//! `remesh.face_budget`).

use std::time::{Duration, Instant};

/// When a stage must give up (or never, for benches and tests).
#[derive(Clone, Copy, Debug)]
pub struct Deadline {
    at: Option<Instant>,
    limit_s: f64,
}

/// A stage ran past its time limit.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("ran past its time limit of {limit_s} s")]
pub struct TimedOut {
    /// The limit, in seconds.
    pub limit_s: f64,
}

impl Deadline {
    /// No limit.
    pub fn none() -> Deadline {
        Deadline { at: None, limit_s: f64::INFINITY }
    }

    /// `seconds` from now (a limit that does not fit an `Instant` counts as none).
    pub fn after_seconds(seconds: f64) -> Deadline {
        let at = Duration::try_from_secs_f64(seconds).ok().and_then(|d| Instant::now().checked_add(d));
        Deadline { at, limit_s: seconds }
    }

    /// Has the limit passed?
    pub fn passed(&self) -> bool {
        self.at.is_some_and(|at| Instant::now() >= at)
    }

    /// `Err` once the limit has passed.
    pub fn check(&self) -> Result<(), TimedOut> {
        if self.passed() {
            Err(self.timed_out())
        } else {
            Ok(())
        }
    }

    /// The error of running past this deadline.
    pub fn timed_out(&self) -> TimedOut {
        TimedOut { limit_s: self.limit_s }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_deadline_passes_only_after_its_limit() {
        assert!(Deadline::none().check().is_ok());
        assert!(Deadline::after_seconds(3600.0).check().is_ok());
        let soon = Deadline::after_seconds(0.0);
        assert_eq!(soon.check(), Err(TimedOut { limit_s: 0.0 }));
        assert!(Deadline::after_seconds(f64::INFINITY).check().is_ok());
    }
}
