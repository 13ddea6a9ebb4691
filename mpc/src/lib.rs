//! tubefleet's controller as a pure library: DI-DTMPC (two-stage distributed tube MPC,
//! `shared/paper/di-dtmpc.txt`) and the single-stage DMPC baseline.
//!
//! No I/O, no clock, no threads, no network: the lock-step simulator, the networked
//! agent, the benchmarks and the tests all call the same [`Controller::step`] with the
//! tick index, the measured state and the neighbours' latest plans, and time it
//! themselves. The configuration is one validated value ([`ControllerConfig::builder`],
//! errors name the scenario key).
//!
//! Modules, from the bottom up:
//! - [`model`]: the kinematics, their discretisation and Jacobians; [`arc`]: the path
//!   between two samples;
//! - [`tube`]: the ancillary controller K, the invariant set H and the tightened sets
//!   (the unicycle's; [`tube_omni`] the omnidirectional robot's);
//! - [`deadline`]: a tick's time budget, on the caller's clock;
//! - [`qp`]: the sparse QP over Clarabel (the solver interface);
//! - [`ocp`]: Stage 1, Stage 2 and DMPC transcribed as QPs, solved by SQP;
//! - [`plan`], [`tick`]: what a tick takes and produces;
//! - [`coupling`]: which neighbours are coupled and the separating half-planes — the
//!   safety argument for robot pairs;
//! - [`connectivity`]: pairs that must stay within a distance (case study 2);
//! - [`liveness`]: arrival, the tilted planes and yielding;
//! - [`controller`]: one robot's tick, Stage 1 → Stage 2 → control law (19);
//!   [`fallback`]: the tick that cannot use a fresh plan.
//!
//! # What is argued, and what is not yet
//! - **Safety at the samples** ([`coupling`], [`tube`]): each coupled pair keeps to its
//!   half of the gap between the two previously exchanged plans, so the new nominal plans
//!   are g' + 2 r_p apart and the true positions, each within r_p of its nominal (18a),
//!   at least g' ≥ g_min; obstacles and walls are tightened by r_p. The shifted previous
//!   plans satisfy the rows, which keeps them feasible; a tick that cannot keep them falls
//!   back to the shifted plan. This holds at the ticks.
//! - **Between samples, obstacles** ([`arc`]): with the input held, a robot drives a
//!   circular arc each period, which can come nearer an obstacle than either sample
//!   (by the chord's depth, up to 7 mm on paper-sim, or the sagitta of a turn away).
//!   Two checks close that: (i) every accepted plan's nominal keeps the tightened
//!   radius on the whole arc of every period, not only at the samples (the exact
//!   rollout check of [`ocp`]; a plan that cuts in fails it like any violation, and
//!   the first period's arc has a linearised row in the QP);
//!   (ii) DI-DTMPC's input actually applied (nominal plus feedback) is checked on the
//!   arc it drives from the measured state, against d_safe plus one period's
//!   disturbance, and slowed (½, ¼, 0 of its translation, the turn kept) until it keeps
//!   clear (`Controller::clear_arc`). DMPC applies its nominal input from the measured
//!   state, so (i) is its check (within its own margin, ‖w̄_xy‖ + `ROLLOUT_TOL`, less
//!   what its relaxation takes).
//!   (ii) is needed because the true robot, within r_p of the nominal at the samples,
//!   strays up to r_c > r_p from it in between (17.5 against 13.3 mm on paper-sim,
//!   [`tube::Tube::r_c`]); (i) is what makes (ii) rare. Standing still keeps a robot
//!   as clear as it is, so (ii) can always be met from a clear sample.
//! - **Between samples, robot pairs** are not constrained beyond the samples: each
//!   pair's separation rows keep g' + 2 r_p at the samples, g' − g_min ≈ 19 mm of which
//!   is what covers the relative motion in between (measured by the fleet tools'
//!   continuous check, `tubefleet_agent::metrics::arcs`; not a proof).
//! - **Omnidirectional robots** (`model = "omni3"`, [`model::Omni3`]): the same problems
//!   with three input columns and the wheel-speed rows; the tube ([`tube_omni`]) is exact
//!   for the discrete model and holds for every nominal input. The liveness rules were
//!   written for unicycles: the go-to-goal seed drives straight at the goal and turns
//!   meanwhile, the turn-in-place rules are off.
//! - **Connectivity** ([`connectivity`]): configured pairs stay within ξ, by the same
//!   split-the-difference argument as the separation rows, in continuous time.
//! - **Liveness** ([`liveness`]): the tilted separating planes break symmetric
//!   encounters; what they leave, one order breaks (robots ranked unparked first, then
//!   by id; a robot that has waited 1 s beside a standing neighbour that outranks it
//!   yields, driving away from it). The module docs give the argument and the
//!   assumptions it needs; the acceptance table (`fleet table`) lists the scenarios
//!   where an assumption fails.
#![warn(missing_docs)]

pub mod arc;
pub mod config;
pub mod connectivity;
pub mod controller;
pub mod coupling;
pub mod deadline;
pub mod envelope;
pub mod fallback;
pub mod ipm;
pub mod liveness;
pub mod model;
pub mod ocp;
pub mod plan;
pub mod qp;
pub mod tick;
pub mod tube;
pub mod tube_omni;

pub use config::{
    ConfigError, Connectivity, ControllerConfig, ControllerConfigBuilder, ControllerKind, Obstacle,
    Stage2Init,
};
pub use controller::Controller;
pub use coupling::{Neighbour, NeighbourRole, NEIGHBOUR_HYSTERESIS};
pub use deadline::Deadline;
pub use model::{Input, InputSet, Integrator, Omni3, RobotModel, State};
pub use plan::Plan;
pub use qp::Backend;
pub use tick::{FallbackReason, StageReport, TickOutput, TickStatus};
pub use tube::Tube;
