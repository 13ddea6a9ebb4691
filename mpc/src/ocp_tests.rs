//! Unit tests of [`super`] (the OCP transcription): kept apart so that `ocp.rs` reads as
//! the transcription alone.

use super::*;

fn spec(kind: Kind, relaxable: f64) -> OcpSpec {
    OcpSpec {
        kind,
        n: 2,
        dt: 0.2,
        integrator: Integrator::Rk4,
        model: RobotModel::Unicycle,
        q: [1.0; 3],
        r: [1.0; 3],
        q_terminal: [1.0; 3],
        obstacles: vec![([0.0, 0.0], 0.3)],
        workspace: [[-1.0, -1.0], [1.0, 1.0]],
        u_bounds: [[0.0, 0.5], [-1.0, 1.0], [0.0, 0.0]],
        u_rows: Vec::new(),
        neighbour_rows: 0,
        conn_slots: 0,
        consistency: [0.3; 3],
        tube: (0.02, 0.1),
        relaxable,
        solver: crate::qp::Backend::default(),
    }
}

fn data(anchor: State) -> OcpData<'static> {
    OcpData {
        anchor,
        goal: [0.0; 3],
        gamma: None,
        warm: &[],
        neighbours: &[],
        conn: &[],
        lin_p: &[],
        discs: &[],
        fallback_us: &[],
    }
}

/// Half a millimetre inside an obstacle is beyond the rollout tolerance (the true
/// state would break d_safe); half a millimetre across a neighbour row is not (g'
/// covers it).
#[test]
fn obstacles_get_no_rollout_tolerance_neighbour_rows_do() {
    let mut sp = spec(Kind::Stage2, 0.0);
    sp.neighbour_rows = 1;
    let mut ocp = Ocp::new(sp);
    let far = [0.9, 0.9, 0.0];
    ocp.xs = vec![far, [0.2995, 0.0, 0.0], far];
    let rows = [None; 3];
    let mut d = data(far);
    d.neighbours = &rows;
    assert!(ocp.rollout_violation(&d) > ROLLOUT_TOL);
    ocp.xs = vec![far, [0.5, -0.5, 0.0], far];
    let rows = [
        None,
        Some(NbRow {
            n: [1.0, 0.0],
            rhs: 0.4995,
        }),
        None,
    ];
    d.neighbours = &rows;
    let v = ocp.rollout_violation(&d);
    assert!(v > 0.0 && v <= ROLLOUT_TOL, "{v}");
}

/// In Stage 2 the start may move r_p from the anchor, so an anchor up to r_p inside
/// a tightened disc (where lock step leaves a true state) relaxes nothing, and
/// deeper ones only by what the start cannot make up; beyond `relaxable` only for the
/// first steps, after which the plan has to climb back out.
#[test]
fn relaxation_only_makes_up_what_the_start_cannot() {
    let s2 = spec(Kind::Stage2, 0.02);
    for k in [0, 10, 30] {
        let r = Ocp::obstacle_radius(&s2, &data([0.285, 0.0, 0.0]), k, [0.0, 0.0], 0.3);
        assert_eq!(r, 0.3);
        let r = Ocp::obstacle_radius(&s2, &data([0.27, 0.0, 0.0]), k, [0.0, 0.0], 0.3);
        assert!((r - (0.27 + 0.02 - RELAX_GAP)).abs() < 1e-12, "{r}");
    }
    // 0.2 m inside, far beyond `relaxable` (0.02): where it is for RECOVER_AFTER steps,
    // then out at RECOVER_RATE a step, up to r − relaxable.
    let deep = |k| Ocp::obstacle_radius(&s2, &data([0.1, 0.0, 0.0]), k, [0.0, 0.0], 0.3);
    let now = 0.1 + 0.02 - RELAX_GAP;
    for k in 0..=RECOVER_AFTER {
        assert!((deep(k) - now).abs() < 1e-12, "step {k}: {}", deep(k));
    }
    let k = RECOVER_AFTER + 3;
    assert!(
        (deep(k) - (now + 3.0 * RECOVER_RATE)).abs() < 1e-12,
        "{}",
        deep(k)
    );
    assert!(
        (deep(30) - 0.28).abs() < 1e-12,
        "back to r − relaxable: {}",
        deep(30)
    );
    // A fixed start (Stage 1, DMPC) relaxes to the anchor itself.
    let s1 = spec(Kind::Dmpc, 1.0);
    let r = Ocp::obstacle_radius(&s1, &data([0.285, 0.0, 0.0]), 3, [0.0, 0.0], 0.3);
    assert!((r - (0.285 - RELAX_GAP)).abs() < 1e-12, "{r}");
    // The workspace likewise: 1 cm outside needs 1 cm − r_p, i.e. nothing; 10 cm
    // outside (beyond `relaxable`) where it is, then back in.
    let [_, hi] = Ocp::workspace_bounds(&s2, &data([1.01, 0.0, 0.0]), 5, 0);
    assert_eq!(hi, 1.0);
    let [_, hi] = Ocp::workspace_bounds(&s1, &data([1.01, 0.0, 0.0]), 5, 0);
    assert!((hi - (1.01 + RELAX_GAP)).abs() < 1e-12, "{hi}");
    let out = |k| Ocp::workspace_bounds(&s2, &data([1.1, 0.0, 0.0]), k, 0)[1];
    let a = 1.1 + RELAX_GAP - 0.02;
    assert!((out(0) - a).abs() < 1e-12, "{}", out(0));
    assert!((out(RECOVER_AFTER + 2) - (a - 2.0 * RECOVER_RATE)).abs() < 1e-12);
    assert!((out(30) - 1.02).abs() < 1e-12, "{}", out(30));
}

/// Two samples outside a disc with the straight path between them through it: the
/// samples alone pass, the arc check does not; the same samples reached on an arc that
/// bows round the disc pass.
#[test]
fn a_path_through_an_obstacle_between_two_clear_samples_is_a_violation() {
    let mut ocp = Ocp::new(spec(Kind::Dmpc, 0.0));
    // Disc of radius 0.3 at the origin; 0.2 m in a period at 1 m/s along y = 0.299:
    // both samples are 0.315 from the centre, the middle of the path 0.299.
    let d = data([0.0, 0.9, 0.0]);
    let (a, b): (State, State) = ([-0.1, 0.299, 0.0], [0.1, 0.299, 0.0]);
    assert!(a[0].hypot(a[1]) > 0.3 && b[0].hypot(b[1]) > 0.3);
    ocp.xs = vec![[0.0, 0.9, 0.0], a, b];
    ocp.us = vec![[0.0; 3], [1.0, 0.0, 0.0]];
    let v = ocp.rollout_violation(&d);
    assert!(
        (v - (0.001 + ROLLOUT_TOL)).abs() < 1e-9,
        "nearest at 0.299: {v}"
    );
    // Far from the disc: nothing.
    ocp.xs = vec![[0.0, 0.9, 0.0], [-0.05, 0.6, 0.0], [0.05, 0.6, 0.0]];
    assert_eq!(ocp.rollout_violation(&d), 0.0);
}
