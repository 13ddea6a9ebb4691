//! What a tick does when it cannot use a fresh plan: the fallback to the shifted previous
//! plan, and the stop of a robot whose tracking is lost. When each applies is in the
//! controller's module docs ("Fallback"); the braking before a neighbour's rows is
//! `Controller::brake_before_conflict` (`crate::coupling`). Also how a unicycle holds
//! itself on a fallback plan that stands (`Controller::station_keep`).

use crate::config::ControllerKind;
use crate::controller::Controller;
use crate::model::{self, Input, RobotModel, State};
use crate::plan::Plan;
use crate::tick::{FallbackReason, StageReport, TickOutput, TickStatus};

/// How far beyond the tube and the relaxable margin the measured position may be from
/// the nominal [m], and the heading beyond h_θ [rad], before the tick counts the
/// tracking as lost (`Controller::tracking_lost`). Networked agents on paper-sim are
/// within 34 mm and 0.49 rad of their nominal (11 lossy netns runs, 3700 ticks: r_p
/// 13 mm, margin 15 mm, h_θ 0.18 rad); a gateway that stalled for 2.4 s put one 86 mm and
/// 1.3 rad off after a tick and 0.4 m off later.
const TRACKING_SLACK: [f64; 2] = [0.03, 0.6];
/// Largest heading error [rad] towards its station point at which a station-keeping
/// unicycle drives back, on the arc that ends there; beyond it, it turns on the spot
/// first. The arc strays from the straight line by at most d·tan(0.15)/2 < 0.08 d.
const STATION_AIM: f64 = 0.3;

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
        // A unicycle whose nominal stands for good may face anywhere: station keeping
        // turns it towards its stand point (`station_keep`), and the next plan starts
        // from the measured heading (18a).
        let from = (k.saturating_sub(p.k) as usize).min(p.inputs.len());
        let stands = self.stands(&p.inputs[from..]);
        pos > self.tube.r_p + relax + TRACKING_SLACK[0]
            || (!stands && heading > self.tube.h_theta + TRACKING_SLACK[1])
    }

    /// Whether (19) cannot hold this robot on a nominal with the remaining inputs
    /// `inputs`: a DI-DTMPC unicycle whose nominal does not drive again (v̄ = 0 to the end
    /// of the plan and after it, as the shifted and braked plans of a fallback chain
    /// have it; it may turn on the spot). At rest the unicycle cannot correct a lateral
    /// error (`crate::tube`, "Limits"), so under the additive disturbance its position
    /// random-walks away from the nominal, by up to ‖w̄_xy‖ a period, tick after tick
    /// while a fallback chain gives it no new plan that starts where it is. A nominal
    /// that turns on the spot to drive off later is not standing: the robot must follow
    /// that turn, which (19) does. (A fresh plan that waits has the solver's rounding of
    /// v̄ = 0, not 0, and counts as driving: its heading still matters to tracking, and
    /// stopping a robot whose heading left it is what re-seeds a wedged robot.)
    pub(crate) fn stands(&self, inputs: &[Input]) -> bool {
        self.cfg.kind == ControllerKind::DiDtmpc
            && self.cfg.model == RobotModel::Unicycle
            && inputs.iter().all(|u| u[0] == 0.0)
    }

    /// The applied input of a fallback tick on `plan` from the measured state `x`:
    /// station keeping when the plan stands ([`Self::stands`]), (19) otherwise. (A fresh
    /// plan needs none: it starts within r_p of the robot, (18a), every tick.)
    pub(crate) fn control_for(&self, x: &State, plan: &Plan) -> Input {
        let u_nominal = plan.inputs.first().copied().unwrap_or([0.0; 3]);
        match plan.states.first() {
            Some(nominal) if self.stands(&plan.inputs) => self.station_keep(x, nominal, &u_nominal),
            Some(nominal) => self.apply(x, nominal, &u_nominal),
            None => self.u_set.saturate([0.0; 3]),
        }
    }

    /// The worst drift [m] of a station-keeping return: a half turn on the spot at U's
    /// turn rate (whole periods) and the period of the drive, at ‖w̄_xy‖ a period.
    fn station_drift(&self) -> f64 {
        let c = &self.cfg;
        let w = c.disturbance[0].hypot(c.disturbance[1]);
        let rate = c.omega_bounds[1].min(-c.omega_bounds[0]);
        let turn = if rate > 0.0 {
            (std::f64::consts::PI / (rate * c.dt)).ceil()
        } else {
            f64::INFINITY
        };
        (turn + 1.0) * w
    }

    /// How far [m] a station-keeping unicycle may drift from its station point before it
    /// drives back, in the open: r_p less the worst drift of a return (0 when the tube
    /// is too small for that: the robot then always drives back). Near an obstacle the
    /// station point's own clearance bounds it further (`station_keep`).
    pub(crate) fn station_radius(&self) -> f64 {
        (self.tube.r_p - self.station_drift()).max(0.0)
    }

    /// The constraints a standing robot must keep at `p`: per obstacle and per side of
    /// the workspace, its clearance there [m], the direction away from it, and the
    /// margin the robot itself must keep (d_safe for an obstacle, none for a side).
    fn local_clearances(&self, p: [f64; 2]) -> impl Iterator<Item = (f64, [f64; 2], f64)> + '_ {
        let c = &self.cfg;
        let [lo, hi] = c.workspace;
        let sides = [
            (p[0] - lo[0], [1.0, 0.0]),
            (hi[0] - p[0], [-1.0, 0.0]),
            (p[1] - lo[1], [0.0, 1.0]),
            (hi[1] - p[1], [0.0, -1.0]),
        ];
        let obstacles = c.obstacles.iter().map(move |o| {
            let (dx, dy) = (p[0] - o.center[0], p[1] - o.center[1]);
            let d = dx.hypot(dy);
            let away = if d > 1e-9 {
                [dx / d, dy / d]
            } else {
                [1.0, 0.0]
            };
            (d - o.radius, away, c.d_safe)
        });
        sides
            .into_iter()
            .map(|(clear, away)| (clear, away, 0.0))
            .chain(obstacles)
    }

    /// Where a station-keeping robot holds itself: its stand point, moved away from every
    /// obstacle and workspace side whose tightened set (its margin + r_p) it lies inside,
    /// by at most r_p less the station radius in all. A stand point can lie inside when
    /// the plan it ends began from a relaxed start or the robot stopped where it was; a
    /// fallback chain has no new plan to climb out.
    pub(crate) fn station_point(&self, nominal: &State) -> [f64; 2] {
        let p = [nominal[0], nominal[1]];
        let room = (self.tube.r_p - self.station_radius()).max(0.0);
        let mut push = [0.0, 0.0];
        for (clear, away, margin) in self.local_clearances(p) {
            let short = margin + self.tube.r_p - clear;
            if short > 0.0 {
                push[0] += short * away[0];
                push[1] += short * away[1];
            }
        }
        let len = push[0].hypot(push[1]);
        let scale = if len > room { room / len } else { 1.0 };
        [p[0] + push[0] * scale, p[1] + push[1] * scale]
    }

    /// The station radius at `point`: [`Self::station_radius`], and no more than leaves
    /// the worst return's drift between the robot and the margin of every obstacle and
    /// workspace side.
    fn station_radius_at(&self, point: [f64; 2]) -> f64 {
        let drift = self.station_drift();
        self.local_clearances(point)
            .map(|(clear, _, margin)| clear - margin - drift)
            .fold(self.station_radius(), f64::min)
            .max(0.0)
    }

    /// The input of a fallback tick whose plan stands ([`Self::stands`]):
    /// (19) while the robot is within the station radius of its station point
    /// ([`Self::station_point`]; the radius is [`Self::station_radius`] in the open and
    /// less where the station point's clearances leave less), otherwise the way back to
    /// it: turn on the spot towards it, then drive to it in one period on the circular
    /// arc tangent to the heading, through the arc check.
    ///
    /// Why this holds the robot: a return starts within the station radius plus one
    /// period's drift of the station point; the turn and the drive add at most the drift
    /// the station radius leaves room for, so the robot stays within r_p of the station
    /// point, and the drive ends on it (up to the period's drift). Between returns
    /// the robot is within the station radius of the station point and so within r_p of
    /// its stand point, the tube its neighbours assume; during a return the worst case
    /// adds that return's drift ((half-turn periods + 1)·‖w̄_xy‖, 5.7 mm on paper-sim),
    /// which the pair rows' margin over g_min covers. The drive's arc stays within
    /// 0.08 d of the straight line to the station point, and near an obstacle or a workspace
    /// side the radius leaves the worst return's drift between the robot and its margin
    /// (a stand point with less clearance than that drift is moved out first, by what
    /// the tube leaves), so the robot keeps d_safe from the obstacles and stays inside
    /// the workspace (the arc check also scales or stops a return that would cut into an
    /// obstacle).
    pub(crate) fn station_keep(&self, x: &State, nominal: &State, u_nominal: &Input) -> Input {
        let target = self.station_point(nominal);
        let (ex, ey) = (target[0] - x[0], target[1] - x[1]);
        let d = ex.hypot(ey);
        // (A distance that is not a number counts as within: (19) handles that state.)
        let within = d.is_nan() || d <= self.station_radius_at(target);
        if within || !x.iter().all(|v| v.is_finite()) {
            return self.apply(x, nominal, u_nominal);
        }
        let aim = model::wrap_angle(ey.atan2(ex) - x[2]);
        let u = if aim.abs() <= STATION_AIM {
            // The circular arc tangent to the heading that ends on the station point:
            // turn 2·aim over an arc of d·aim / sin(aim), in one period.
            let length = if aim.abs() > 1e-9 {
                d * aim / aim.sin()
            } else {
                d
            };
            [length / self.cfg.dt, 2.0 * aim / self.cfg.dt, 0.0]
        } else {
            [0.0, aim / self.cfg.dt, 0.0]
        };
        self.clear_arc(x, self.u_set.saturate(u))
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
            Some(_) => self.control_for(x, &plan),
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
