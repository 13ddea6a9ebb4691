//! What a tick does when it cannot use a fresh plan: the fallback to the shifted previous
//! plan, and the stop of a robot whose tracking is lost. When each applies is in the
//! controller's module docs ("Fallback"); the braking before a neighbour's rows is
//! `Controller::brake_before_conflict` (`crate::coupling`).

use crate::config::ControllerKind;
use crate::controller::Controller;
use crate::model::{self, State};
use crate::plan::Plan;
use crate::tick::{FallbackReason, StageReport, TickOutput, TickStatus};

/// How far beyond the tube and the relaxable margin the measured position may be from
/// the nominal [m], and the heading beyond h_θ [rad], before the tick counts the
/// tracking as lost (`Controller::tracking_lost`). Networked agents on paper-sim are
/// within 34 mm and 0.49 rad of their nominal (11 lossy netns runs, 3700 ticks: r_p
/// 13 mm, margin 15 mm, h_θ 0.18 rad); a gateway that stalled for 2.4 s put one 86 mm and
/// 1.3 rad off after a tick and 0.4 m off later.
const TRACKING_SLACK: [f64; 2] = [0.03, 0.6];

impl Controller {
    /// Whether the measured state `x` is so far from the nominal of tick `k` (the
    /// previous plan's state) that the tube no longer holds: the position more than
    /// r_p + the relaxable margin + `TRACKING_SLACK[0]` off, or the heading more than
    /// h_θ + `TRACKING_SLACK[1]`. Following the plan from there would be the control
    /// law (19) outside the set it is designed for, saturated, chasing a nominal that
    /// the neighbours believe is where the robot is: after a 2.4 s gateway stall it
    /// drove a robot through an obstacle's margin and to 0.11 m of another (netns,
    /// 20 % loss). Only DI-DTMPC has a nominal to lose (DMPC plans from `x`).
    pub fn tracking_lost(&self, k: u64, x: &State) -> bool {
        if self.cfg.kind != ControllerKind::DiDtmpc {
            return false;
        }
        let Some(p) = self.prev.as_ref().filter(|p| p.is_finite()) else {
            return false;
        };
        let z = p.state_at(k);
        let relax = self.cfg.relaxable.unwrap_or(self.tube.r_p);
        let pos = (x[0] - z[0]).hypot(x[1] - z[1]);
        let heading = model::wrap_angle(x[2] - z[2]).abs();
        pos > self.tube.r_p + relax + TRACKING_SLACK[0]
            || heading > self.tube.h_theta + TRACKING_SLACK[1]
    }

    /// How far [m] a plan of this robot can start from where its previous plan has it
    /// while it tracks (no `tracking_lost` stop): the measured state is within
    /// r_p + the relaxable margin + `TRACKING_SLACK[0]` of that point and the new nominal
    /// start within r_p of the measured state (18a). Neighbours use the same figure for
    /// this robot (they share the configuration) to bound where its plans they miss are.
    pub(crate) fn anchor_jump(&self) -> f64 {
        let relax = self.cfg.relaxable.unwrap_or(self.tube.r_p);
        2.0 * self.tube.r_p + relax + TRACKING_SLACK[0]
    }

    /// The tick of a robot that lost its tracking: stop (u = 0; a unicycle stops at
    /// once) and publish a plan that stands at the measured state, so the neighbours
    /// see where the robot is; the next tick finds a stalled plan and re-seeds from it.
    pub(crate) fn stop_here(
        &mut self,
        k: u64,
        x: &State,
        warm_start: Option<Plan>,
        coupled: Vec<u32>,
    ) -> TickOutput {
        let mut plan = Plan::stationary(k, *x, self.cfg.horizon);
        plan.parked = self.is_parked(&plan);
        self.prev = Some(plan.clone());
        TickOutput {
            u: self.u_set.saturate([0.0; 3]),
            u_nominal: [0.0; 3],
            plan,
            warm_start,
            status: TickStatus::Fallback(FallbackReason::TrackingLost),
            stage1: self.stage1_report,
            stage2: StageReport::default(),
            coupled,
            late: self.late.clone(),
            yielding: self.yielding(k),
        }
    }

    /// A tick that falls back for `reason`: the shifted previous plan, stopped before its
    /// first step that crosses one of this tick's neighbour rows, and (19) around it.
    pub(crate) fn fallback(
        &mut self,
        k: u64,
        x: &State,
        reason: FallbackReason,
        stage2: StageReport,
        warm_start: Option<Plan>,
        coupled: Vec<u32>,
    ) -> TickOutput {
        let n = self.cfg.horizon;
        let mut plan = match self.prev.as_ref() {
            Some(p) if p.is_finite() => self.brake_before_conflict(p.shifted(k)),
            _ if x.iter().all(|v| v.is_finite()) => Plan::stationary(k, *x, n),
            _ => Plan::stationary(k, [0.0; 3], n),
        };
        plan.parked = self.is_parked(&plan);
        let u_nominal = plan.inputs.first().copied().unwrap_or([0.0; 3]);
        let u = match self.prev {
            Some(_) => self.apply(x, &plan.states[0], &u_nominal),
            None => self.u_set.saturate([0.0; 3]),
        };
        if self.prev.is_some() || x.iter().all(|v| v.is_finite()) {
            self.prev = Some(plan.clone());
        }
        TickOutput {
            u,
            u_nominal,
            plan,
            warm_start,
            status: TickStatus::Fallback(reason),
            stage1: self.stage1_report,
            stage2,
            coupled,
            late: self.late.clone(),
            yielding: self.yielding(k),
        }
    }
}
