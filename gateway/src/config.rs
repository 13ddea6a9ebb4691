//! Gateway configuration (TOML), validated at load time; every error names its key.
//!
//! ```toml
//! robot = 1
//! fleet = "demo"                 # optional; `--fleet` overrides; default "default"
//!
//! [wheels]
//! kind = "diff"                  # "diff" (default) or "omni3", see below
//! radius = 0.033                 # [m], > 0
//! separation = 0.16              # [m], > 0
//! left_radius_multiplier = 1.0   # default 1, > 0
//! right_radius_multiplier = 1.0  # default 1, > 0
//! separation_multiplier = 1.0    # default 1, > 0
//! encoder_resolution = 4096      # counts per wheel revolution, > 0
//!
//! [limits.linear]                # each bound optional (absent: no limit), given in pairs
//! min_velocity = -0.5            # [m/s]
//! max_velocity = 0.5
//! min_acceleration = -1.0        # [m/s²]
//! max_acceleration = 1.0
//! # min_jerk / max_jerk [m/s³]
//!
//! [limits.angular]               # same keys, in rad/s, rad/s², rad/s³
//! min_velocity = -6.3
//! max_velocity = 6.3
//!
//! # [limits.lateral]             # omni3 only: same keys as linear, for v_y; default none
//!
//! [timing]
//! command_timeout = 0.5          # [s] no fresh `cmd` → zero; default 0.5
//! control_period = 0.02          # [s] wheel command period; default 0.02
//!
//! [transport]
//! kind = "serial"                # "serial" or "can"
//! path = "/dev/ttyACM0"          # serial
//! baud = 115200                  # serial, default 115200
//! # kind = "can": interface = "can0", protocol = "tubefleet" (node = 1) or "odrive"
//! # (left_node, right_node, left_direction = 1, right_direction = -1: ±1 axis sign;
//! # omni3: nodes = [a, b, c], one axis per wheel, signs in `wheels.directions`)
//!
//! [loopback]                     # only used by the loopback simulator
//! wheel_time_constant = 0.03     # [s] first-order wheel response; default 0.03
//! firmware_timeout = 0.25        # [s] firmware watchdog; default 0.25
//! firmware_period = 0.01         # [s] encoder report period; default 0.01
//! truth_rate = 50.0              # [Hz] true pose on `truth` (at most one per firmware
//!                                # period); default 50
//! max_wheel_speed = 100.0        # [rad/s] firmware rejects faster commands; default 100
//! disturbance = [0.0, 0.0, 0.0]  # w̄; each component uniform in [−w̄, w̄] per period dt
//! dt = 0.2                       # [s] disturbance period h; default 0.2
//! seed = 1                       # disturbance seed; default 1
//! start = [0.0, 0.0, 0.0]        # true start pose
//! # ODrive loopback only: raise Axis_Error `code` on wheel `axis` (0 left, 1 right; omni3:
//! # wheel 0, 1, 2) `after` seconds, to rehearse a motor fault (see `crate::motor_faults`).
//! # Default: none.
//! # odrive_fault = { axis = 1, code = 0x20, after = 2.0 }
//! ```
//!
//! # Three-wheel omnidirectional robots (`kind = "omni3"`)
//!
//! ```toml
//! [wheels]
//! kind = "omni3"
//! radius = 0.03                  # [m] wheel radius r, > 0
//! base_radius = 0.15             # [m] L: robot centre to each wheel's contact point, > 0
//! angles_deg = [0.0, 120.0, 240.0]  # wheel i sits at angle α_i [°]; this is the default
//! directions = [1, 1, 1]         # ±1 per wheel, default all 1 (see below)
//! encoder_resolution = 4096      # counts per wheel revolution, > 0
//! max_wheel_speed = 30.0         # [rad/s] per wheel, optional (default: no limit)
//! ```
//!
//! Convention: body frame x forward, y left, z up; wheel *i*'s contact point is at
//! `L·(cos α_i, sin α_i)` (α_i counter-clockwise from x) and it rolls tangentially,
//! positive counter-clockwise about the centre (direction `(−sin α_i, cos α_i)`), so for the
//! body twist (v_x, v_y, ω)
//!
//! `ω_i = (−sin α_i · v_x + cos α_i · v_y + L · ω) / r`
//!
//! (see [`crate::kinematics::Omni3Drive`]). `directions[i]` is the sign between that
//! wheel speed and the motor controller's positive turn, on every transport: the gateway
//! sends `directions[i] · ω_i` and reads encoder `i` the same way. The three angles must
//! make the mapping invertible (no two wheels rolling along one line through the same
//! point; the default layout is). The separation keys are refused for omni3, and
//! `base_radius`, `angles_deg`, `directions`, `max_wheel_speed` for diff.
//!
//! Limits: `[limits.linear]` applies to v_x, `[limits.lateral]` to v_y, `[limits.angular]`
//! to ω, each as for diff drive; then, if a wheel would exceed `max_wheel_speed`, the whole
//! body twist is scaled down by one factor so that the fastest wheel turns at exactly
//! `max_wheel_speed`: the direction of motion and the ratio of translation to rotation are
//! kept (clipping wheels one by one would change the motion). The scaled twist is what the
//! limiters remember as sent.
//!
//! Transports for omni3: serial and `protocol = "tubefleet"` CAN send
//! [`firmware_bridge::WheelCommand3`] and read [`firmware_bridge::EncoderReport3`]; ODrive
//! drives three axes `transport.nodes = [a, b, c]` (wheel 0, 1, 2; `left_node`,
//! `right_node` and the axis `*_direction` keys are refused: the signs are
//! `wheels.directions`). Commands come as [`tubefleet_proto::OmniCmd`] (`v` is v_x, `vy`
//! the lateral velocity); odometry reports v_x as `v`.

