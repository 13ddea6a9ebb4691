//! The scenario file (TOML), as fixed by `DESIGN.md`, "Scenario file".
//!
//! [`Scenario::from_toml_str`] parses and validates; every error names the offending key
//! (`robot[2].start`, `g_min`, ...). Unknown keys are errors.
//!
//! Defaults (keys that may be omitted): `controller = "di-dtmpc"`, `integrator = "rk4"`,
//! `seed = 1`, `disturbance = [0, 0, 0]`, `terminal_shrink = 0.97`, `terminal_min = 1e-8`,
//! `goal_tolerance = 0.05`, `r_comm = 1.0`, `delta = 0.06`,
//! `consistency = [0.35, 0.35, 0.6]`, no obstacles, `model = "unicycle"`,
//! `solve_budget = dt / 2` ([`Scenario::solve_budget`]). A robot's
//! `start` and `goal` are both full poses `[x, y, theta]` (the heading is required).
//! `model = "omni3"` (the three-wheel omnidirectional robot) needs `wheel_radius`,
//! `base_radius` and `wheel_speed_max`, which no other model takes.
//! `deploy/scenarios/README.md` documents every key with its unit and default.

use serde::{Deserialize, Serialize};
use std::path::Path;

pub use tubefleet_mpc::{Backend, ControllerKind, Integrator, Obstacle, Stage2Init};
use tubefleet_mpc::{Connectivity, ControllerConfig, ControllerConfigBuilder, Omni3, RobotModel};

// The file's names of the controller's enums and the obstacle table, for serde
// (`remote`: the compiler checks these mirrors against the controller crate's types).
#[derive(Serialize, Deserialize)]
#[serde(remote = "ControllerKind")]
pub(crate) enum ControllerKindDef {
    #[serde(rename = "di-dtmpc")]
    DiDtmpc,
    #[serde(rename = "dmpc")]
    Dmpc,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "Integrator")]
enum IntegratorDef {
    #[serde(rename = "rk4")]
    Rk4,
    #[serde(rename = "euler")]
    Euler,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "Stage2Init")]
enum Stage2InitDef {
    #[serde(rename = "stage1")]
    Stage1,
    #[serde(rename = "shifted")]
    Shifted,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "Backend")]
pub(crate) enum BackendDef {
    #[serde(rename = "clarabel")]
    Clarabel,
    #[serde(rename = "ipm")]
    Ipm,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "Obstacle", deny_unknown_fields)]
struct ObstacleDef {
    center: [f64; 2],
    radius: f64,
}

/// `[[obstacle]]` tables as a list of [`Obstacle`]s.
mod obstacle_list {
    use super::{Obstacle, ObstacleDef};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(transparent)]
    struct One(#[serde(with = "ObstacleDef")] Obstacle);

    pub fn serialize<S: Serializer>(v: &[Obstacle], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|o| One(*o)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Obstacle>, D::Error> {
        Ok(Vec::<One>::deserialize(d)?
            .into_iter()
            .map(|o| o.0)
            .collect())
    }
}

/// The scenario file's `connectivity` table: the listed pairs of robot ids stay within
/// `max_distance` of each other (enforced in Stage 2, checked by `fleet sim`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConnectivitySpec {
    /// ξ \[m\].
    pub max_distance: f64,
    /// Pairs of robot ids.
    pub pairs: Vec<[u32; 2]>,
}

/// The scenario file's `model` key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ModelName {
    /// The differential-drive robot of the paper's eq. (1): input (v, ω).
    #[default]
    #[serde(rename = "unicycle")]
    Unicycle,
    /// The three-wheel omnidirectional robot: body velocities (v_x, v_y, ω) within the
    /// wheel-speed limits (`wheel_radius`, `base_radius`, `wheel_speed_max`).
    #[serde(rename = "omni3")]
    Omni3,
}

/// One robot of the fleet.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Robot id, unique in the fleet (used in key expressions).
    pub id: u32,
    /// Start pose `[x, y, theta]` [m, m, rad].
    pub start: [f64; 3],
    /// Goal pose `[x, y, theta]` [m, m, rad]; a steady state of the model with zero input.
    pub goal: [f64; 3],
}

