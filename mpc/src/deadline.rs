//! The time budget of one tick's solve, on the caller's clock.
//!
//! The controller has no clock. A caller that runs in real time (the networked agent)
//! hands each tick a [`Deadline`]: the budget in seconds and a function that reads its own
//! clock, the seconds since the tick's solve began. Before each QP the solver asks how much
//! is left; none left, the QP does not start, and otherwise Clarabel gets what is left as
//! its own `time_limit`, which it checks once per interior-point iteration (it ends with
//! `SolverStatus::MaxTime`). Stage 1 gets [`STAGE1_SHARE`] of the budget, Stage 2 the rest
//! of it (`Controller::step_within`).
//!
//! # What holds
//! - A solve overruns its budget by at most one interior-point iteration, the work between
//!   two QPs (linearisation, the rollout and its exact checks: a small part of a QP) and
//!   Clarabel's set-up of a problem's first solve, which its clock does not cover (the
//!   first tick of a controller only).
//! - A stage whose QP was cut keeps the best iterate that passed the checks it would have
//!   had to pass anyway, or falls back; either way [`crate::StageReport::over_budget`] says
//!   the budget cut it (see `Controller::step_within`). The controller never waits for the
//!   clock and never panics on it: a clock that reads NaN counts as spent.
//! - A deadline that never runs out gives, bit for bit, the plans of no deadline: only
//!   Clarabel's `time_limit` differs, and Clarabel reads it only to stop.
//!
//! What is not held: the time before Stage 1 starts (the caller's own work) and after
//! Stage 2 ends are the caller's to bound. Runs that must be reproducible (the lock-step
//! simulator, the benchmarks) pass no deadline and compare their solve times with the
//! budget afterwards.

use std::sync::Arc;

/// The share of a tick's budget that Stage 1 may use. Stage 1 only makes the warm start,
/// and a Stage 1 that fails has a path that still solves Stage 2 (from the shifted
/// previous warm start, `FallbackReason::Stage1Failed`); a Stage 1 that could use the
/// whole budget would turn that recoverable miss into a fallback of the whole tick. Half
/// is a structural choice, not a tuned one: Stage 2 may always use what Stage 1 left.
pub const STAGE1_SHARE: f64 = 0.5;

/// A time budget and the clock it is measured on; cheap to clone (the clock is shared).
#[derive(Clone)]
pub struct Deadline {
    /// The budget [s], on the clock's scale.
    until: f64,
    /// Seconds since the solve began.
    clock: Arc<dyn Fn() -> f64 + Send + Sync>,
}

impl std::fmt::Debug for Deadline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Deadline")
            .field("budget", &self.until)
            .field("remaining", &self.remaining())
            .finish()
    }
}

impl Deadline {
    /// A budget of `budget` seconds measured by `elapsed`, which returns the seconds since
    /// the solve began on the caller's clock (a test passes a constant). A budget that is
    /// not a number counts as spent; an infinite one never runs out.
    ///
    /// ```
    /// use std::time::Instant;
    /// use tubefleet_mpc::Deadline;
    /// let t0 = Instant::now();
    /// let d = Deadline::new(0.1, move || t0.elapsed().as_secs_f64());
    /// assert!(d.remaining() <= 0.1);
    /// let spent = Deadline::new(0.1, || 0.25);
    /// assert!(spent.remaining() < 0.0);
    /// ```
    pub fn new(budget: f64, elapsed: impl Fn() -> f64 + Send + Sync + 'static) -> Self {
        Self {
            until: if budget.is_nan() { 0.0 } else { budget },
            clock: Arc::new(elapsed),
        }
    }

    /// The budget \[s\].
    pub fn budget(&self) -> f64 {
        self.until
    }

    /// Seconds left; ≤ 0 once the budget is spent (0 when the clock reads NaN).
    pub fn remaining(&self) -> f64 {
        let r = self.until - (self.clock)();
        if r.is_nan() {
            0.0
        } else {
            r
        }
    }

    /// The same clock with `fraction` of this budget (from the same start).
    pub fn share(&self, fraction: f64) -> Self {
        Self {
            until: self.until * fraction,
            clock: Arc::clone(&self.clock),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Deadline;

    #[test]
    fn remaining_is_the_budget_less_the_clock_and_nan_counts_as_spent() {
        let d = Deadline::new(0.1, || 0.03);
        assert!((d.remaining() - 0.07).abs() < 1e-12);
        assert!((d.share(0.5).remaining() - 0.02).abs() < 1e-12);
        assert_eq!(Deadline::new(0.1, || f64::NAN).remaining(), 0.0);
        assert!(Deadline::new(f64::NAN, || 0.0).remaining() <= 0.0);
        assert_eq!(
            Deadline::new(f64::INFINITY, || 5.0).remaining(),
            f64::INFINITY
        );
    }
}