use std::path::Path;

use serde::Deserialize;

#[path = "config_wheels.rs"]
mod wheels;
use wheels::RawWheels;
pub use wheels::{DiffWheels, Omni3Wheels, Wheels};

/// Configuration errors.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Not TOML, wrong type, or an unknown key (the message names it).
    #[error("{0}")]
    Parse(#[from] toml::de::Error),
    /// A value out of range.
    #[error("`{key}`: {reason}")]
    Invalid {
        /// The offending key, dotted.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
}

fn invalid(key: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        reason: reason.into(),
    }
}

/// Whole gateway configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Robot id.
    pub robot: u32,
    /// Fleet name in key expressions.
    pub fleet: String,
    /// Geometry and encoders.
    pub wheels: Wheels,
    /// Linear limits (v, or v_x for omni3).
    pub linear: AxisLimits,
    /// Angular limits.
    pub angular: AxisLimits,
    /// Lateral limits (v_y; omni3 only, none for diff).
    pub lateral: AxisLimits,
    /// Timing.
    pub timing: Timing,
    /// Transport.
    pub transport: TransportConfig,
    /// Loopback simulator settings.
    pub loopback: LoopbackConfig,
    /// Pose odometry starts from (default: the origin of the odometry frame). Not a file
    /// key: set by `--scenario` so odometry shares the scenario's world frame.
    pub initial_pose: Option<[f64; 3]>,
}

/// Optional limits on one axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisLimits {
    /// Lower velocity bound.
    pub min_velocity: Option<f64>,
    /// Upper velocity bound.
    pub max_velocity: Option<f64>,
    /// Lower acceleration bound (negative).
    pub min_acceleration: Option<f64>,
    /// Upper acceleration bound.
    pub max_acceleration: Option<f64>,
    /// Lower jerk bound (negative).
    pub min_jerk: Option<f64>,
    /// Upper jerk bound.
    pub max_jerk: Option<f64>,
}

/// Timing.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// No fresh command for this long [s] → zero.
    #[serde(default = "default_timeout")]
    pub command_timeout: f64,
    /// Period of wheel commands [s].
    #[serde(default = "default_period")]
    pub control_period: f64,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            command_timeout: default_timeout(),
            control_period: default_period(),
        }
    }
}

fn default_timeout() -> f64 {
    0.5
}
fn default_period() -> f64 {
    0.02
}

/// CAN protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CanProtocol {
    /// Our messages ([`firmware_bridge::can`]) with one node for both wheels.
    Tubefleet {
        /// Node id.
        node: u8,
    },
    /// ODrive CANSimple, one axis per wheel of a differential drive.
    Odrive {
        /// Left axis node id.
        left_node: u8,
        /// Right axis node id.
        right_node: u8,
        /// +1 or −1: axis turn direction that drives the left wheel forward.
        left_direction: i8,
        /// +1 or −1 for the right axis.
        right_direction: i8,
    },
    /// ODrive CANSimple, one axis per wheel of a three-wheel robot (the axis signs are
    /// `wheels.directions`).
    Odrive3 {
        /// Node ids of the axes of wheels 0, 1 and 2.
        nodes: [u8; 3],
    },
}