fn default_controller() -> ControllerKind {
    ControllerKind::DiDtmpc
}
fn default_stage2_init() -> Stage2Init {
    Stage2Init::Shifted
}
fn default_integrator() -> Integrator {
    Integrator::Rk4
}
fn default_seed() -> u64 {
    1
}
fn default_shrink() -> f64 {
    0.97
}
fn default_terminal_min() -> f64 {
    1e-8
}
fn default_goal_tolerance() -> f64 {
    0.05
}
fn default_r_comm() -> f64 {
    1.0
}
fn default_delta() -> f64 {
    0.06
}
fn default_consistency() -> [f64; 3] {
    [0.35, 0.35, 0.6]
}

/// A whole scenario: fleet, environment and controller parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name (used in plots and summaries, and as the Zenoh fleet name).
    pub name: String,
    /// Controller to run.
    #[serde(default = "default_controller", with = "ControllerKindDef")]
    pub controller: ControllerKind,
    /// Where Stage 2's SQP starts each tick: the Stage-1 warm start (the paper's
    /// method) or Stage 2's shifted previous plan. DI-DTMPC only.
    #[serde(default = "default_stage2_init", with = "Stage2InitDef")]
    pub stage2_init: Stage2Init,
    /// The QP solver of every stage: `"clarabel"` (default) or `"ipm"`, tubefleet's
    /// interior point on the reduced KKT system (`tubefleet_mpc::ipm`).
    #[serde(default, with = "BackendDef")]
    pub solver: Backend,
    /// Discretisation of eq. (2).
    #[serde(default = "default_integrator", with = "IntegratorDef")]
    pub integrator: Integrator,
    /// Robot model (`"unicycle"` or `"omni3"`; default unicycle).
    #[serde(default)]
    pub model: ModelName,
    /// omni3: wheel radius r \[m\].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel_radius: Option<f64>,
    /// omni3: distance L from the body centre to each wheel \[m\].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_radius: Option<f64>,
    /// omni3: largest wheel speed |ω_i| \[rad/s\].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel_speed_max: Option<f64>,
    /// Sampling period h \[s\].
    pub dt: f64,
    /// Prediction horizon N [steps].
    pub horizon: usize,
    /// Simulated duration \[s\].
    pub duration: f64,
    /// Disturbance seed.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Workspace `[[x_min, y_min], [x_max, y_max]]` \[m\].
    pub workspace: [[f64; 2]; 2],
    /// Linear velocity bounds `[v_min, v_max]` [m/s].
    pub v_bounds: [f64; 2],
    /// Angular velocity bounds `[omega_min, omega_max]` [rad/s].
    pub omega_bounds: [f64; 2],
    /// diag(Q), state weights for (x, y, theta).
    pub q: [f64; 3],
    /// diag(R), input weights for (v, omega).
    pub r: [f64; 2],
    /// Disturbance bound w̄: each component uniform in [−w̄, w̄] per step.
    #[serde(default)]
    pub disturbance: [f64; 3],
    /// Minimum robot–robot distance g_min \[m\].
    pub g_min: f64,
    /// Robot–obstacle margin d_safe \[m\].
    pub d_safe: f64,
    /// Stage-1 margin δ \[m\].
    #[serde(default = "default_delta")]
    pub delta: f64,
    /// Consistency set Ĉ half-widths (x, y, theta).
    #[serde(default = "default_consistency")]
    pub consistency: [f64; 3],
    /// Communication radius \[m\].
    #[serde(default = "default_r_comm")]
    pub r_comm: f64,
    /// Terminal-set shrink rate ρ_γ per tick.
    #[serde(default = "default_shrink")]
    pub terminal_shrink: f64,
    /// Terminal-set floor γ_min \[m\].
    #[serde(default = "default_terminal_min")]
    pub terminal_min: f64,
    /// Distance to the goal position that counts as arrived \[m\].
    #[serde(default = "default_goal_tolerance")]
    pub goal_tolerance: f64,
    /// Time budget of one tick's solve, Stage 1 + Stage 2 \[s\]; absent: `dt / 2`
    /// ([`Scenario::solve_budget`]). The networked agent enforces it; lock step and the
    /// benchmark count the robot-ticks over it and change nothing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solve_budget: Option<f64>,
    /// Pairs of robots that must stay within a distance (default none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub connectivity: Option<ConnectivitySpec>,
    /// Circular obstacles.
    #[serde(default, rename = "obstacle", with = "obstacle_list")]
    pub obstacles: Vec<Obstacle>,
    /// The fleet.
    #[serde(default, rename = "robot")]
    pub robots: Vec<RobotSpec>,
}

