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
//! - [`model`]: the kinematics, their discretisation and Jacobians;
//! - [`tube`]: the ancillary controller K, the invariant set H and the tightened sets
//!   (the unicycle's; [`tube_omni`] the omnidirectional robot's);
//! - [`deadline`]: a tick's time budget, on the caller's clock;
//! - [`qp`]: the sparse QP over Clarabel (the solver interface);
//! - [`ocp`]: Stage 1, Stage 2 and DMPC transcribed as QPs, solved by SQP;
//! - [`plan`], [`tick`]: what a tick takes and produces;
//! - [`coupling`]: which neighbours are coupled and the separating half-planes — the
//!   safety argument for robot pairs;
//! - [`connectivity`]: pairs that must stay within a distance (case study 2);
//! - [`liveness`]: arrival and the deadlock rules;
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
//! - **Between samples** the arc a robot drives in a period is not constrained: it can
//!   come a few millimetres nearer an obstacle than either sample. The fleet tools
//!   measure it (`tubefleet_agent::metrics::arcs`); no constraint here bounds it yet.
//! - **Omnidirectional robots** (`model = "omni3"`, [`model::Omni3`]): the same problems
//!   with three input columns and the wheel-speed rows; the tube ([`tube_omni`]) is exact
//!   for the discrete model and holds for every nominal input. The liveness rules were
//!   written for unicycles: the go-to-goal seed drives straight at the goal and turns
//!   meanwhile, the turn-in-place rules are off.
//! - **Connectivity** ([`connectivity`]): configured pairs stay within ξ, by the same
//!   split-the-difference argument as the separation rows, in continuous time.
//! - **Liveness** ([`liveness`]) is a set of rules (tilted separating planes, wedge and
//!   stall escapes, re-seeds), not a mechanism with an argument: robots arrive on the
//!   scenarios measured in `docs/measurements.md`, and the acceptance table (`fleet
//!   table`) lists where they do not.
#![warn(missing_docs)]

pub mod config;
pub mod connectivity;
pub mod controller;
pub mod coupling;
pub mod deadline;
pub mod fallback;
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
pub use tick::{FallbackReason, StageReport, TickOutput, TickStatus};
pub use tube::Tube;
