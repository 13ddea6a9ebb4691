//! Three-wheel omni kinematics: wheel speeds for known body velocities, computed by hand
//! from `ω_i = (−sin α_i·v_x + cos α_i·v_y + L·ω)/r`, and back; the round trip over many
//! twists and layouts; the uniform scaling to the per-wheel limit; the lateral limiter;
//! and odometry against a fine numerical integration of the body motion.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use tubefleet_gateway::config::{Omni3Wheels, Wheels};
use tubefleet_gateway::control::GatewayCore;
use tubefleet_gateway::kinematics::Omni3Drive;
use tubefleet_gateway::odometry::Odometry;

/// √3/2.
const S3: f64 = 0.866_025_403_784_438_6;

fn wheels(c: &tubefleet_gateway::Config) -> Omni3Wheels {
    match c.wheels {
        Wheels::Omni3(w) => w,
        other => panic!("not omni: {other:?}"),
    }
}

/// r = 0.03 m, L = 0.15 m, wheels at 0°, 120°, 240°.
fn drive(extra: &str) -> Omni3Drive {
    Omni3Drive::new(&wheels(&common::omni_config(extra)))
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn wheel_speeds_of_known_body_velocities() {
    let k = drive("");
    // Pure v_x = 0.3 m/s: wheel 0 (at the front, rolling sideways) stands; wheels 1 and 2
    // turn ∓ sin 120° · 0.3 / 0.03 = ∓ 8.660 rad/s.
    let vx = k.wheel_speeds(0.3, 0.0, 0.0);
    assert!(close(vx, [0.0, -10.0 * S3, 10.0 * S3], 1e-12), "{vx:?}");
    // Pure v_y = 0.3 m/s: cos α_i · 10 = 10, −5, −5.
    let vy = k.wheel_speeds(0.0, 0.3, 0.0);
    assert!(close(vy, [10.0, -5.0, -5.0], 1e-12), "{vy:?}");
    // Pure ω = 2 rad/s: L ω / r = 0.15 · 2 / 0.03 = 10 on every wheel.
    let w = k.wheel_speeds(0.0, 0.0, 2.0);
    assert!(close(w, [10.0, 10.0, 10.0], 1e-12), "{w:?}");
    // A mix is the sum: [20, 5 − 8.660, 5 + 8.660].
    let mix = k.wheel_speeds(0.3, 0.3, 2.0);
    let want = [20.0, 5.0 - 10.0 * S3, 5.0 + 10.0 * S3];
    assert!(close(mix, want, 1e-12), "{mix:?}");
}

#[test]
fn known_wheel_speeds_give_the_body_velocities_back() {
    let k = drive("");
    for (wheel, twist) in [
        ([0.0, -10.0 * S3, 10.0 * S3], [0.3, 0.0, 0.0]),
        ([10.0, -5.0, -5.0], [0.0, 0.3, 0.0]),
        ([10.0, 10.0, 10.0], [0.0, 0.0, 2.0]),
        ([20.0, 5.0 - 10.0 * S3, 5.0 + 10.0 * S3], [0.3, 0.3, 2.0]),
    ] {
        let (vx, vy, w) = k.twist(wheel);
        assert!(
            close([vx, vy, w], twist, 1e-12),
            "{wheel:?} → {vx} {vy} {w}"
        );
    }
}

#[test]
fn direction_signs_flip_what_the_motor_sees_and_reads() {
    let k = drive("");
    let flipped = Omni3Drive::new(&Omni3Wheels {
        directions: [1, -1, 1],
        ..wheels(&common::omni_config(""))
    });
    let (a, b) = (
        k.wheel_speeds(0.0, 0.3, 0.0),
        flipped.wheel_speeds(0.0, 0.3, 0.0),
    );
    assert_eq!((b[0], b[1], b[2]), (a[0], -a[1], a[2]));
    let (vx, vy, w) = flipped.twist(b);
    assert!(close([vx, vy, w], [0.0, 0.3, 0.0], 1e-12));
}

/// SplitMix64 in [−1, 1).
fn rng(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    2.0 * ((z >> 11) as f64 / (1u64 << 53) as f64) - 1.0
}

#[test]
fn body_to_wheels_to_body_round_trips_for_any_twist_and_layout() {
    let mut s = 7u64;
    for _ in 0..2000 {
        // A layout near the standard one (each wheel within ±40° of it), random sizes.
        let base = [0.0, 120.0, 240.0];
        let deg = base.map(|a: f64| a + 40.0 * rng(&mut s));
        let dirs = [0, 1, 2].map(|_| if rng(&mut s) < 0.0 { -1 } else { 1 });
        let k = Omni3Drive::new(&Omni3Wheels {
            radius: 0.02 + 0.05 * (rng(&mut s) + 1.0),
            base_radius: 0.05 + 0.2 * (rng(&mut s) + 1.0),
            angles: deg.map(f64::to_radians),
            directions: dirs,
            encoder_resolution: 4096,
            max_wheel_speed: None,
        });
        let t = [rng(&mut s), rng(&mut s), 6.0 * rng(&mut s)];
        let w = k.wheel_speeds(t[0], t[1], t[2]);
        let (vx, vy, om) = k.twist(w);
        assert!(
            close([vx, vy, om], t, 1e-9),
            "{deg:?}: {t:?} → {w:?} → {vx} {vy} {om}"
        );
    }
}

#[test]
fn a_command_beyond_the_wheel_limit_is_scaled_down_keeping_its_direction() {
    // Fastest wheel of (0.3, 0.3, 2) is wheel 0 at 20 rad/s; the limit 10 halves the twist.
    let cfg = common::omni_config("");
    let cfg = tubefleet_gateway::Config {
        wheels: Wheels::Omni3(Omni3Wheels {
            max_wheel_speed: Some(10.0),
            ..wheels(&cfg)
        }),
        ..cfg
    };
    let mut core = GatewayCore::new(&cfg, 0.0);
    assert!(core.on_omni_cmd(0.0, &common::omni_cmd(1, 0.3, 0.3, 2.0)));
    let t = core.tick(0.02);
    assert!(
        close([t.twist.0, t.vy, t.twist.1], [0.15, 0.15, 1.0], 1e-12),
        "{t:?}"
    );
    let w = [t.wheels[0], t.wheels[1], t.wheels[2]];
    let want = [10.0, 2.5 - 5.0 * S3, 2.5 + 5.0 * S3];
    assert!(close(w, want, 1e-12), "{w:?}");
    // Within the limit nothing changes.
    assert!(core.on_omni_cmd(0.03, &common::omni_cmd(2, 0.0, 0.1, 0.0)));
    let t = core.tick(0.04);
    assert!(
        close([t.twist.0, t.vy, t.twist.1], [0.0, 0.1, 0.0], 1e-12),
        "{t:?}"
    );
    assert!(close(
        [t.wheels[0], t.wheels[1], t.wheels[2]],
        [10.0 / 3.0, -5.0 / 3.0, -5.0 / 3.0],
        1e-12
    ));
}

#[test]
fn the_lateral_limiter_bounds_vy_and_a_diff_drive_refuses_it() {
    let mut core = GatewayCore::new(
        &common::omni_config(
            "[limits.lateral]\nmin_velocity = -0.1\nmax_velocity = 0.1\n\
             min_acceleration = -1.0\nmax_acceleration = 1.0\n",
        ),
        0.0,
    );
    assert!(core.on_omni_cmd(0.0, &common::omni_cmd(1, 0.2, 0.5, 0.0)));
    // 1 m/s² over the nominal 20 ms period: 0.02 m/s, then the velocity bound.
    let t = core.tick(0.0);
    assert!((t.vy - 0.02).abs() < 1e-12 && t.twist.0 == 0.2, "{t:?}");
    let mut now = 0.0;
    let mut last = t;
    for k in 2..20 {
        now += 0.02;
        core.on_omni_cmd(now, &common::omni_cmd(k, 0.2, 0.5, 0.0));
        last = core.tick(now);
    }
    assert!((last.vy - 0.1).abs() < 1e-12, "{last:?}");
    // A unicycle command is an omni command without a lateral part.
    assert!(core.on_cmd(now, &common::cmd(100, 0.2, 0.0)));

    let mut diff = GatewayCore::new(&common::config(""), 0.0);
    assert!(!diff.on_omni_cmd(0.0, &common::omni_cmd(1, 0.2, 0.1, 0.0)));
    assert_eq!(diff.tick(0.02).twist, (0.0, 0.0), "nothing accepted");
    assert!(diff.on_omni_cmd(0.03, &common::omni_cmd(2, 0.2, 0.0, 0.1)));
    let t = diff.tick(0.04);
    assert_eq!((t.twist, t.vy, t.wheels.len()), ((0.2, 0.1), 0.0, 2));
    let mut omni = GatewayCore::new(&common::omni_config(""), 0.0);
    assert!(!omni.on_omni_cmd(0.0, &common::omni_cmd(1, 0.0, f64::NAN, 0.0)));
}

/// A fine midpoint-rule integration of ẋ = R(θ)·(v_x, v_y), θ̇ = ω for `secs`, heading
/// wrapped at the end.
fn integrate_fine(twist: [f64; 3], secs: f64) -> [f64; 3] {
    let n = 100_000;
    let dt = secs / f64::from(n);
    let mut p = [0.0f64; 3];
    for _ in 0..n {
        let (s, c) = (p[2] + twist[2] * dt / 2.0).sin_cos();
        p[0] += (c * twist[0] - s * twist[1]) * dt;
        p[1] += (s * twist[0] + c * twist[1]) * dt;
        p[2] += twist[2] * dt;
    }
    p[2] = tubefleet_gateway::odometry::wrap_angle(p[2]);
    p
}

#[test]
fn odometry_of_a_constant_twist_follows_the_body_motion() {
    let k = drive("");
    for twist in [
        [0.0, 0.2, 0.0],  // sideways
        [0.0, 0.0, 1.0],  // rotation in place
        [0.2, -0.1, 0.5], // translating while turning
    ] {
        let mut o = Odometry::new(k);
        let w = k.wheel_speeds(twist[0], twist[1], twist[2]);
        // Coarse 0.25 s encoder samples over 4 s.
        for i in 0..=16 {
            let t = 0.25 * f64::from(i);
            o.update_wheels(&w.map(|x| x * t), t);
        }
        let s = o.state();
        let want = integrate_fine(twist, 4.0);
        let err = (s.x - want[0]).hypot(s.y - want[1]);
        assert!(err < 1e-5, "{twist:?}: odometry {s:?}, integrated {want:?}");
        assert!((s.theta - want[2]).abs() < 1e-9, "{twist:?}: {s:?}");
        assert!(close([s.v, s.vy, s.omega], twist, 1e-9), "{s:?}");
    }
}