/// Why a scenario could not be used. Every variant names the key at fault.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario {path}: {source}")]
    Io {
        /// Path given.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong type.
    #[error("scenario: {0}")]
    Parse(String),
    /// A value is impossible.
    #[error("scenario key `{key}`: {message}")]
    Invalid {
        /// The key at fault, e.g. `robot[2].start`.
        key: String,
        /// What is wrong with it.
        message: String,
    },
}

/// Largest number of ticks (`duration / dt`) a scenario may ask for.
pub const MAX_TICKS: usize = 1_000_000;

fn invalid(key: impl Into<String>, message: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        key: key.into(),
        message: message.into(),
    }
}

impl Scenario {
    /// The controller configuration of this scenario, as a builder (the networked agent
    /// adds its real-time margin, see [`crate::realtime`]). At most 8 coupled
    /// neighbours per tick (fewer in smaller fleets): the QP's row count.
    pub fn controller_config(&self) -> ControllerConfigBuilder {
        ControllerConfig::builder()
            .kind(self.controller)
            .model(self.robot_model())
            .stage2_init(self.stage2_init)
            .solver(self.solver)
            .integrator(self.integrator)
            .dt(self.dt)
            .horizon(self.horizon)
            .workspace(self.workspace)
            .v_bounds(self.v_bounds)
            .omega_bounds(self.omega_bounds)
            .q(self.q)
            .r(self.r)
            .disturbance(self.disturbance)
            .g_min(self.g_min)
            .d_safe(self.d_safe)
            .delta(self.delta)
            .consistency(self.consistency)
            .r_comm(self.r_comm)
            .terminal_shrink(self.terminal_shrink)
            .terminal_min(self.terminal_min)
            .goal_tolerance(self.goal_tolerance)
            .obstacles(self.obstacles.clone())
            .max_neighbours(self.robots.len().saturating_sub(1).min(8))
            .connectivity(self.connectivity.as_ref().map(|c| Connectivity {
                max_distance: c.max_distance,
                pairs: c.pairs.clone(),
            }))
    }

    /// The robot model of the `model` key and its parameters (an omni3 key that is
    /// missing reads as NaN here; [`Scenario::validate`] refuses it by name).
    pub fn robot_model(&self) -> RobotModel {
        match self.model {
            ModelName::Unicycle => RobotModel::Unicycle,
            ModelName::Omni3 => RobotModel::Omni3(Omni3 {
                wheel_radius: self.wheel_radius.unwrap_or(f64::NAN),
                base_radius: self.base_radius.unwrap_or(f64::NAN),
                wheel_speed_max: self.wheel_speed_max.unwrap_or(f64::NAN),
            }),
        }
    }

    /// The largest translational speed a robot of this scenario can drive at [m/s]:
    /// `max(v_max, −v_min)` for a unicycle, the fastest input of the wheel-limited set
    /// for omni3.
    pub fn max_speed(&self) -> f64 {
        match self.model {
            ModelName::Unicycle => self.v_bounds[1].max(-self.v_bounds[0]),
            ModelName::Omni3 => self
                .robot_model()
                .input_set(self.v_bounds, self.omega_bounds)
                .max_speed(),
        }
    }

