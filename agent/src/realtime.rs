//! The networked agent's real-time allowances, shared by the agent and by the lock-step
//! simulator when it replays the agents' rules (`fleet sim --plan-loss`, the agents'
//! margin): the margin every clearance grows by, the gateway's command timeout, and the
//! time budget of a tick's solve.
//!
//! # The solve budget
//! Each tick's Stage 1 + Stage 2 has the scenario's `solve_budget` ([`Scenario::solve_budget`],
//! default dt/2), counted from the start of Stage 1. The agent enforces it: it hands the
//! controller a [`Deadline`] on its monotonic clock ([`solve_deadline`]), and a stage that
//! runs out keeps the best plan that passed its checks or falls back
//! (`tubefleet_mpc::deadline`; `FallbackReason::OverBudget`, code 8 in the status). What
//! must be reproducible for a seed — `fleet sim`, `fleet bench`, the acceptance table —
//! passes no deadline, so the budget changes nothing there; they count instead the
//! robot-ticks whose measured solve time was over it ([`over_budget_ticks`]). `fleet run`
//! counts the same from the agents' statuses, whose solve times cover the cut ticks too.
//! One definition of "over budget" therefore holds everywhere: Stage 1 + Stage 2 of a
//! robot-tick took longer than the budget.

use std::time::Instant;

use tubefleet_mpc::{ConfigError, ControllerConfig, Deadline};

use crate::scenario::Scenario;
use crate::sim::TickRecord;

/// The gateway's default command timeout [s] (`gateway` config `command_timeout`): a
/// robot whose agent died keeps its last command this long, then stops.
pub const GATEWAY_TIMEOUT_S: f64 = 0.5;

/// Default `NodeOptions::realtime_margin`: 15 mm. A real robot (and the loopback
/// simulator) is not the sampled model the tube is computed for: the wheels follow a
/// command with a lag (a 10 ms time constant in the loopback: ≈ 5 mm behind at
/// 0.5 m/s), the command lands a solve time and a network hop after the tick (carried
/// forward by the pose extrapolation, up to its error), and the clocks of pose and tick
/// differ by their sync. Measured on `fleet run` of paper-sim (4 runs): the true states
/// kept ≥ 14 mm more than d_safe from every obstacle and ≥ 75 mm more than g_min from
/// each other, and the mean travel time was 5.25–5.95 s. With 25 mm it was 6.6–9.05 s
/// (the margin costs room at every narrow passage), with 8 mm 6.45–7.9 s (more
/// fallbacks: the margin also bounds how far a constraint is relaxed).
pub const DEFAULT_REALTIME_MARGIN: f64 = 0.015;

/// The scenario the networked controller solves: every clearance of `s` grown by
/// `margin` for this robot — d_safe + m, the workspace shrunk by m, and g_min + 2m
/// (both robots of a pair carry the margin) — so the scenario's own limits hold on the
/// true states despite real-time effects the disturbance bound does not model.
pub fn realtime_scenario(s: &Scenario, margin: f64) -> Scenario {
    let m = margin.max(0.0);
    let mut e = s.clone();
    e.d_safe += m;
    e.g_min += 2.0 * m;
    e.workspace = [
        [s.workspace[0][0] + m, s.workspace[0][1] + m],
        [s.workspace[1][0] - m, s.workspace[1][1] - m],
    ];
    e
}

/// The controller configuration of an agent with real-time margin `margin` [m]: the
/// clearances of [`realtime_scenario`], and no tolerance for plans that cut into the
/// margins — a robot that the real-time mismatch has put inside them gets rows relaxed
/// to where it is (`Ocp::obstacle_radius`, `Controller::obstacle_clearance`): by the
/// margin at most for a whole plan, deeper only for its first steps, after which the
/// plan has to leave at a walking pace.
///
/// # Errors
/// [`ConfigError`] naming the key when the grown clearances leave no usable
/// configuration (a workspace that the margin closes, say).
pub fn agent_config(s: &Scenario, margin: f64) -> Result<ControllerConfig, ConfigError> {
    realtime_scenario(s, margin)
        .controller_config()
        .relaxable(Some(margin.max(0.0)))
        .build()
}

/// The deadline of a solve that starts at `start`: the scenario's budget on the
/// monotonic clock. Time the stages from the same instant, and their sum is over the
/// budget whenever the deadline cut a stage.
pub fn solve_deadline(s: &Scenario, start: Instant) -> Deadline {
    Deadline::new(s.solve_budget(), move || start.elapsed().as_secs_f64())
}

/// The robot-ticks of `records` whose Stage 1 + Stage 2 took longer than the scenario's
/// solve budget (a record without solve times, a tick `fleet run` has no status of,
/// does not count).
pub fn over_budget_ticks(s: &Scenario, records: &[TickRecord]) -> usize {
    let budget_ms = s.solve_budget() * 1e3;
    records
        .iter()
        .filter(|r| r.stage1_ms + r.stage2_ms > budget_ms)
        .count()
}
