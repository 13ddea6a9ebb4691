//! tubefleet messages ↔ ROS 2 messages, pure functions.
//!
//! Frames (REP-105 names, one set per robot so that several robots share one ROS graph):
//! - `odom` is published in `robot<N>/odom` with child frame `robot<N>/base_link`: the
//!   gateway's odometry frame, which is the robot's scenario start pose (the gateway's
//!   default) or the scenario's world frame (a gateway started with `--scenario`);
//!   the twist is in the body frame (v along x, ω about z); covariances are zero
//!   (unknown: wheel odometry reports none).
//! - `cmd_vel` is the agent's command in the body frame: v along x, ω about z and, for a
//!   robot that moves sideways (a [`OmniCmd`] with its lateral velocity), v_y along y;
//!   a unicycle's command has `linear.y = 0`.
//! - `plan` is in the world frame (default `map`): the scenario's frame, the one plans
//!   are made in. Pose i is stamped at the plan's stamp + i·dt, when the robot is meant
//!   to be there.
//! - `goal_pose` must be in the world frame, or have an empty frame id (what
//!   `ros2 topic pub` sends by default), which is taken as the world frame.
//!
//! A goal pose is refused, with a [`GoalError`] naming why, when a coordinate is NaN or
//! infinite, the quaternion is far from unit length (|q| outside 0.9..1.1), the frame is
//! another one, or the position lies outside the scenario's workspace. The agent takes a
//! goal as given, so these checks are the only ones between RViz and the controller.

use tubefleet_proto::{Cmd, Goal, Odom, OmniCmd, PlanMsg, Pose2};

use crate::cdr::{
    Header, Odometry, Path, Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Time, Twist,
    TwistWithCovariance, Vector3,
};

/// Frame ids of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frames {
    /// The scenario's world frame (plans, goals), e.g. `map`.
    pub world: String,
    /// The robot's odometry frame, e.g. `robot3/odom`.
    pub odom: String,
    /// The robot's body frame, e.g. `robot3/base_link`.
    pub base: String,
}

impl Frames {
    /// `world`, `robot<N>/odom`, `robot<N>/base_link`.
    pub fn for_robot(world: &str, robot: u32) -> Self {
        Self {
            world: world.to_owned(),
            odom: format!("robot{robot}/odom"),
            base: format!("robot{robot}/base_link"),
        }
    }
}

/// The rotation by `theta` about z.
pub fn quaternion_from_yaw(theta: f64) -> Quaternion {
    let (s, c) = (0.5 * theta).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

/// A unicycle command as a twist: v along x, ω about z.
pub fn twist_from_cmd(c: &Cmd) -> Twist {
    twist_from_omni_cmd(&OmniCmd::from(*c))
}

/// The agent's command as a twist: v along x, v_y along y (0 for a unicycle), ω about z.
pub fn twist_from_omni_cmd(c: &OmniCmd) -> Twist {
    Twist {
        linear: Vector3 {
            x: c.cmd.v,
            y: c.vy,
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: c.cmd.omega,
        },
    }
}

/// The gateway's odometry as `nav_msgs/Odometry`.
pub fn odometry_from_odom(o: &Odom, frames: &Frames) -> Odometry {
    Odometry {
        header: Header {
            stamp: Time::from_unix_us(o.stamp_us),
            frame_id: frames.odom.clone(),
        },
        child_frame_id: frames.base.clone(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: o.pose.x,
                    y: o.pose.y,
                    z: 0.0,
                },
                orientation: quaternion_from_yaw(o.pose.theta),
            },
            covariance: [0.0; 36],
        },
        twist: TwistWithCovariance {
            twist: twist_from_cmd(&Cmd {
                robot: o.robot,
                seq: o.seq,
                stamp_us: o.stamp_us,
                v: o.v,
                omega: o.omega,
            }),
            covariance: [0.0; 36],
        },
    }
}

