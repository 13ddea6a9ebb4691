//! What one tick produces: the input to apply, the plan, and how the tick went.

use crate::model::{Input, State};
use crate::ocp::SqpOut;
use crate::plan::Plan;

/// Why a tick did not use a fresh optimal plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FallbackReason {
    /// Stage 1 QP failed; Stage 2 ran on the shifted previous warm start.
    Stage1Failed,
    /// Stage 2 was infeasible or the solver failed.
    Stage2Failed,
    /// Stage 2 needed a slack on a hard constraint.
    SlackActive,
    /// The nonlinear rollout of Stage 2's solution violated an exact safety constraint.
    RolloutViolation,
    /// The measured state was not finite; the shifted previous plan is followed open loop.
    InvalidState,
    /// A coupled neighbour of which no plan has arrived at all
    /// ([`NeighbourRole::Late`] with an infinite margin: it may be anywhere): the robot
    /// holds its course (the shifted previous plan). A neighbour that is merely late
    /// gets rows from its older plan instead (`crate::coupling`, "Late neighbours").
    NeighbourLate,
    /// The measured state was far outside the tube around the nominal
    /// ([`Controller::tracking_lost`]): the robot did not follow its commands (a gateway
    /// or motor link that stalled, a robot held or pushed). The tick stops the robot
    /// where it is and publishes that; the next tick plans afresh from there.
    TrackingLost,
    /// The tick's time budget ([`crate::Deadline`]) ran out in Stage 2 before it had a
    /// plan that passed the checks above: the shifted previous plan, as for a failed
    /// Stage 2. (A Stage 1 cut short with nothing usable is [`Self::Stage1Failed`], and
    /// Stage 2 still runs; [`StageReport::over_budget`] tells the two causes apart.)
    OverBudget,
    /// A networked agent's tick that fell back for a reason the recorder does not know
    /// (a status code of a newer agent).
    Unreported,
}

impl FallbackReason {
    /// The code a status message carries (`proto::Status::fallback_reason`; 0 is "did
    /// not fall back").
    pub fn code(self) -> u8 {
        match self {
            Self::Stage1Failed => 1,
            Self::Stage2Failed => 2,
            Self::SlackActive => 3,
            Self::RolloutViolation => 4,
            Self::InvalidState => 5,
            Self::NeighbourLate => 6,
            Self::TrackingLost => 7,
            Self::OverBudget => 8,
            Self::Unreported => 255,
        }
    }

    /// The reason of a status code: `None` for 0, `Unreported` for a code this version
    /// does not know.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0 => return None,
            1 => Self::Stage1Failed,
            2 => Self::Stage2Failed,
            3 => Self::SlackActive,
            4 => Self::RolloutViolation,
            5 => Self::InvalidState,
            6 => Self::NeighbourLate,
            7 => Self::TrackingLost,
            8 => Self::OverBudget,
            _ => Self::Unreported,
        })
    }
}

/// Outcome of a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickStatus {
    /// Both stages solved; the applied input comes from the fresh plan.
    Solved,
    /// The tick fell back to the shifted previous plan (braking when none is left).
    Fallback(FallbackReason),
}

/// Solver figures of one stage in one tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageReport {
    /// SQP iterations taken.
    pub sqp_iterations: u32,
    /// Total interior-point iterations over those QPs.
    pub qp_iterations: u32,
    /// Largest slack used on a safety row (obstacle, workspace, neighbour) [m]; 0 when
    /// none. Stage 2 falls back when it is positive.
    pub max_slack: f64,
    /// Horizon step κ of that slack.
    pub max_slack_step: u32,
    /// Largest slack on the liveness rows (consistency (18d), terminal ball (18e)) [m].
    pub max_soft_slack: f64,
    /// Largest violation of the exact safety constraints by the nonlinear rollout [m].
    pub rollout_violation: f64,
    /// The tick's time budget cut a QP of this stage short ([`crate::deadline`]): the
    /// stage kept the last iterate that passed its checks, or had none (Stage 1: the
    /// shifted previous warm start; Stage 2: [`FallbackReason::OverBudget`]).
    pub over_budget: bool,
}

impl StageReport {
    pub(crate) fn from_sqp(o: &SqpOut) -> Self {
        Self {
            sqp_iterations: o.sqp_iterations,
            qp_iterations: o.qp_iterations,
            max_slack: o.max_safe_slack,
            max_slack_step: o.max_safe_slack_step,
            max_soft_slack: o.max_soft_slack,
            rollout_violation: o.rollout_violation,
            over_budget: false,
        }
    }
}

/// What one tick produces.
#[derive(Debug, Clone)]
pub struct TickOutput {
    /// Input to apply on [t, t + dt): u*[k|k] + K(x[k], x*[k|k]) (eq. 19), within U.
    pub u: Input,
    /// Nominal part u*[k|k].
    pub u_nominal: Input,
    /// The nominal plan x*[·|k], u*[·|k] (to publish to neighbours).
    pub plan: Plan,
    /// The Stage-1 warm start of this tick (None for DMPC).
    pub warm_start: Option<Plan>,
    /// Solved or fell back, and why.
    pub status: TickStatus,
    /// Stage-1 figures.
    pub stage1: StageReport,
    /// Stage-2 figures.
    pub stage2: StageReport,
    /// Ids of the neighbours coupled in this tick's Stage 2.
    pub coupled: Vec<u32>,
    /// Those of them whose plan of the previous tick was missing (late): the tick
    /// kept clear of them through rows made from an older plan
    /// (`crate::coupling`, "Late neighbours"), or held its course when none had arrived.
    pub late: Vec<u32>,
    /// The neighbours this robot yields to in this tick (`crate::liveness`,
    /// "Yielding"; empty: it heads for its goal).
    pub yielding: Vec<u32>,
}

impl TickOutput {
    /// Whether the tick's time budget cut either stage short ([`StageReport::over_budget`]);
    /// the tick may still have solved.
    pub fn over_budget(&self) -> bool {
        self.stage1.over_budget || self.stage2.over_budget
    }

    /// A networked agent's first tick (at start and after a restart): it announces that
    /// it stands where it is and commands zero. A robot that plans before its
    /// neighbours hold a plan of it could pick a plan that crosses theirs (nobody is
    /// coupled to anybody), and a fallback to crossing plans is not safe; from the next
    /// tick on every pair shares a pair of plans.
    pub fn announce(k: u64, x: &State, horizon: usize) -> Self {
        Self {
            u: [0.0; 3],
            u_nominal: [0.0; 3],
            plan: Plan::stationary(k, *x, horizon),
            warm_start: None,
            status: TickStatus::Solved,
            stage1: StageReport::default(),
            stage2: StageReport::default(),
            coupled: Vec::new(),
            late: Vec::new(),
            yielding: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::FallbackReason;

    #[test]
    fn fallback_reasons_survive_the_status_code() {
        use FallbackReason::*;
        for r in [
            Stage1Failed,
            Stage2Failed,
            SlackActive,
            RolloutViolation,
            InvalidState,
            NeighbourLate,
            TrackingLost,
            OverBudget,
            Unreported,
        ] {
            assert_ne!(r.code(), 0);
            assert_eq!(FallbackReason::from_code(r.code()), Some(r));
        }
        assert_eq!(FallbackReason::from_code(0), None);
        assert_eq!(FallbackReason::from_code(77), Some(Unreported));
    }
}
