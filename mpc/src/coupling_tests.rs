//! The late-neighbour rows against the claim of `Controller::late_rows`: whatever plan
//! the late neighbour made (within reach of where its older plan has it) and whatever
//! tilt its separating plane has, a robot keeping its late rows keeps its half of the gap.

#![allow(clippy::expect_used)]

use crate::config::ControllerConfig;
use crate::controller::Controller;
use crate::ocp::{NbRow, LIN_BUFFER};
use crate::plan::Plan;

/// A small deterministic generator (no dependency): uniform in [0, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The largest mᵀu over {u : nᵀ(p + u) ≤ rhs for the three rows}: at a vertex of two
/// rows whose normals' cone holds m and which keeps the third; None when there is none
/// (unbounded towards m).
fn lp_max(rows: &[NbRow; 3], p: [f64; 2], m: [f64; 2]) -> Option<f64> {
    let mut best: Option<f64> = None;
    for (a, b) in [(0, 1), (1, 2), (0, 2)] {
        let (na, nb) = (rows[a].n, rows[b].n);
        let det = na[0] * nb[1] - na[1] * nb[0];
        if det.abs() < 1e-12 {
            continue;
        }
        // m = λ na + μ nb with λ, μ ≥ 0: the maximum is at the vertex of a and b.
        let lam = (m[0] * nb[1] - m[1] * nb[0]) / det;
        let mu = (na[0] * m[1] - na[1] * m[0]) / det;
        if lam < -1e-12 || mu < -1e-12 {
            continue;
        }
        let (ra, rb) = (
            rows[a].rhs - na[0] * p[0] - na[1] * p[1],
            rows[b].rhs - nb[0] * p[0] - nb[1] * p[1],
        );
        // The vertex itself, which must keep the third row.
        let vx = [
            (ra * nb[1] - rb * na[1]) / det,
            (na[0] * rb - nb[0] * ra) / det,
        ];
        let c = 3 - a - b;
        let nc = rows[c].n;
        if nc[0] * vx[0] + nc[1] * vx[1] > rows[c].rhs - nc[0] * p[0] - nc[1] * p[1] + 1e-9 {
            continue;
        }
        let v = lam * ra + mu * rb;
        best = Some(best.map_or(v, |x: f64| x.max(v)));
    }
    best
}

#[test]
fn a_robot_keeping_its_late_rows_keeps_its_half_of_the_gap() {
    let cfg = ControllerConfig::builder().build().expect("default config");
    let ctrl = Controller::new(&cfg, 1, [0.0; 3]).expect("controller");
    let half = 0.5 * ctrl.g_prime + ctrl.tube.r_p;
    let step = cfg.v_bounds[1].abs().max(cfg.v_bounds[0].abs()) * cfg.dt;
    // What the floor of the rows leaves at most: room 2·buffer over the cosine of half
    // the angle between two neighbouring normals (at most 120°, when it may be anywhere).
    let floor = 2.0 * LIN_BUFFER / (std::f64::consts::PI / 3.0).cos();
    let mut rng = Lcg(7);
    let (mut checked, mut pinned) = (0, 0);
    for _ in 0..4000 {
        let k = 20 + (rng.next() * 5.0) as u64;
        let lag = 1 + (rng.next() * 3.0) as u64;
        let q_k = k - 1 - lag;
        // The late neighbour's older plan: a straight line at up to top speed.
        let (x0, y0, h) = (rng.next() * 4.0, rng.next() * 4.0, rng.next() * 6.3);
        let v = step * rng.next();
        let states: Vec<[f64; 3]> = (0..=cfg.horizon)
            .map(|i| [x0 + v * i as f64 * h.cos(), y0 + v * i as f64 * h.sin(), h])
            .collect();
        let q = Plan {
            k: q_k,
            states,
            inputs: vec![[v / cfg.dt, 0.0, 0.0]; cfg.horizon],
            parked: false,
        };
        let kk = (rng.next() * cfg.horizon as f64) as usize;
        let pi = [rng.next() * 4.0, rng.next() * 4.0, 0.0];
        let rows = ctrl.late_rows(k, kk, pi, &q);
        // Where its missing plan may be: within reach of q one step after it was made.
        let centre = q.state_at(q_k + 1);
        let reach = step * (kk as f64 + lag as f64) + lag as f64 * ctrl.anchor_jump();
        let (a, r) = (
            rng.next() * std::f64::consts::TAU,
            reach * rng.next().sqrt(),
        );
        let pj = [centre[0] + r * a.cos(), centre[1] + r * a.sin()];
        let (dx, dy) = (pj[0] - pi[0], pj[1] - pi[1]);
        let d = dx.hypot(dy);
        if d < 1e-6 {
            continue;
        }
        // Its separating plane as it makes it from the two previous plans.
        let phi = ctrl.tilt(d);
        let n = [dx / d, dy / d];
        let m = [
            phi.cos() * n[0] - phi.sin() * n[1],
            phi.sin() * n[0] + phi.cos() * n[1],
        ];
        let g = d * phi.cos();
        let its_half = (0.5 * g - half).max(LIN_BUFFER);
        let Some(mine) = lp_max(&rows, [pi[0], pi[1]], m) else {
            panic!("late rows unbounded towards a plane the neighbour may use: {rows:?}, m {m:?}");
        };
        // The pair's separation along m: g − its half − mine ≥ 2c (or, for previous
        // plans already nearer than that, not nearer than they are less the floors).
        let need = (g - its_half - 2.0 * half).max(0.0);
        assert!(
            mine <= need + floor + 1e-9,
            "robot may move {mine} towards a neighbour leaving it {need} (d {d}, reach {reach})"
        );
        checked += 1;
        if mine <= floor + 1e-9 {
            pinned += 1;
        }
    }
    assert!(checked > 3000, "{checked}");
    // Both regimes are exercised: some rows leave room, some pin the robot.
    assert!(
        pinned > 100 && pinned < checked - 100,
        "{pinned} of {checked}"
    );
}