/// A plan as `nav_msgs/Path` in the world frame, pose i stamped `i·dt_us` after the
/// plan's stamp.
pub fn path_from_plan(p: &PlanMsg, dt_us: u64, world: &str) -> Path {
    let header = |us: u64| Header {
        stamp: Time::from_unix_us(us),
        frame_id: world.to_owned(),
    };
    let poses = p
        .states()
        .iter()
        .zip(0u64..)
        .map(|(s, i)| PoseStamped {
            header: header(p.stamp_us.saturating_add(i.saturating_mul(dt_us))),
            pose: Pose {
                position: Point {
                    x: s[0],
                    y: s[1],
                    z: 0.0,
                },
                orientation: quaternion_from_yaw(s[2]),
            },
        })
        .collect();
    Path {
        header: header(p.stamp_us),
        poses,
    }
}

/// Why a goal pose was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GoalError {
    /// A position or orientation component is NaN or infinite.
    #[error("goal pose has a NaN or infinite component")]
    NotFinite,
    /// The quaternion is far from unit length.
    #[error("goal orientation is not a rotation (|q| = {0})")]
    NotARotation(f64),
    /// The pose is in another frame than the world frame.
    #[error("goal pose is in frame `{found}`, expected `{expected}` (or empty)")]
    WrongFrame {
        /// The frame of the pose.
        found: String,
        /// The world frame.
        expected: String,
    },
    /// The position lies outside the scenario's workspace.
    #[error("goal position ({x}, {y}) is outside the workspace")]
    OutsideWorkspace {
        /// x [m].
        x: f64,
        /// y [m].
        y: f64,
    },
}

/// Heading of a rotation about z, from a quaternion normalised first: atan2 of its
/// rotated x axis (any roll and pitch, which RViz never sends, are dropped).
fn yaw(q: &Quaternion) -> Result<f64, GoalError> {
    let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if !(0.9..=1.1).contains(&n) {
        return Err(GoalError::NotARotation(n));
    }
    let (x, y, z, w) = (q.x / n, q.y / n, q.z / n, q.w / n);
    Ok((2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)))
}