    /// Reads and validates a scenario file.
    ///
    /// # Errors
    /// [`ScenarioError`] naming the key at fault.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text)
    }

    /// Parses and validates a scenario from TOML text.
    ///
    /// # Errors
    /// [`ScenarioError`] naming the key at fault.
    pub fn from_toml_str(text: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    /// The time budget of one tick's solve \[s\]: the `solve_budget` key, or half the
    /// period. Half leaves the other half of the period for what else happens before the
    /// command must land: the wait for late plans (`--plan-grace-ms`, 40 ms of 200), the
    /// tick's lateness and the hop to the gateway, which the agent's pose lead caps at
    /// dt/2 as well (`node`). It is far above a solve's usual time (a few ms on
    /// paper-sim, `docs/measurements.md`), so it cuts only the outliers.
    pub fn solve_budget(&self) -> f64 {
        self.solve_budget.unwrap_or(0.5 * self.dt)
    }

    /// Number of control ticks in the scenario's duration.
    pub fn ticks(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    /// The robot with this id.
    pub fn robot(&self, id: u32) -> Option<&RobotSpec> {
        self.robots.iter().find(|r| r.id == id)
    }

    /// Checks every value; see the module docs for what is accepted.
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`] naming the first key at fault.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let finite = |key: &str, v: &[f64]| -> Result<(), ScenarioError> {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(invalid(key, "must be finite"))
            }
        };
        if self.name.trim().is_empty() {
            return Err(invalid("name", "must not be empty"));
        }
        if !self
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        {
            // '.' for the fixed names of the paper's files (`...-xi1.5`); Zenoh key
            // segments take it.
            return Err(invalid(
                "name",
                "only ASCII letters, digits, '-', '_' and '.' (it is a Zenoh key segment)",
            ));
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(invalid("dt", "must be > 0"));
        }
        if self.horizon < 2 || self.horizon > 200 {
            return Err(invalid("horizon", "must be in 2..=200"));
        }
        if !(self.duration.is_finite() && self.duration >= self.dt) {
            return Err(invalid("duration", "must be ≥ dt"));
        }
        let ticks = self.duration / self.dt;
        if (ticks - ticks.round()).abs() > 1e-6 {
            return Err(invalid(
                "duration",
                format!(
                    "must be a whole number of dt = {} s (got {ticks:.4} ticks)",
                    self.dt
                ),
            ));
        }
        if ticks > MAX_TICKS as f64 {
            return Err(invalid(
                "duration",
                format!("at most {MAX_TICKS} ticks of dt (the simulator keeps every tick)"),
            ));
        }
        finite(
            "workspace",
            &[
                self.workspace[0][0],
                self.workspace[0][1],
                self.workspace[1][0],
                self.workspace[1][1],
            ],
        )?;
        if !(self.workspace[0][0] < self.workspace[1][0]
            && self.workspace[0][1] < self.workspace[1][1])
        {
            return Err(invalid(
                "workspace",
                "must be [[x_min, y_min], [x_max, y_max]] with min < max",
            ));
        }
        finite("v_bounds", &self.v_bounds)?;
        if !(self.v_bounds[0] <= 0.0 && self.v_bounds[1] > 0.0) {
            return Err(invalid(
                "v_bounds",
                "must satisfy v_min ≤ 0 < v_max (the goal needs v = 0)",
            ));
        }
        finite("omega_bounds", &self.omega_bounds)?;
        if !(self.omega_bounds[0] < 0.0 && self.omega_bounds[1] > 0.0) {
            return Err(invalid(
                "omega_bounds",
                "must satisfy omega_min < 0 < omega_max",
            ));
        }
        finite("q", &self.q)?;
        if self.q.iter().any(|&w| w < 0.0) || self.q[0] + self.q[1] <= 0.0 {
            return Err(invalid(
                "q",
                "weights must be ≥ 0 with some weight on position",
            ));
        }
        finite("r", &self.r)?;
        if self.r.iter().any(|&w| w <= 0.0) {
            return Err(invalid("r", "weights must be > 0"));
        }
        finite("disturbance", &self.disturbance)?;
        if self.disturbance.iter().any(|&w| w < 0.0) {
            return Err(invalid("disturbance", "bounds must be ≥ 0"));
        }
        if !(self.g_min.is_finite() && self.g_min > 0.0) {
            return Err(invalid("g_min", "must be > 0"));
        }
        if !(self.d_safe.is_finite() && self.d_safe >= 0.0) {
            return Err(invalid("d_safe", "must be ≥ 0"));
        }
        if !(self.delta.is_finite() && self.delta >= 0.0) {
            return Err(invalid("delta", "must be ≥ 0"));
        }
        finite("consistency", &self.consistency)?;
        if self.consistency.iter().any(|&w| w <= 0.0) {
            return Err(invalid("consistency", "half-widths must be > 0"));
        }
        if !(self.r_comm.is_finite() && self.r_comm > self.g_min) {
            return Err(invalid("r_comm", "must be > g_min"));
        }
        if !(self.terminal_shrink > 0.0 && self.terminal_shrink <= 1.0) {
            return Err(invalid("terminal_shrink", "must be in (0, 1]"));
        }
        if !(self.terminal_min.is_finite() && self.terminal_min > 0.0) {
            return Err(invalid("terminal_min", "must be > 0"));
        }
        if !(self.goal_tolerance.is_finite() && self.goal_tolerance > 0.0) {
            return Err(invalid("goal_tolerance", "must be > 0"));
        }
        if let Some(b) = self.solve_budget {
            if !(b.is_finite() && b > 0.0 && b < self.dt) {
                return Err(invalid(
                    "solve_budget",
                    format!("must be > 0 and < dt = {} s (seconds, like dt)", self.dt),
                ));
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            finite(&format!("obstacle[{i}].center"), &o.center)?;
            if !(o.radius.is_finite() && o.radius > 0.0) {
                return Err(invalid(format!("obstacle[{i}].radius"), "must be > 0"));
            }
        }
        for (key, v) in [
            ("wheel_radius", self.wheel_radius),
            ("base_radius", self.base_radius),
            ("wheel_speed_max", self.wheel_speed_max),
        ] {
            match (self.model, v) {
                (ModelName::Omni3, None) => {
                    return Err(invalid(key, "model = \"omni3\" needs it"));
                }
                (ModelName::Omni3, Some(v)) if !(v.is_finite() && v > 0.0) => {
                    return Err(invalid(key, "must be > 0"));
                }
                (ModelName::Unicycle, Some(_)) => {
                    return Err(invalid(key, "only with model = \"omni3\""));
                }
                _ => {}
            }
        }
        if self.robots.is_empty() {
            return Err(invalid(
                "robot",
                "the fleet is empty: add at least one [[robot]]",
            ));
        }
        let [[x0, y0], [x1, y1]] = self.workspace;
        for (i, r) in self.robots.iter().enumerate() {
            if self.robots[..i].iter().any(|o| o.id == r.id) {
                return Err(invalid(
                    format!("robot[{i}].id"),
                    format!("duplicate id {}", r.id),
                ));
            }
            for (what, pose) in [("start", r.start), ("goal", r.goal)] {
                let key = format!("robot[{i}].{what}");
                finite(&key, &pose)?;
                if !(pose[0] > x0 && pose[0] < x1 && pose[1] > y0 && pose[1] < y1) {
                    return Err(invalid(key, "outside the workspace"));
                }
                for (j, o) in self.obstacles.iter().enumerate() {
                    let d =
                        ((pose[0] - o.center[0]).powi(2) + (pose[1] - o.center[1]).powi(2)).sqrt();
                    if d < o.radius + self.d_safe {
                        return Err(invalid(
                            key,
                            format!("inside obstacle[{j}] (or its d_safe margin): {d:.3} m from its centre"),
                        ));
                    }
                }
            }
            for (j, o) in self.robots[..i].iter().enumerate() {
                for (what, a, b) in [("start", r.start, o.start), ("goal", r.goal, o.goal)] {
                    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                    if d < self.g_min {
                        return Err(invalid(
                            format!("robot[{i}].{what}"),
                            format!("{d:.3} m from robot[{j}].{what}, closer than g_min"),
                        ));
                    }
                }
            }
        }
        if let Some(c) = &self.connectivity {
            if !(c.max_distance.is_finite() && c.max_distance > self.g_min) {
                return Err(invalid("connectivity.max_distance", "must be > g_min"));
            }
            if c.pairs.is_empty() {
                return Err(invalid("connectivity.pairs", "lists no pair"));
            }
            for (i, p) in c.pairs.iter().enumerate() {
                let key = format!("connectivity.pairs[{i}]");
                let (Some(a), Some(b)) = (self.robot(p[0]), self.robot(p[1])) else {
                    return Err(invalid(key, "names a robot id that is not in the fleet"));
                };
                if p[0] == p[1] {
                    return Err(invalid(key, "a pair needs two different robots"));
                }
                for (what, x, y) in [("starts", a.start, b.start), ("goals", a.goal, b.goal)] {
                    let d = (x[0] - y[0]).hypot(x[1] - y[1]);
                    if d > c.max_distance {
                        return Err(invalid(
                            key,
                            format!("the {what} are {d:.3} m apart, more than max_distance"),
                        ));
                    }
                }
            }
        }
        // What the controller itself cannot take, under the same key names.
        self.controller_config()
            .build()
            .map_err(|e| invalid(e.key(), e.problem()))?;
        Ok(())
    }
}

#[cfg(test)]
#[path = "scenario_tests.rs"]
mod tests;