/// Which transport and its settings.
#[derive(Debug, Clone, PartialEq)]
pub enum TransportConfig {
    /// Serial port with our framing.
    Serial {
        /// Device path.
        path: String,
        /// Baud rate.
        baud: u32,
    },
    /// SocketCAN.
    Can {
        /// Interface name.
        interface: String,
        /// Protocol.
        protocol: CanProtocol,
    },
}

/// Loopback simulator settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopbackConfig {
    /// First-order wheel time constant [s].
    #[serde(default = "d_tau")]
    pub wheel_time_constant: f64,
    /// Firmware watchdog [s].
    #[serde(default = "d_fw_timeout")]
    pub firmware_timeout: f64,
    /// Encoder report period [s].
    #[serde(default = "d_fw_period")]
    pub firmware_period: f64,
    /// How often the true pose is published on `truth` [Hz] (at most once per firmware
    /// period, when the simulator's state is new): what `fleet run`'s continuous-time
    /// check samples.
    #[serde(default = "d_truth_rate")]
    pub truth_rate: f64,
    /// Fastest accepted wheel command [rad/s].
    #[serde(default = "d_max_wheel")]
    pub max_wheel_speed: f64,
    /// Disturbance bound w̄ per period.
    #[serde(default)]
    pub disturbance: [f64; 3],
    /// Disturbance period [s].
    #[serde(default = "d_dt")]
    pub dt: f64,
    /// Disturbance seed.
    #[serde(default = "d_seed")]
    pub seed: u64,
    /// True start pose.
    #[serde(default)]
    pub start: [f64; 3],
    /// An ODrive error the loopback ODrive raises on its own (fault rehearsal).
    #[serde(default)]
    pub odrive_fault: Option<OdriveFaultInjection>,
}

/// A fault the loopback ODrive raises by itself.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdriveFaultInjection {
    /// Wheel: 0 left, 1 right (omni3: 0, 1, 2).
    pub axis: u8,
    /// Axis_Error bits (firmware 0.6.x numbering), non-zero.
    pub code: u32,
    /// Seconds after the simulator starts.
    pub after: f64,
}

impl Default for LoopbackConfig {
    fn default() -> Self {
        Self {
            wheel_time_constant: d_tau(),
            firmware_timeout: d_fw_timeout(),
            firmware_period: d_fw_period(),
            truth_rate: d_truth_rate(),
            max_wheel_speed: d_max_wheel(),
            disturbance: [0.0; 3],
            dt: d_dt(),
            seed: d_seed(),
            start: [0.0; 3],
            odrive_fault: None,
        }
    }
}

fn d_tau() -> f64 {
    0.03
}
fn d_fw_timeout() -> f64 {
    0.25
}
fn d_fw_period() -> f64 {
    0.01
}
fn d_truth_rate() -> f64 {
    50.0
}
fn d_max_wheel() -> f64 {
    100.0
}
fn d_dt() -> f64 {
    0.2
}
fn d_seed() -> u64 {
    1
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    robot: u32,
    fleet: Option<String>,
    wheels: RawWheels,
    #[serde(default)]
    limits: RawLimits,
    #[serde(default)]
    timing: Timing,
    transport: RawTransport,
    #[serde(default)]
    loopback: LoopbackConfig,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    #[serde(default)]
    linear: AxisLimits,
    #[serde(default)]
    angular: AxisLimits,
    lateral: Option<AxisLimits>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTransport {
    kind: String,
    path: Option<String>,
    baud: Option<u32>,
    interface: Option<String>,
    protocol: Option<String>,
    node: Option<u8>,
    left_node: Option<u8>,
    right_node: Option<u8>,
    left_direction: Option<i8>,
    right_direction: Option<i8>,
    nodes: Option<Vec<u8>>,
}

fn positive(key: &'static str, x: f64) -> Result<(), ConfigError> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be finite and > 0, got {x}")))
    }
}

