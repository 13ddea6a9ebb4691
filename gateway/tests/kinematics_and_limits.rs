//! Kinematics round trip and the diff_drive_controller-style limits, as documented.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use tubefleet_gateway::config::AxisLimits;
use tubefleet_gateway::kinematics::{DiffDrive, SpeedLimiter};
use tubefleet_gateway::odometry::Odometry;

fn kin(extra: &str) -> DiffDrive {
    DiffDrive::new(&common::diff_wheels(&common::config(extra)))
}

#[test]
fn twist_to_wheels_to_twist_round_trips() {
    for k in [kin(""), {
        let mut w = common::diff_wheels(&common::config(""));
        w.left_radius_multiplier = 1.02;
        w.right_radius_multiplier = 0.97;
        w.separation_multiplier = 1.05;
        DiffDrive::new(&w)
    }] {
        for &(v, w) in &[
            (0.0, 0.0),
            (0.3, 0.0),
            (0.0, 2.0),
            (-0.2, 1.3),
            (0.45, -6.0),
        ] {
            let ws = k.wheel_speeds(v, w);
            let (v2, w2) = k.twist(ws);
            assert!(
                (v - v2).abs() < 1e-12 && (w - w2).abs() < 1e-12,
                "({v}, {w}) → {ws:?} → ({v2}, {w2})"
            );
        }
    }
}

#[test]
fn wheel_speeds_follow_the_documented_formula() {
    let k = kin("");
    // r = 0.033, s = 0.16: v_l = (v − ω s/2)/r, v_r = (v + ω s/2)/r.
    let ws = k.wheel_speeds(0.2, 1.0);
    assert!((ws.left - (0.2 - 0.08) / 0.033).abs() < 1e-12);
    assert!((ws.right - (0.2 + 0.08) / 0.033).abs() < 1e-12);
}

fn limits(v: (f64, f64), a: Option<(f64, f64)>, j: Option<(f64, f64)>) -> SpeedLimiter {
    SpeedLimiter::new(AxisLimits {
        min_velocity: Some(v.0),
        max_velocity: Some(v.1),
        min_acceleration: a.map(|x| x.0),
        max_acceleration: a.map(|x| x.1),
        min_jerk: j.map(|x| x.0),
        max_jerk: j.map(|x| x.1),
    })
}

#[test]
fn velocity_limits_clip() {
    let l = limits((-0.2, 0.5), None, None);
    assert_eq!(l.limit(0.9, 0.0, 0.0, 0.02), 0.5);
    assert_eq!(l.limit(-0.9, 0.0, 0.0, 0.02), -0.2);
    assert_eq!(l.limit(0.3, 0.0, 0.0, 0.02), 0.3);
}

#[test]
fn acceleration_limits_ramp_at_the_limit() {
    let l = limits((-1.0, 1.0), Some((-2.0, 1.0)), None);
    let dt = 0.02;
    let (mut v0, mut v1) = (0.0, 0.0);
    let mut seq = vec![];
    for _ in 0..30 {
        let v = l.limit(0.5, v0, v1, dt);
        seq.push(v);
        v1 = v0;
        v0 = v;
    }
    // +1 m/s² for 0.5 m/s takes 0.5 s = 25 periods.
    assert!((seq[0] - 0.02).abs() < 1e-12);
    assert!((seq[24] - 0.5).abs() < 1e-9, "{seq:?}");
    assert!((seq[29] - 0.5).abs() < 1e-12);
    // Braking at −2 m/s².
    let v = l.limit(0.0, 0.5, 0.5, dt);
    assert!((v - 0.46).abs() < 1e-12);
    // Two ticks at one instant (or a clock going back) are no licence to jump.
    assert_eq!(l.limit(0.5, 0.1, 0.1, 0.0), 0.1);
    assert_eq!(l.limit(0.5, 0.1, 0.1, -0.01), 0.1);
    assert_eq!(l.limit(0.5, 0.1, 0.1, f64::NAN), 0.1);
}

#[test]
fn jerk_limits_bound_the_change_of_acceleration() {
    let l = limits((-5.0, 5.0), Some((-10.0, 10.0)), Some((-50.0, 50.0)));
    let dt = 0.02;
    // From rest, the first step can change velocity by at most jerk·2·dt².
    let v = l.limit(1.0, 0.0, 0.0, dt);
    assert!((v - 50.0 * 2.0 * dt * dt).abs() < 1e-12, "{v}");
}

#[test]
fn exact_arc_odometry_is_exact_for_a_constant_twist() {
    let k = kin("");
    let mut o = Odometry::new(k);
    let (v, w) = (0.2, 0.5);
    let ws = k.wheel_speeds(v, w);
    // Coarse 0.5 s steps: exact arcs give the exact circle regardless of step size.
    for i in 0..=10 {
        let t = 0.5 * f64::from(i);
        o.update(ws.left * t, ws.right * t, t);
    }
    let s = o.state();
    let (r, th) = (v / w, w * 5.0);
    assert!((s.x - r * th.sin()).abs() < 1e-12);
    assert!((s.y - r * (1.0 - th.cos())).abs() < 1e-12);
    assert!((s.theta - th).abs() < 1e-12);
    assert!((s.v - v).abs() < 1e-12 && (s.omega - w).abs() < 1e-12);
}
