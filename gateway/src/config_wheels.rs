//! The `[wheels]` table of the gateway configuration: differential drive or three omni
//! wheels (conventions in the parent module's docs), validated into [`Wheels`].

use serde::Deserialize;

use super::{invalid, positive, ConfigError};

/// Wheel geometry, by `wheels.kind`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wheels {
    /// `kind = "diff"` (the default): two wheels, differential drive.
    Diff(DiffWheels),
    /// `kind = "omni3"`: three omni wheels.
    Omni3(Omni3Wheels),
}

impl Wheels {
    /// Encoder counts per wheel revolution.
    pub fn encoder_resolution(&self) -> u32 {
        match self {
            Self::Diff(w) => w.encoder_resolution,
            Self::Omni3(w) => w.encoder_resolution,
        }
    }

    /// Number of driven wheels (2 or 3).
    pub fn count(&self) -> usize {
        match self {
            Self::Diff(_) => 2,
            Self::Omni3(_) => 3,
        }
    }
}

/// Differential-drive geometry (`kind = "diff"`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffWheels {
    /// Nominal wheel radius [m].
    pub radius: f64,
    /// Nominal wheel separation [m].
    pub separation: f64,
    /// Left radius multiplier.
    pub left_radius_multiplier: f64,
    /// Right radius multiplier.
    pub right_radius_multiplier: f64,
    /// Separation multiplier.
    pub separation_multiplier: f64,
    /// Encoder counts per wheel revolution.
    pub encoder_resolution: u32,
}

/// Three-wheel omnidirectional geometry (`kind = "omni3"`; convention in the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Omni3Wheels {
    /// Wheel radius r [m].
    pub radius: f64,
    /// Centre to wheel contact L [m].
    pub base_radius: f64,
    /// Mounting angles α_i [rad] (the file gives degrees, `angles_deg`).
    pub angles: [f64; 3],
    /// ±1 per wheel: motor turn per kinematic wheel turn.
    pub directions: [i8; 3],
    /// Encoder counts per wheel revolution.
    pub encoder_resolution: u32,
    /// Fastest wheel speed the gateway commands [rad/s] (None: no limit).
    pub max_wheel_speed: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWheels {
    kind: Option<String>,
    radius: f64,
    separation: Option<f64>,
    left_radius_multiplier: Option<f64>,
    right_radius_multiplier: Option<f64>,
    separation_multiplier: Option<f64>,
    encoder_resolution: u32,
    base_radius: Option<f64>,
    angles_deg: Option<[f64; 3]>,
    directions: Option<[i8; 3]>,
    max_wheel_speed: Option<f64>,
}

impl RawWheels {
    pub(super) fn validate(self) -> Result<Wheels, ConfigError> {
        positive("wheels.radius", self.radius)?;
        if self.encoder_resolution == 0 {
            return Err(invalid("wheels.encoder_resolution", "must be > 0"));
        }
        let refuse = |key: &'static str, set: bool, kind: &str| {
            if set {
                Err(invalid(
                    key,
                    format!("not a key of `wheels.kind = \"{kind}\"`"),
                ))
            } else {
                Ok(())
            }
        };
        match self.kind.as_deref().unwrap_or("diff") {
            "diff" => {
                for (key, set) in [
                    ("wheels.base_radius", self.base_radius.is_some()),
                    ("wheels.angles_deg", self.angles_deg.is_some()),
                    ("wheels.directions", self.directions.is_some()),
                    ("wheels.max_wheel_speed", self.max_wheel_speed.is_some()),
                ] {
                    refuse(key, set, "diff")?;
                }
                let separation = self.separation.ok_or_else(|| {
                    invalid("wheels.separation", "required for `wheels.kind = \"diff\"`")
                })?;
                let w = DiffWheels {
                    radius: self.radius,
                    separation,
                    left_radius_multiplier: self.left_radius_multiplier.unwrap_or(1.0),
                    right_radius_multiplier: self.right_radius_multiplier.unwrap_or(1.0),
                    separation_multiplier: self.separation_multiplier.unwrap_or(1.0),
                    encoder_resolution: self.encoder_resolution,
                };
                positive("wheels.separation", w.separation)?;
                positive("wheels.left_radius_multiplier", w.left_radius_multiplier)?;
                positive("wheels.right_radius_multiplier", w.right_radius_multiplier)?;
                positive("wheels.separation_multiplier", w.separation_multiplier)?;
                Ok(Wheels::Diff(w))
            }
            "omni3" => {
                for (key, set) in [
                    ("wheels.separation", self.separation.is_some()),
                    (
                        "wheels.left_radius_multiplier",
                        self.left_radius_multiplier.is_some(),
                    ),
                    (
                        "wheels.right_radius_multiplier",
                        self.right_radius_multiplier.is_some(),
                    ),
                    (
                        "wheels.separation_multiplier",
                        self.separation_multiplier.is_some(),
                    ),
                ] {
                    refuse(key, set, "omni3")?;
                }
                let base_radius = self.base_radius.ok_or_else(|| {
                    invalid(
                        "wheels.base_radius",
                        "required for `wheels.kind = \"omni3\"`",
                    )
                })?;
                positive("wheels.base_radius", base_radius)?;
                let deg = self.angles_deg.unwrap_or([0.0, 120.0, 240.0]);
                if deg.iter().any(|a| !a.is_finite()) {
                    return Err(invalid("wheels.angles_deg", "must be finite"));
                }
                let angles = deg.map(f64::to_radians);
                if !crate::kinematics::omni3_invertible(angles) {
                    return Err(invalid(
                        "wheels.angles_deg",
                        format!(
                            "{deg:?}: these wheels cannot produce every body motion (the \
                             wheel-speed mapping is singular); e.g. [0, 120, 240]"
                        ),
                    ));
                }
                let directions = self.directions.unwrap_or([1; 3]);
                if let Some(d) = directions.iter().find(|d| !matches!(d, 1 | -1)) {
                    return Err(invalid(
                        "wheels.directions",
                        format!("each must be 1 or -1, got {d}"),
                    ));
                }
                if let Some(m) = self.max_wheel_speed {
                    positive("wheels.max_wheel_speed", m)?;
                }
                Ok(Wheels::Omni3(Omni3Wheels {
                    radius: self.radius,
                    base_radius,
                    angles,
                    directions,
                    encoder_resolution: self.encoder_resolution,
                    max_wheel_speed: self.max_wheel_speed,
                }))
            }
            other => Err(invalid(
                "wheels.kind",
                format!("expected \"diff\" or \"omni3\", got {other:?}"),
            )),
        }
    }
}
