//! The controller's configuration: one validated value shared by every robot of a fleet,
//! built with [`ControllerConfig::builder`]. Every setter takes the value as given; only
//! [`ControllerConfigBuilder::build`] checks, and its error names the scenario key at
//! fault (the builder's setters are named after the scenario file's keys, see
//! `DESIGN.md`, "Scenario file").
//!
//! ```
//! use tubefleet_mpc::{ControllerConfig, Obstacle};
//! let cfg = ControllerConfig::builder()
//!     .horizon(20)
//!     .obstacles(vec![Obstacle { center: [0.9, 0.9], radius: 0.1 }])
//!     .build()?;
//! assert_eq!(cfg.horizon(), 20);
//! let err = ControllerConfig::builder().g_min(-1.0).build().unwrap_err();
//! assert_eq!(err.key(), "g_min");
//! # Ok::<(), tubefleet_mpc::ConfigError>(())
//! ```

use crate::model::{Integrator, RobotModel};
use crate::qp::Backend;

/// Which controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// Two-stage DI-DTMPC (the paper's scheme).
    DiDtmpc,
    /// Single-stage DMPC baseline: one NLP, all constraints, no warm start, no tube.
    Dmpc,
}

impl ControllerKind {
    /// The scenario file's name of this controller (`"di-dtmpc"`, `"dmpc"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::DiDtmpc => "di-dtmpc",
            Self::Dmpc => "dmpc",
        }
    }
}

/// Where Stage 2's SQP starts each tick after the first (the first always starts from
/// the warm start).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage2Init {
    /// From this tick's Stage-1 warm start: the paper's method (Sec. III, Remark 3.2:
    /// Stage 2 is "initialised and guided by the Stage 1 result").
    Stage1,
    /// From Stage 2's own previous plan, shifted by one step (a real-time iteration).
    Shifted,
}

impl Stage2Init {
    /// The scenario file's name (`"stage1"`, `"shifted"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Stage1 => "stage1",
            Self::Shifted => "shifted",
        }
    }
}

/// The connectivity requirement (scenario key `connectivity`): every listed pair of
/// robots stays within `max_distance` of each other (case study 2 of the paper; see
/// [`crate::connectivity`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Connectivity {
    /// ξ \[m\]: the largest distance between the robots of a pair.
    pub max_distance: f64,
    /// The pairs of robot ids.
    pub pairs: Vec<[u32; 2]>,
}

/// A circular obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Centre \[m\].
    pub center: [f64; 2],
    /// Radius \[m\].
    pub radius: f64,
}

/// A configuration value that cannot give a controller.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    key: &'static str,
    problem: String,
}

impl ConfigError {
    pub(crate) fn new(key: &'static str, problem: impl Into<String>) -> Self {
        Self {
            key,
            problem: problem.into(),
        }
    }