/// A goal pose from ROS as a tubefleet [`Goal`] for `robot` of the fleet tagged `fleet`.
///
/// # Errors
/// [`GoalError`] when the pose is not finite, not a rotation, in another frame or
/// outside `workspace` (`[[x_min, y_min], [x_max, y_max]]`).
pub fn goal_from_pose(
    ps: &PoseStamped,
    world: &str,
    workspace: [[f64; 2]; 2],
    fleet: u32,
    robot: u32,
    seq: u32,
) -> Result<Goal, GoalError> {
    let p = &ps.pose.position;
    let q = &ps.pose.orientation;
    if ![p.x, p.y, p.z, q.x, q.y, q.z, q.w]
        .iter()
        .all(|v| v.is_finite())
    {
        return Err(GoalError::NotFinite);
    }
    let frame = ps.header.frame_id.as_str();
    if !frame.is_empty() && frame != world {
        return Err(GoalError::WrongFrame {
            found: frame.to_owned(),
            expected: world.to_owned(),
        });
    }
    let theta = yaw(q)?;
    let [lo, hi] = workspace;
    if !(lo[0]..=hi[0]).contains(&p.x) || !(lo[1]..=hi[1]).contains(&p.y) {
        return Err(GoalError::OutsideWorkspace { x: p.x, y: p.y });
    }
    Ok(Goal {
        fleet,
        robot,
        seq,
        pose: Pose2 {
            x: p.x,
            y: p.y,
            theta,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const WS: [[f64; 2]; 2] = [[-0.5, -0.5], [2.5, 2.5]];

    fn goal_pose(x: f64, y: f64, q: Quaternion, frame: &str) -> PoseStamped {
        PoseStamped {
            header: Header {
                stamp: Time::default(),
                frame_id: frame.into(),
            },
            pose: Pose {
                position: Point { x, y, z: 0.0 },
                orientation: q,
            },
        }
    }

    #[test]
    fn a_goal_keeps_position_and_heading() {
        for theta in [0.0, 0.7, -2.5, 3.0] {
            let g = goal_from_pose(
                &goal_pose(1.8, 0.3, quaternion_from_yaw(theta), "map"),
                "map",
                WS,
                9,
                3,
                11,
            )
            .map_err(|e| e.to_string());
            let g = g
                .as_ref()
                .map(|g| (g.fleet, g.robot, g.seq, g.pose.x, g.pose.y));
            assert_eq!(g, Ok((9, 3, 11, 1.8, 0.3)));
            let t = goal_from_pose(
                &goal_pose(1.8, 0.3, quaternion_from_yaw(theta), ""),
                "map",
                WS,
                9,
                3,
                11,
            )
            .map(|g| g.pose.theta)
            .unwrap_or(f64::NAN);
            assert!((t - theta).abs() < 1e-12, "{t} vs {theta}");
        }
    }

    #[test]
    fn bad_goals_are_refused_with_the_reason() {
        let id = Quaternion::default();
        let r = |ps: PoseStamped| goal_from_pose(&ps, "map", WS, 1, 1, 1).err();
        assert_eq!(
            r(goal_pose(f64::NAN, 0.0, id, "map")),
            Some(GoalError::NotFinite)
        );
        assert_eq!(
            r(goal_pose(0.0, f64::INFINITY, id, "map")),
            Some(GoalError::NotFinite)
        );
        let nan_q = Quaternion { w: f64::NAN, ..id };
        assert_eq!(
            r(goal_pose(0.0, 0.0, nan_q, "map")),
            Some(GoalError::NotFinite)
        );
        let zero_q = Quaternion { w: 0.0, ..id };
        assert_eq!(
            r(goal_pose(0.0, 0.0, zero_q, "map")),
            Some(GoalError::NotARotation(0.0))
        );
        assert_eq!(
            r(goal_pose(0.0, 0.0, id, "robot1/odom")),
            Some(GoalError::WrongFrame {
                found: "robot1/odom".into(),
                expected: "map".into()
            })
        );
        assert_eq!(
            r(goal_pose(3.0, 0.0, id, "map")),
            Some(GoalError::OutsideWorkspace { x: 3.0, y: 0.0 })
        );
    }

    #[test]
    fn odometry_frames_and_twist() {
        let o = Odom {
            robot: 3,
            seq: 1,
            stamp_us: 1_500_000,
            pose: Pose2 {
                x: 1.0,
                y: 2.0,
                theta: core::f64::consts::FRAC_PI_2,
            },
            v: 0.2,
            omega: -0.1,
        };
        let m = odometry_from_odom(&o, &Frames::for_robot("map", 3));
        assert_eq!(m.header.frame_id, "robot3/odom");
        assert_eq!(m.child_frame_id, "robot3/base_link");
        assert_eq!(
            m.header.stamp,
            Time {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        assert_eq!(m.twist.twist.linear.x, 0.2);
        assert_eq!(m.twist.twist.angular.z, -0.1);
        let q = m.pose.pose.orientation;
        assert!((q.z - core::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
        assert!((q.w - core::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
    }

    #[test]
    fn a_path_has_every_plan_point_stamped_dt_apart() {
        let states = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.1], [0.2, 0.02, 0.2]];
        let p = PlanMsg::new(1, 2, 5, 10_000_000, 0, &states).map_err(|e| e.to_string());
        let Ok(p) = p else {
            panic!("plan: {p:?}");
        };
        let path = path_from_plan(&p, 200_000, "map");
        assert_eq!(path.poses.len(), 3);
        assert_eq!(path.header.frame_id, "map");
        let stamps: Vec<Time> = path.poses.iter().map(|p| p.header.stamp).collect();
        assert_eq!(
            stamps,
            [
                Time {
                    sec: 10,
                    nanosec: 0
                },
                Time {
                    sec: 10,
                    nanosec: 200_000_000
                },
                Time {
                    sec: 10,
                    nanosec: 400_000_000
                }
            ]
        );
        for (ps, s) in path.poses.iter().zip(&states) {
            assert!((ps.pose.position.x - s[0]).abs() <= 0.001);
            assert!((ps.pose.position.y - s[1]).abs() <= 0.001);
        }
    }
}