fn check_axis(
    prefix: &'static str,
    keys: [&'static str; 6],
    l: &AxisLimits,
) -> Result<(), ConfigError> {
    let _ = prefix;
    let pairs = [
        (keys[0], keys[1], l.min_velocity, l.max_velocity, false),
        (
            keys[2],
            keys[3],
            l.min_acceleration,
            l.max_acceleration,
            true,
        ),
        (keys[4], keys[5], l.min_jerk, l.max_jerk, true),
    ];
    for (klo, khi, lo, hi, signed) in pairs {
        match (lo, hi) {
            (None, None) => {}
            (Some(_), None) => return Err(invalid(khi, format!("required when `{klo}` is set"))),
            (None, Some(_)) => return Err(invalid(klo, format!("required when `{khi}` is set"))),
            (Some(lo), Some(hi)) => {
                if !lo.is_finite() {
                    return Err(invalid(klo, "must be finite"));
                }
                if !hi.is_finite() {
                    return Err(invalid(khi, "must be finite"));
                }
                if lo > hi {
                    return Err(invalid(klo, format!("must be ≤ `{khi}`")));
                }
                if signed && lo > 0.0 {
                    return Err(invalid(klo, "must be ≤ 0"));
                }
                if signed && hi < 0.0 {
                    return Err(invalid(khi, "must be ≥ 0"));
                }
            }
        }
    }
    Ok(())
}

const LIN: [&str; 6] = [
    "limits.linear.min_velocity",
    "limits.linear.max_velocity",
    "limits.linear.min_acceleration",
    "limits.linear.max_acceleration",
    "limits.linear.min_jerk",
    "limits.linear.max_jerk",
];
const LAT: [&str; 6] = [
    "limits.lateral.min_velocity",
    "limits.lateral.max_velocity",
    "limits.lateral.min_acceleration",
    "limits.lateral.max_acceleration",
    "limits.lateral.min_jerk",
    "limits.lateral.max_jerk",
];
const ANG: [&str; 6] = [
    "limits.angular.min_velocity",
    "limits.angular.max_velocity",
    "limits.angular.min_acceleration",
    "limits.angular.max_acceleration",
    "limits.angular.min_jerk",
    "limits.angular.max_jerk",
];

fn node(key: &'static str, n: Option<u8>) -> Result<u8, ConfigError> {
    match n {
        None => Err(invalid(key, "required")),
        Some(n) if n > 63 => Err(invalid(key, format!("CAN node ids are 0–63, got {n}"))),
        Some(n) => Ok(n),
    }
}

fn direction(key: &'static str, d: Option<i8>, default: i8) -> Result<i8, ConfigError> {
    match d.unwrap_or(default) {
        d @ (1 | -1) => Ok(d),
        d => Err(invalid(key, format!("must be 1 or -1, got {d}"))),
    }
}

impl Config {
    /// Reads and validates a file.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file, or the key that is wrong.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text)
    }

    /// Parses and validates TOML text.
    ///
    /// # Errors
    /// [`ConfigError`] naming the key that is wrong.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let raw: Raw = toml::from_str(text)?;
        let w = raw.wheels.validate()?;
        let omni = matches!(w, Wheels::Omni3(_));
        check_axis("limits.linear", LIN, &raw.limits.linear)?;
        check_axis("limits.angular", ANG, &raw.limits.angular)?;
        if raw.limits.lateral.is_some() && !omni {
            return Err(invalid(
                "limits.lateral",
                "only for `wheels.kind = \"omni3\"` (a differential drive has no lateral motion)",
            ));
        }
        let lateral = raw.limits.lateral.unwrap_or_default();
        check_axis("limits.lateral", LAT, &lateral)?;
        positive("timing.command_timeout", raw.timing.command_timeout)?;
        positive("timing.control_period", raw.timing.control_period)?;
        if raw.timing.control_period >= raw.timing.command_timeout {
            return Err(invalid(
                "timing.control_period",
                "must be shorter than `timing.command_timeout`",
            ));
        }
        let t = raw.transport;
        let transport = match t.kind.as_str() {
            "serial" => {
                let path = t
                    .path
                    .ok_or_else(|| invalid("transport.path", "required for serial"))?;
                if path.is_empty() {
                    return Err(invalid("transport.path", "must not be empty"));
                }
                let baud = t.baud.unwrap_or(115_200);
                if baud == 0 {
                    return Err(invalid("transport.baud", "must be > 0"));
                }
                TransportConfig::Serial { path, baud }
            }
            "can" => {
                let interface = t
                    .interface
                    .ok_or_else(|| invalid("transport.interface", "required for can"))?;
                let protocol = match t.protocol.as_deref().unwrap_or("tubefleet") {
                    "tubefleet" => CanProtocol::Tubefleet {
                        node: node("transport.node", t.node)?,
                    },
                    "odrive" if omni => {
                        for (key, set) in [
                            ("transport.left_node", t.left_node.is_some()),
                            ("transport.right_node", t.right_node.is_some()),
                            ("transport.left_direction", t.left_direction.is_some()),
                            ("transport.right_direction", t.right_direction.is_some()),
                        ] {
                            if set {
                                return Err(invalid(
                                    key,
                                    "not a key of an omni3 robot: give `transport.nodes = \
                                     [a, b, c]` and the signs in `wheels.directions`",
                                ));
                            }
                        }
                        let ids = t.nodes.ok_or_else(|| {
                            invalid("transport.nodes", "required for an omni3 robot on ODrive")
                        })?;
                        let &[a, b, c] = ids.as_slice() else {
                            return Err(invalid(
                                "transport.nodes",
                                format!("three node ids (wheel 0, 1, 2), got {}", ids.len()),
                            ));
                        };
                        let nodes = [a, b, c];
                        for n in nodes {
                            node("transport.nodes", Some(n))?;
                        }
                        if a == b || b == c || a == c {
                            return Err(invalid(
                                "transport.nodes",
                                format!("must be three different node ids, got {nodes:?}"),
                            ));
                        }
                        CanProtocol::Odrive3 { nodes }
                    }
                    "odrive" => {
                        if t.nodes.is_some() {
                            return Err(invalid(
                                "transport.nodes",
                                "only for `wheels.kind = \"omni3\"`: a differential drive has \
                                 `left_node` and `right_node`",
                            ));
                        }
                        let left_node = node("transport.left_node", t.left_node)?;
                        let right_node = node("transport.right_node", t.right_node)?;
                        if left_node == right_node {
                            return Err(invalid(
                                "transport.right_node",
                                "must differ from `transport.left_node`",
                            ));
                        }
                        CanProtocol::Odrive {
                            left_node,
                            right_node,
                            left_direction: direction(
                                "transport.left_direction",
                                t.left_direction,
                                1,
                            )?,
                            right_direction: direction(
                                "transport.right_direction",
                                t.right_direction,
                                -1,
                            )?,
                        }
                    }
                    other => {
                        return Err(invalid(
                            "transport.protocol",
                            format!("expected \"tubefleet\" or \"odrive\", got {other:?}"),
                        ))
                    }
                };
                TransportConfig::Can {
                    interface,
                    protocol,
                }
            }
            other => {
                return Err(invalid(
                    "transport.kind",
                    format!("expected \"serial\" or \"can\", got {other:?}"),
                ))
            }
        };
        let lb = raw.loopback;
        positive("loopback.wheel_time_constant", lb.wheel_time_constant)?;
        positive("loopback.firmware_timeout", lb.firmware_timeout)?;
        positive("loopback.firmware_period", lb.firmware_period)?;
        positive("loopback.truth_rate", lb.truth_rate)?;
        positive("loopback.max_wheel_speed", lb.max_wheel_speed)?;
        positive("loopback.dt", lb.dt)?;
        if lb.disturbance.iter().any(|w| !w.is_finite() || *w < 0.0) {
            return Err(invalid(
                "loopback.disturbance",
                "bounds must be finite and ≥ 0",
            ));
        }
        if lb.start.iter().any(|x| !x.is_finite()) {
            return Err(invalid("loopback.start", "must be finite"));
        }
        if let Some(f) = lb.odrive_fault {
            if usize::from(f.axis) >= w.count() {
                return Err(invalid(
                    "loopback.odrive_fault.axis",
                    format!("must be a wheel index, 0 to {}", w.count() - 1),
                ));
            }
            if f.code == 0 {
                return Err(invalid("loopback.odrive_fault.code", "must be non-zero"));
            }
            if !f.after.is_finite() || f.after < 0.0 {
                return Err(invalid(
                    "loopback.odrive_fault.after",
                    "must be finite and ≥ 0",
                ));
            }
        }
        let fleet = raw.fleet.unwrap_or_else(|| "default".to_owned());
        if fleet.is_empty() || fleet.contains(['/', '*', '$', '?', '#']) {
            return Err(invalid("fleet", "must be a non-empty key-expression chunk"));
        }
        Ok(Self {
            robot: raw.robot,
            fleet,
            wheels: w,
            linear: raw.limits.linear,
            angular: raw.limits.angular,
            lateral,
            timing: raw.timing,
            transport,
            loopback: lb,
            initial_pose: None,
        })
    }
}