    /// The scenario key at fault (`dt`, `v_bounds`, `obstacle`, ...).
    pub fn key(&self) -> &'static str {
        self.key
    }

    /// What is wrong with it.
    pub fn problem(&self) -> &str {
        &self.problem
    }
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}`: {}", self.key, self.problem)
    }
}

impl std::error::Error for ConfigError {}

/// Everything the controller needs, shared by all robots of a fleet. Built and checked
/// by [`ControllerConfig::builder`]; read through the accessors.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    pub(crate) goal_tolerance: f64,
    pub(crate) kind: ControllerKind,
    pub(crate) model: RobotModel,
    pub(crate) integrator: Integrator,
    pub(crate) dt: f64,
    pub(crate) horizon: usize,
    pub(crate) workspace: [[f64; 2]; 2],
    pub(crate) v_bounds: [f64; 2],
    pub(crate) omega_bounds: [f64; 2],
    pub(crate) q: [f64; 3],
    pub(crate) r: [f64; 2],
    pub(crate) disturbance: [f64; 3],
    pub(crate) g_min: f64,
    pub(crate) d_safe: f64,
    pub(crate) delta: f64,
    pub(crate) consistency: [f64; 3],
    pub(crate) r_comm: f64,
    pub(crate) terminal_shrink: f64,
    pub(crate) terminal_min: f64,
    pub(crate) obstacles: Vec<Obstacle>,
    pub(crate) max_neighbours: usize,
    pub(crate) relaxable: Option<f64>,
    pub(crate) stage2_init: Stage2Init,
    pub(crate) connectivity: Option<Connectivity>,
    pub(crate) solver: Backend,
}

impl ControllerConfig {
    /// A builder starting from the paper's simulation parameters (Sec. IV-A): DI-DTMPC,
    /// RK4, h = 0.2 s, N = 30, workspace [−0.5, 2.5]², v ∈ [0, 0.5], ω ∈ [−2π, 2π],
    /// Q = diag(1, 5, 0.5), R = diag(0.5, 0.05), w̄ = (1e-3, 1e-3, 5e-4), g_min = 0.25,
    /// d_safe = 0.05, δ = 0.06, Ĉ = (0.35, 0.35, 0.6), r_comm = 1, ρ_γ = 0.97,
    /// γ_min = 1e-8, goal tolerance 0.05 m, no obstacles, at most 8 neighbours, and
    /// the lock-step relaxation (`relaxable` = None).
    pub fn builder() -> ControllerConfigBuilder {
        ControllerConfigBuilder {
            cfg: Self {
                goal_tolerance: 0.05,
                kind: ControllerKind::DiDtmpc,
                model: RobotModel::Unicycle,
                integrator: Integrator::Rk4,
                dt: 0.2,
                horizon: 30,
                workspace: [[-0.5, -0.5], [2.5, 2.5]],
                v_bounds: [0.0, 0.5],
                omega_bounds: [-std::f64::consts::TAU, std::f64::consts::TAU],
                q: [1.0, 5.0, 0.5],
                r: [0.5, 0.05],
                disturbance: [1e-3, 1e-3, 5e-4],
                g_min: 0.25,
                d_safe: 0.05,
                delta: 0.06,
                consistency: [0.35, 0.35, 0.6],
                r_comm: 1.0,
                terminal_shrink: 0.97,
                terminal_min: 1e-8,
                obstacles: Vec::new(),
                max_neighbours: 8,
                relaxable: None,
                stage2_init: Stage2Init::Shifted,
                connectivity: None,
                solver: Backend::Clarabel,
            },
        }
    }

    /// A builder holding this configuration (to change a key and build again).
    pub fn to_builder(&self) -> ControllerConfigBuilder {
        ControllerConfigBuilder { cfg: self.clone() }
    }

    /// DI-DTMPC or the DMPC baseline.
    pub fn kind(&self) -> ControllerKind {
        self.kind
    }
    /// The robot model (unicycle or omni3).
    pub fn model(&self) -> RobotModel {
        self.model
    }
    /// The input set U of the model and the bounds (before the tube's tightening).
    pub fn input_set(&self) -> crate::model::InputSet {
        self.model.input_set(self.v_bounds, self.omega_bounds)
    }
    /// Discretisation of the model.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }
    /// Sampling period h \[s\].
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Horizon N [steps].
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// Workspace `[[x_min, y_min], [x_max, y_max]]` \[m\].
    pub fn workspace(&self) -> [[f64; 2]; 2] {
        self.workspace
    }
    /// `[v_min, v_max]` \[m/s\].
    pub fn v_bounds(&self) -> [f64; 2] {
        self.v_bounds
    }
    /// `[omega_min, omega_max]` \[rad/s\].
    pub fn omega_bounds(&self) -> [f64; 2] {
        self.omega_bounds
    }
    /// Disturbance bound w̄.
    pub fn disturbance(&self) -> [f64; 3] {
        self.disturbance
    }
    /// g_min \[m\].
    pub fn g_min(&self) -> f64 {
        self.g_min
    }
    /// d_safe \[m\].
    pub fn d_safe(&self) -> f64 {
        self.d_safe
    }
    /// r_comm \[m\].
    pub fn r_comm(&self) -> f64 {
        self.r_comm
    }
    /// The obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }
    /// Upper bound on coupled neighbours per tick.
    pub fn max_neighbours(&self) -> usize {
        self.max_neighbours
    }
    /// Where Stage 2's SQP starts.
    pub fn stage2_init(&self) -> Stage2Init {
        self.stage2_init
    }
    /// The QP solver of every stage.
    pub fn solver(&self) -> Backend {
        self.solver
    }
    /// The connectivity requirement, if any.
    pub fn connectivity(&self) -> Option<&Connectivity> {
        self.connectivity.as_ref()
    }
    /// Distance to the goal that the terminal ball is sized from \[m\].
    pub fn goal_tolerance(&self) -> f64 {
        self.goal_tolerance
    }
}

/// Builds a [`ControllerConfig`]; see [`ControllerConfig::builder`] for the defaults.
#[derive(Debug, Clone)]
pub struct ControllerConfigBuilder {
    cfg: ControllerConfig,
}

macro_rules! setters {
    ($($(#[$doc:meta])* $name:ident: $ty:ty;)*) => {
        $(
            $(#[$doc])*
            pub fn $name(mut self, v: $ty) -> Self {
                self.cfg.$name = v;
                self
            }
        )*
    };
}

impl ControllerConfigBuilder {
    setters! {
        /// DI-DTMPC or the DMPC baseline (`controller`).
        kind: ControllerKind;
        /// The robot model (`model`, with `wheel_radius`, `base_radius` and
        /// `wheel_speed_max` for omni3). The cost weight `r[0]` of v applies to an omni
        /// robot's v_y too (the translational weight is isotropic).
        model: RobotModel;
        /// Discretisation (`integrator`).
        integrator: Integrator;
        /// Sampling period h \[s\] (`dt`).
        dt: f64;
        /// Horizon N (`horizon`), at least 2.
        horizon: usize;
        /// Workspace `[[x_min, y_min], [x_max, y_max]]` (`workspace`).
        workspace: [[f64; 2]; 2];
        /// `[v_min, v_max]` (`v_bounds`).
        v_bounds: [f64; 2];
        /// `[omega_min, omega_max]` (`omega_bounds`).
        omega_bounds: [f64; 2];
        /// diag(Q) (`q`).
        q: [f64; 3];
        /// diag(R) (`r`).
        r: [f64; 2];
        /// w̄ (`disturbance`).
        disturbance: [f64; 3];
        /// g_min (`g_min`).
        g_min: f64;
        /// d_safe (`d_safe`).
        d_safe: f64;
        /// Stage-1 margin δ (`delta`).
        delta: f64;
        /// Ĉ half-widths (`consistency`).
        consistency: [f64; 3];
        /// r_comm (`r_comm`).
        r_comm: f64;
        /// ρ_γ (`terminal_shrink`).
        terminal_shrink: f64;
        /// γ_min (`terminal_min`).
        terminal_min: f64;
        /// Goal tolerance \[m\] (`goal_tolerance`): reporting only (arrival, travel
        /// time); control uses [`crate::Controller::settle_radius`].
        goal_tolerance: f64;
        /// Obstacles (`obstacle`).
        obstacles: Vec<Obstacle>;
        /// Upper bound on coupled neighbours per tick; fixes the QP's row count.
        max_neighbours: usize;
        /// How far \[m\] an obstacle or workspace constraint may be relaxed towards a
        /// robot that finds itself inside it for a whole plan; a robot deeper than that
        /// gets a relaxation to where it is for the first steps only, the plan has to
        /// climb back out (`Ocp::obstacle_radius`). `None` (lock step): the tube radius
        /// r_p, so the nominal still keeps d_safe itself. A networked agent: its
        /// real-time margin, what real time may eat.
        relaxable: Option<f64>;
        /// Where Stage 2's SQP starts (`stage2_init`).
        stage2_init: Stage2Init;
        /// Pairs held within a distance (`connectivity`); `None`: none.
        connectivity: Option<Connectivity>;
        /// The QP solver of every stage (`solver`).
        solver: Backend;
    }

    /// Checks every value and returns the configuration.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first key whose value cannot give a controller.
    pub fn build(self) -> Result<ControllerConfig, ConfigError> {
        let c = self.cfg;
        let fin = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let check = |ok: bool, key: &'static str, problem: &str| {
            if ok {
                Ok(())
            } else {
                Err(ConfigError::new(key, problem))
            }
        };
        check(c.dt.is_finite() && c.dt > 0.0, "dt", "must be positive")?;
        check(c.horizon >= 2, "horizon", "must be at least 2")?;
        let w = c.workspace;
        check(
            fin(&[w[0][0], w[0][1], w[1][0], w[1][1]]) && w[0][0] < w[1][0] && w[0][1] < w[1][1],
            "workspace",
            "must be [[x_min, y_min], [x_max, y_max]] with min < max",
        )?;
        check(
            fin(&c.v_bounds) && c.v_bounds[0] < c.v_bounds[1] && c.v_bounds[1] > 0.0,
            "v_bounds",
            "must be [v_min, v_max] with v_min < v_max and v_max > 0",
        )?;
        check(
            fin(&c.omega_bounds) && c.omega_bounds[0] < 0.0 && c.omega_bounds[1] > 0.0,
            "omega_bounds",
            "must be [omega_min, omega_max] with omega_min < 0 < omega_max",
        )?;
        check(
            fin(&c.q) && c.q.iter().all(|v| *v >= 0.0),
            "q",
            "must be finite and ≥ 0",
        )?;
        check(
            fin(&c.r) && c.r.iter().all(|v| *v > 0.0),
            "r",
            "must be finite and > 0",
        )?;
        check(
            fin(&c.disturbance) && c.disturbance.iter().all(|v| *v >= 0.0),
            "disturbance",
            "must be finite and ≥ 0",
        )?;
        check(
            c.g_min.is_finite() && c.g_min > 0.0,
            "g_min",
            "must be positive",
        )?;
        check(
            c.d_safe.is_finite() && c.d_safe >= 0.0,
            "d_safe",
            "must be ≥ 0",
        )?;
        check(
            c.delta.is_finite() && c.delta >= 0.0,
            "delta",
            "must be ≥ 0",
        )?;
        check(
            fin(&c.consistency) && c.consistency.iter().all(|v| *v > 0.0),
            "consistency",
            "half-widths must be positive",
        )?;
        check(
            c.r_comm.is_finite() && c.r_comm > 0.0,
            "r_comm",
            "must be positive",
        )?;
        check(
            c.terminal_shrink > 0.0 && c.terminal_shrink <= 1.0,
            "terminal_shrink",
            "must be in (0, 1]",
        )?;
        check(
            c.terminal_min.is_finite() && c.terminal_min > 0.0,
            "terminal_min",
            "must be positive",
        )?;
        check(
            c.goal_tolerance.is_finite() && c.goal_tolerance > 0.0,
            "goal_tolerance",
            "must be positive",
        )?;
        check(
            c.obstacles
                .iter()
                .all(|o| fin(&o.center) && o.radius.is_finite() && o.radius > 0.0),
            "obstacle",
            "every obstacle needs a finite centre and a positive radius",
        )?;
        if let RobotModel::Omni3(m) = c.model {
            let pos = |v: f64| v.is_finite() && v > 0.0;
            check(pos(m.wheel_radius), "wheel_radius", "must be positive")?;
            check(pos(m.base_radius), "base_radius", "must be positive")?;
            check(
                pos(m.wheel_speed_max),
                "wheel_speed_max",
                "must be positive",
            )?;
            check(
                c.v_bounds[0] < 0.0,
                "v_bounds",
                "an omni3 robot's v_x and v_y both range over v_bounds: v_min must be < 0",
            )?;
        }
        if let Some(cn) = &c.connectivity {
            check(
                cn.max_distance.is_finite() && cn.max_distance > c.g_min,
                "connectivity",
                "max_distance must be finite and > g_min",
            )?;
            check(
                cn.pairs.iter().all(|p| p[0] != p[1]),
                "connectivity",
                "a pair needs two different robots",
            )?;
        }
        check(
            c.relaxable.is_none_or(|m| m.is_finite() && m >= 0.0),
            "relaxable",
            "must be finite and ≥ 0",
        )?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_build() {
        assert!(ControllerConfig::builder().build().is_ok());
    }

    #[test]
    fn each_bad_value_names_its_key() {
        let b = ControllerConfig::builder;
        let cases: Vec<(ControllerConfigBuilder, &str)> = vec![
            (b().dt(0.0), "dt"),
            (b().dt(f64::NAN), "dt"),
            (b().horizon(1), "horizon"),
            (b().workspace([[1.0, 0.0], [0.0, 1.0]]), "workspace"),
            (b().v_bounds([0.5, 0.5]), "v_bounds"),
            (b().omega_bounds([0.0, 1.0]), "omega_bounds"),
            (b().q([1.0, -1.0, 0.0]), "q"),
            (b().r([0.0, 1.0]), "r"),
            (b().disturbance([-1e-3, 0.0, 0.0]), "disturbance"),
            (b().g_min(0.0), "g_min"),
            (b().d_safe(-0.1), "d_safe"),
            (b().delta(f64::INFINITY), "delta"),
            (b().consistency([0.3, 0.0, 0.6]), "consistency"),
            (b().r_comm(-1.0), "r_comm"),
            (b().terminal_shrink(1.5), "terminal_shrink"),
            (b().terminal_min(0.0), "terminal_min"),
            (b().goal_tolerance(0.0), "goal_tolerance"),
            (
                b().obstacles(vec![Obstacle {
                    center: [0.0, 0.0],
                    radius: -0.1,
                }]),
                "obstacle",
            ),
            (b().relaxable(Some(-1.0)), "relaxable"),
            (
                b().v_bounds([-0.5, 0.5])
                    .model(RobotModel::Omni3(crate::Omni3 {
                        wheel_radius: 0.0,
                        base_radius: 0.1,
                        wheel_speed_max: 10.0,
                    })),
                "wheel_radius",
            ),
            (
                b().v_bounds([-0.5, 0.5])
                    .model(RobotModel::Omni3(crate::Omni3 {
                        wheel_radius: 0.03,
                        base_radius: f64::NAN,
                        wheel_speed_max: 10.0,
                    })),
                "base_radius",
            ),
            (
                b().v_bounds([-0.5, 0.5])
                    .model(RobotModel::Omni3(crate::Omni3 {
                        wheel_radius: 0.03,
                        base_radius: 0.1,
                        wheel_speed_max: -1.0,
                    })),
                "wheel_speed_max",
            ),
            (
                b().model(RobotModel::Omni3(crate::Omni3 {
                    wheel_radius: 0.03,
                    base_radius: 0.1,
                    wheel_speed_max: 10.0,
                })),
                "v_bounds",
            ),
        ];
        for (builder, key) in cases {
            let err = builder.build().expect_err(key);
            assert_eq!(err.key(), key, "{err}");
            assert!(err.to_string().starts_with(&format!("`{key}`")));
        }
    }
}
