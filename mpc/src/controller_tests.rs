//! Unit tests of [`super`]: the time budget of a tick ([`crate::deadline`]) on fake
//! clocks, so that no outcome depends on the machine's speed; the applied input's arc
//! (`Controller::clear_arc`).

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

use super::*;
use crate::config::Obstacle;
use crate::coupling::NeighbourRole;

/// A robot crossing a room with an obstacle on the straight way.
fn controller() -> Controller {
    controller_with(vec![Obstacle {
        center: [0.9, 0.9],
        radius: 0.1,
    }])
}

fn controller_with(obstacles: Vec<Obstacle>) -> Controller {
    let cfg = ControllerConfig::builder()
        .obstacles(obstacles)
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    Controller::new(&cfg, 1, [1.8, 1.8, std::f64::consts::FRAC_PI_4])
        .unwrap_or_else(|e| panic!("{e}"))
}

const START: State = [0.2, 0.2, std::f64::consts::FRAC_PI_4];

/// Drives `c` for `ticks` ticks from `x` without a deadline, the nominal model as plant.
fn drive(c: &mut Controller, x: &mut State, ticks: u64) -> u64 {
    for k in 0..ticks {
        let out = c.step(k, x, &[]);
        *x = c.cfg.model.step(x, &out.u, c.cfg.dt, c.cfg.integrator);
    }
    ticks
}

/// A clock that reads 0 for the first `calls` readings and then far past any budget:
/// the QPs that start after `calls` readings find the budget spent (each QP reads the
/// clock once, before it starts).
fn spent_after(calls: u32, budget: f64) -> Deadline {
    let n = Arc::new(AtomicU32::new(0));
    Deadline::new(budget, move || {
        if n.fetch_add(1, Ordering::Relaxed) < calls {
            0.0
        } else {
            1e3
        }
    })
}

fn bits(p: &Plan) -> Vec<u64> {
    p.states
        .iter()
        .flatten()
        .chain(p.inputs.iter().flatten())
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn a_spent_budget_falls_back_to_the_shifted_plan_with_its_reason() {
    let mut c = controller();
    let mut x = START;
    let k = drive(&mut c, &mut x, 5);
    let before = c
        .previous_plan()
        .cloned()
        .unwrap_or_else(|| panic!("no plan"));
    let spent = Deadline::new(0.1, || 0.25);
    let out = c.step_within(k, &x, &[], Some(&spent));
    assert_eq!(out.status, TickStatus::Fallback(FallbackReason::OverBudget));
    assert!(out.stage1.over_budget && out.stage2.over_budget && out.over_budget());
    assert_eq!((out.stage1.qp_iterations, out.stage2.qp_iterations), (0, 0));
    // The safe fallback: the shifted previous plan (no neighbour to brake for), its
    // first input under the control law, within U.
    let shifted = before.shifted(k);
    assert_eq!(bits(&out.plan), bits(&shifted));
    assert_eq!(out.u_nominal, shifted.inputs[0]);
    assert!(out.u.iter().all(|v| v.is_finite()));
    assert_eq!(c.input_set().saturate(out.u), out.u);
    // The next tick, with time to spare, solves again.
    let x = c.cfg.model.step(&x, &out.u, c.cfg.dt, c.cfg.integrator);
    let next = c.step(k + 1, &x, &[]);
    assert_eq!(next.status, TickStatus::Solved);
    assert!(!next.over_budget());
}

#[test]
fn a_spent_budget_at_the_first_tick_stands_still() {
    let mut c = controller();
    let out = c.step_within(0, &START, &[], Some(&Deadline::new(0.1, || f64::NAN)));
    assert_eq!(out.status, TickStatus::Fallback(FallbackReason::OverBudget));
    assert_eq!(out.u, [0.0; 3]);
    assert_eq!(
        bits(&out.plan),
        bits(&Plan::stationary(0, START, c.cfg.horizon))
    );
}

#[test]
fn a_budget_that_never_runs_out_gives_the_plans_of_no_budget_bit_for_bit() {
    let (mut free, mut timed) = (controller(), controller());
    // A clock that advances with every reading, so that each QP gets another finite
    // time limit (and the solver's settings are updated before every solve).
    let reads = Arc::new(AtomicU32::new(0));
    let r = Arc::clone(&reads);
    let budget = Deadline::new(1e6, move || f64::from(r.fetch_add(1, Ordering::Relaxed)));
    let (mut xa, mut xb) = (START, START);
    for k in 0..25 {
        let a = free.step(k, &xa, &[]);
        let b = timed.step_within(k, &xb, &[], Some(&budget));
        assert_eq!(bits(&a.plan), bits(&b.plan), "tick {k}");
        assert_eq!(
            (a.status, a.stage1, a.stage2),
            (b.status, b.stage1, b.stage2)
        );
        assert_eq!(a.u.map(f64::to_bits), b.u.map(f64::to_bits));
        xa = free
            .cfg
            .model
            .step(&xa, &a.u, free.cfg.dt, free.cfg.integrator);
        xb = xa;
    }
    assert!(reads.load(Ordering::Relaxed) > 25, "the clock was not read");
}

#[test]
fn a_stage2_cut_after_solved_qps_keeps_the_iterate_that_passes_the_checks() {
    // The first tick's Stage 2 runs at least 4 SQP iterations (cold): the budget lets
    // two QPs start and refuses the third. In an open room the second iterate is safe.
    let mut c = controller_with(vec![Obstacle {
        center: [0.4, 1.6],
        radius: 0.1,
    }]);
    c.stage1(0, &START, &[]);
    let out = c.stage2_within(0, &START, &[], Some(&spent_after(2, 0.1)));
    assert!(out.stage2.over_budget && !out.stage1.over_budget);
    assert_eq!(out.stage2.sqp_iterations, 3, "{:?}", out.stage2);
    assert_eq!(out.status, TickStatus::Solved, "{:?}", out.stage2);
    assert!(out.stage2.max_slack <= SLACK_TOL);
    assert!(out.stage2.rollout_violation <= crate::ocp::ROLLOUT_TOL);
    // With the obstacle on the way, a cut solve keeps its iterate exactly when it
    // passes the checks of a finished solve; otherwise the tick falls back for the
    // budget. (A budget of more QPs than the solve needs does not cut it.)
    let mut fell_back = 0;
    for calls in 0..8 {
        let mut c = controller();
        c.stage1(0, &START, &[]);
        let out = c.stage2_within(0, &START, &[], Some(&spent_after(calls, 0.1)));
        let r = out.stage2;
        if !r.over_budget {
            assert!(calls > 0);
            assert_ne!(out.status, TickStatus::Fallback(FallbackReason::OverBudget));
            continue;
        }
        let safe = r.sqp_iterations >= 2
            && r.max_slack <= SLACK_TOL
            && r.rollout_violation <= crate::ocp::ROLLOUT_TOL;
        let want = if safe {
            TickStatus::Solved
        } else {
            fell_back += 1;
            TickStatus::Fallback(FallbackReason::OverBudget)
        };
        assert_eq!(out.status, want, "{calls} QPs: {r:?}");
    }
    assert!(fell_back >= 1);
}

#[test]
fn a_stage1_cut_with_nothing_usable_still_solves_stage2() {
    let mut c = controller();
    let mut x = START;
    let k = drive(&mut c, &mut x, 3);
    // Warm ticks run one Stage-1 QP: refused, the shifted previous warm start is used.
    c.stage1_within(k, &x, &[], Some(&spent_after(0, 0.1)));
    let out = c.stage2(k, &x, &[]);
    assert!(out.stage1.over_budget && !out.stage2.over_budget);
    assert_eq!(
        out.status,
        TickStatus::Fallback(FallbackReason::Stage1Failed)
    );
    assert!(out.warm_start.is_some());
}

#[test]
fn stage1_gets_its_share_of_the_budget() {
    // 0.3 of a 0.5 s budget is past Stage 1's half but within the whole.
    let mut c = controller();
    let out = c.step_within(0, &START, &[], Some(&Deadline::new(0.5, || 0.3)));
    assert!(out.stage1.over_budget && !out.stage2.over_budget);
    assert_eq!(
        out.status,
        TickStatus::Fallback(FallbackReason::Stage1Failed)
    );
}

/// A robot beside a disc at the origin (radius 0.1 m, d_safe 0.05 m).
fn guard_controller() -> Controller {
    let cfg = ControllerConfig::builder()
        .obstacles(vec![Obstacle {
            center: [0.0, 0.0],
            radius: 0.1,
        }])
        .d_safe(0.05)
        .disturbance([1e-3, 1e-3, 5e-4])
        .workspace([[-1.0, -1.0], [1.0, 1.0]])
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    Controller::new(&cfg, 1, [0.9, 0.9, 0.0]).unwrap_or_else(|e| panic!("{e}"))
}

/// The applied input's arc keeps d_safe + ‖w̄_xy‖ (0.1514 m from the centre here): an
/// input whose straight path passes 0.15 m from the centre is slowed until its path
/// stops short of the nearest point; one that passes clear is left alone.
#[test]
fn an_applied_input_that_would_cut_into_an_obstacle_is_slowed() {
    let c = guard_controller();
    let x = [-0.05, 0.15, 0.0];
    let cut = c.clear_arc(&x, [0.5, 0.3, 0.0]);
    let reach = |u: &Input| crate::arc::closest(&x, u, 0.2, [0.0, 0.0]).distance;
    assert!(reach(&[0.5, 0.0, 0.0]) < 0.1514);
    assert!(cut[0] < 0.5 && cut[0] > 0.0, "{cut:?}");
    assert_eq!(cut[1], 0.3, "the turn rate is kept");
    assert!(
        reach(&cut) >= 0.1 + 0.05 + 1e-3 * 2f64.sqrt(),
        "{}",
        reach(&cut)
    );
    let clear = [-0.05, 0.2, 0.0];
    assert_eq!(c.clear_arc(&clear, [0.5, 0.3, 0.0]), [0.5, 0.3, 0.0]);
    // Already at the margin and heading in: only the turn is left.
    let stuck = [0.0, 0.1514, -std::f64::consts::FRAC_PI_2];
    assert_eq!(c.clear_arc(&stuck, [0.5, 1.0, 0.0])[0], 0.0);
}

/// Inside the margin already (30 mm from the surface, d_safe 50 mm): driving along the
/// tangent, away from the disc, is left alone; turning in towards it is not.
#[test]
fn a_robot_inside_the_margin_may_leave_but_not_come_nearer() {
    let c = guard_controller();
    let x = [0.0, -0.13, 0.0];
    assert_eq!(c.clear_arc(&x, [0.4, 0.0, 0.0]), [0.4, 0.0, 0.0]);
    let inward = c.clear_arc(&x, [0.4, 6.0, 0.0]);
    let reach = |u: &Input| crate::arc::closest(&x, u, 0.2, [0.0, 0.0]).distance;
    assert!(reach(&[0.4, 6.0, 0.0]) < 0.13);
    assert!(reach(&inward) >= 0.13 - 1e-12, "{inward:?}");
}

/// A robot that real time has put deep inside its margin beside an obstacle, facing it:
/// 20 mm inside the agent's d_safe + margin (the agent's configuration: clearances grown
/// by its real-time margin, relaxations beyond that margin only for a few steps). It
/// plans at once, turns away and leaves, never nearer than it was. With the relaxation
/// capped at the margin every solve of such a robot needed a slack, and it fell back
/// tick after tick where it stood.
#[test]
fn a_robot_pushed_deep_inside_its_margin_plans_its_way_out() {
    let margin = 0.015;
    let cfg = ControllerConfig::builder()
        .obstacles(vec![Obstacle {
            center: [0.9, 0.9],
            radius: 0.1,
        }])
        .d_safe(0.05 + margin)
        .g_min(0.25 + 2.0 * margin)
        .relaxable(Some(margin))
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut c = Controller::new(&cfg, 1, [1.8, 1.8, std::f64::consts::FRAC_PI_4])
        .unwrap_or_else(|e| panic!("{e}"));
    let clearance = |x: &State| (x[0] - 0.9).hypot(x[1] - 0.9) - 0.1;
    let s = std::f64::consts::FRAC_1_SQRT_2;
    // 45 mm from the disc, facing its centre.
    let mut x: State = [
        0.9 - 0.145 * s,
        0.9 - 0.145 * s,
        std::f64::consts::FRAC_PI_4,
    ];
    let start = clearance(&x);
    let mut fallbacks = Vec::new();
    let mut nearest = start;
    for k in 0..25 {
        let out = c.step(k, &x, &[]);
        if let TickStatus::Fallback(r) = out.status {
            fallbacks.push((k, r));
        }
        let (dt, model, integ) = (c.cfg.dt, c.cfg.model, c.cfg.integrator);
        for f in 1..=10 {
            let y = model.step(&x, &out.u, dt * f64::from(f) / 10.0, integ);
            nearest = nearest.min(clearance(&y));
        }
        x = model.step(&x, &out.u, dt, integ);
    }
    assert!(fallbacks.is_empty(), "fell back: {fallbacks:?}");
    assert!(
        nearest >= start - 1e-3,
        "came nearer: {nearest} from {start}"
    );
    assert!(
        clearance(&x) >= 0.05 + margin,
        "did not leave: {}",
        clearance(&x)
    );
}

fn cooperative(id: u32, plan: &Plan) -> Neighbour<'_> {
    Neighbour {
        id,
        plan,
        role: NeighbourRole::Cooperative,
    }
}

/// A plan made at tick 0 from `x0` with `inputs` (rolled out with the model).
fn rolled(c: &Controller, x0: State, inputs: Vec<Input>) -> Plan {
    let mut states = vec![x0];
    for u in &inputs {
        let x = *states.last().unwrap_or(&x0);
        states.push(c.cfg.model.step(&x, u, c.cfg.dt, c.cfg.integrator));
    }
    Plan {
        k: 0,
        states,
        inputs,
        parked: false,
    }
}

/// Two previous plans in conflict far out in the horizon: robot 2 drives to its goal,
/// 0.12 m from robot 1, which stands, from step 20 on (what a braked fallback
/// leaves). One tick later robot 2 solves, and its new plan keeps its half of the
/// deficit away from robot 1's plan at every step from 10 on (robot 1, standing with
/// the plan of a fallback, does the other half when it solves). With rows that only
/// keep such a pair from getting nearer (the rule before), robot 2's new plan kept the
/// old gaps (tick 17: 0.255 m where 0.270 m is wanted), and robots that then fell back
/// followed such plans into the conflict (two robots 0.07 m apart in a lossy netns run).
#[test]
fn a_conflict_between_two_plans_far_in_the_horizon_is_undone_before_it_is_reached() {
    let cfg = ControllerConfig::builder()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let a = Controller::new(&cfg, 1, [0.5, 1.0, 0.0]).unwrap_or_else(|e| panic!("{e}"));
    let mut b = Controller::new(&cfg, 2, [0.62, 1.0, std::f64::consts::PI])
        .unwrap_or_else(|e| panic!("{e}"));
    let n = cfg.horizon;
    let pa = rolled(&a, [0.5, 1.0, 0.0], vec![[0.0; 3]; n]);
    let step = (1.5 - 0.62) / 20.0;
    let pb = rolled(
        &b,
        [1.5, 1.0, std::f64::consts::PI],
        (0..n)
            .map(|i| {
                if i < 20 {
                    [step / cfg.dt, 0.0, 0.0]
                } else {
                    [0.0; 3]
                }
            })
            .collect(),
    );
    let gap = |p: &Plan, q: &Plan, t: u64| {
        let (u, v) = (p.state_at(t), q.state_at(t));
        (u[0] - v[0]).hypot(u[1] - v[1])
    };
    let need = b.g_prime + 2.0 * b.tube.r_p;
    assert!(gap(&pa, &pb, 25) < 0.13, "the set-up has its conflict");
    b.prev = Some(pb.clone());
    let out = b.step(1, &pb.state_at(1), &[cooperative(1, &pa)]);
    assert_eq!(out.status, TickStatus::Solved);
    for t in 11..=n as u64 {
        let (old, new) = (gap(&pa, &pb, t), gap(&pa, &out.plan, t));
        let want = old.min(need) + 0.5 * (need - old).max(0.0) - 2.0 * crate::ocp::LIN_BUFFER;
        assert!(
            new >= want,
            "tick {t}: {new:.3} m from robot 1's plan (was {old:.3} m), want {want:.3} m"
        );
    }
}

/// A robot whose corridor a silent robot (its agent gone, held where its gateway
/// stopped it: an obstacle-role neighbour) closes: the silent robot will never move,
/// so it stands for good and ranks first, and the robot that waits in front of it
/// yields (backs off), instead of standing there for good. It never comes nearer than
/// the separation the obstacle role asks for.
#[test]
fn a_robot_waiting_in_front_of_a_silent_robot_backs_off() {
    let cfg = ControllerConfig::builder()
        .workspace([[0.0, 0.3], [2.5, 0.7]])
        .obstacles(Vec::new())
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut c = Controller::new(&cfg, 2, [2.2, 0.5, 0.0]).unwrap_or_else(|e| panic!("{e}"));
    let dead = [1.2, 0.5, std::f64::consts::PI];
    let mut x = [0.3, 0.5, 0.0];
    let distance = |x: &State| (x[0] - dead[0]).hypot(x[1] - dead[1]);
    let mut nearest = distance(&x);
    let mut first_yield = None;
    let mut before = 0.0;
    let mut farthest_in_yield: f64 = 0.0;
    for k in 0..60 {
        let plan = Plan::stationary(k, dead, cfg.horizon());
        let nbs = [Neighbour {
            id: 7,
            plan: &plan,
            role: NeighbourRole::Obstacle { extra_margin: 0.0 },
        }];
        let out = c.step(k, &x, &nbs);
        if out.yielding.contains(&7) {
            if first_yield.is_none() {
                first_yield = Some(k);
                before = distance(&x);
            }
            farthest_in_yield = farthest_in_yield.max(distance(&x));
        }
        x = cfg.model().step(&x, &out.u, cfg.dt(), cfg.integrator());
        nearest = nearest.min(distance(&x));
    }
    let k = first_yield.unwrap_or_else(|| panic!("never yielded to the silent robot"));
    assert!(k < 30, "yielded only at tick {k}");
    assert!(
        farthest_in_yield > before + 0.1,
        "did not back off: {before:.3} m then at most {farthest_in_yield:.3} m"
    );
    assert!(nearest >= cfg.g_min(), "came to {nearest:.3} m");
}

/// A neighbour that stopped where its plan did not say (its tracking was lost: it
/// publishes a plan standing where it is) stands on this robot's previous plan. The
/// fallback must not follow that plan into it: it stops before its first step nearer
/// than the separation two plans keep (and nearer than the step before). With the
/// neighbour rows alone it drove on until κ_turn, to 0.1 m of the stopped robot.
#[test]
fn a_fallback_does_not_follow_its_old_plan_into_a_neighbour_that_stopped_on_it() {
    let cfg = ControllerConfig::builder()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut c = Controller::new(&cfg, 1, [2.0, 1.0, 0.0]).unwrap_or_else(|e| panic!("{e}"));
    let n = cfg.horizon;
    let own = rolled(&c, [0.5, 1.0, 0.0], vec![[0.5, 0.0, 0.0]; n]);
    let stopped = Plan::stationary(1, [1.0, 1.0, std::f64::consts::PI], n);
    c.prev = Some(own.clone());
    let x = own.state_at(1);
    let nbs = [cooperative(2, &stopped)];
    c.neighbour_rows(1, &x, &nbs);
    let plan = c.brake_before_conflict(own.shifted(1));
    let need = c.g_prime + 2.0 * c.tube.r_p;
    let now = (x[0] - 1.0).hypot(x[1] - 1.0);
    let nearest = plan
        .states
        .iter()
        .map(|s| (s[0] - 1.0).hypot(s[1] - 1.0))
        .fold(f64::INFINITY, f64::min);
    assert!(
        nearest >= need.min(now) - 1e-9,
        "drove to {nearest:.3} m of the stopped robot (now {now:.3} m, separation {need:.3} m)"
    );
    // It brakes no earlier than it has to: one more step would be too near.
    let stop = plan.states.last().copied().unwrap_or(x);
    assert!((stop[0] + 0.1 - 1.0).abs() < need, "stopped at {stop:?}");
}

/// Two robots swapping across the room past an obstacle, each QP of the run (Stage 1 and
/// Stage 2, SQP iterations included) solved by Clarabel and again by the IPM on the same
/// data: the same plans within the tolerances of the two stages' settings.
#[test]
fn both_qp_backends_give_the_same_plans_on_the_qps_of_a_swap() {
    use std::f64::consts::{FRAC_PI_4, PI};
    let cfg = ControllerConfig::builder()
        .obstacles(vec![Obstacle {
            center: [1.0, 1.1],
            radius: 0.1,
        }])
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let (ga, gb) = ([1.8, 1.8, FRAC_PI_4], [0.2, 0.2, FRAC_PI_4 - PI]);
    let mut a = Controller::new(&cfg, 1, ga).unwrap_or_else(|e| panic!("{e}"));
    let mut b = Controller::new(&cfg, 2, gb).unwrap_or_else(|e| panic!("{e}"));
    let (mut xa, mut xb) = (START, [1.8, 1.8, FRAC_PI_4 - PI]);
    let (mut pa, mut pb): (Option<Plan>, Option<Plan>) = (None, None);
    crate::qp::cross_check();
    for k in 0..30 {
        let na: Vec<_> = pb.iter().map(|p| cooperative(2, p)).collect();
        let nb: Vec<_> = pa.iter().map(|p| cooperative(1, p)).collect();
        let oa = a.step(k, &xa, &na);
        let ob = b.step(k, &xb, &nb);
        xa = cfg.model().step(&xa, &oa.u, cfg.dt(), cfg.integrator());
        xb = cfg.model().step(&xb, &ob.u, cfg.dt(), cfg.integrator());
        (pa, pb) = (Some(oa.plan), Some(ob.plan));
    }
    let log = crate::qp::cross_check_take();
    // States and inputs: 5 columns a step and x_N; the slacks after them.
    let traj = 5 * cfg.horizon() + 3;
    // Largest difference per column of a step (x, y, θ, v, ω), Stage 1 and Stage 2.
    let (mut worst, mut count) = ([[0.0_f64; 5]; 2], [0; 2]);
    for (sc, zc, si, zi) in &log {
        assert_eq!(sc, si, "the backends disagree on whether a QP solved");
        if *sc != crate::qp::QpStatus::Solved {
            continue;
        }
        // Stage 2's QP has the consistency slacks, one a step: more columns.
        let stage = usize::from(zc.len() > traj + 2);
        count[stage] += 1;
        for (j, (p, q)) in zc[..traj].iter().zip(&zi[..traj]).enumerate() {
            worst[stage][j % 5] = worst[stage][j % 5].max((p - q).abs());
        }
    }
    eprintln!(
        "Stage 1: {} QPs, largest differences (x, y, θ, v, ω) {:?}",
        count[0],
        worst[0].map(|d| (d * 1e5).round() / 1e5)
    );
    eprintln!(
        "Stage 2: {} QPs, {:?}",
        count[1],
        worst[1].map(|d| (d * 1e5).round() / 1e5)
    );
    let (n1, n2) = (count[0], count[1]);
    assert!(n1 >= 30 && n2 >= 30, "{n1} {n2}");
    // Stage 1 stops at 1e-5 (a warm start), Stage 2 at 1e-7: positions within 5 mm and
    // 0.5 mm, headings and inputs within 0.01 and 0.005 (rad, m/s, rad/s).
    for (stage, pos, rest) in [(0, 5e-3, 1e-2), (1, 5e-4, 5e-3)] {
        let w = worst[stage];
        assert!(w[0] < pos && w[1] < pos, "Stage {}: {w:?}", stage + 1);
        assert!(
            w[2..].iter().all(|d| *d < rest),
            "Stage {}: {w:?}",
            stage + 1
        );
    }
}

/// A unicycle standing on a fallback plan, pushed by the worst disturbance the scenario
/// allows (w̄ each period, straight away from its stand point, and its heading turned):
/// (19) alone cannot bring it back and it leaves the tube; station keeping holds it
/// within r_p.
#[test]
fn station_keeping_holds_a_standing_unicycle_within_its_tube_under_the_worst_disturbance() {
    let c = controller();
    let (cfg, r_p) = (&c.cfg, c.tube.r_p);
    let w = cfg.disturbance;
    let stand: State = [1.4, 0.5, 0.3];
    let worst_drift = |keep: bool| {
        let mut x = stand;
        let mut worst: f64 = 0.0;
        for k in 0..150 {
            let u = if keep {
                c.station_keep(&x, &stand, &[0.0; 3])
            } else {
                c.apply(&x, &stand, &[0.0; 3])
            };
            assert!(c.u_set.violation(&u) <= 0.0, "{u:?}");
            x = cfg.model.step(&x, &u, cfg.dt, cfg.integrator);
            // Away from the stand point (along +y at first), in both axes at once.
            let (dx, dy) = (x[0] - stand[0], x[1] - stand[1]);
            let sx = if dx.abs() > 1e-12 { dx.signum() } else { 1.0 };
            let sy = if dy.abs() > 1e-12 { dy.signum() } else { 1.0 };
            x[0] += sx * w[0];
            x[1] += sy * w[1];
            x[2] += if k % 2 == 0 { w[2] } else { -w[2] };
            worst = worst.max((x[0] - stand[0]).hypot(x[1] - stand[1]));
        }
        worst
    };
    let (held, free) = (worst_drift(true), worst_drift(false));
    assert!(c.station_radius() > 0.0 && c.station_radius() < r_p);
    assert!(held <= r_p, "station keeping: {held} > r_p {r_p}");
    assert!(free > 2.0 * r_p, "(19) alone: {free}");

    // A stand point only 3 mm outside d_safe (inside the tightened disc: a plan that
    // began from a relaxed start), the disturbance pushing straight at the obstacle:
    // the robot holds itself further out and keeps d_safe.
    let (centre, radius) = ([0.9, 0.9], 0.1);
    let gap = radius + cfg.d_safe + 0.003;
    let stand: State = [centre[0] + gap, centre[1], std::f64::consts::FRAC_PI_2];
    let mut x = stand;
    let mut nearest = f64::INFINITY;
    for _ in 0..150 {
        let u = c.station_keep(&x, &stand, &[0.0; 3]);
        x = cfg.model.step(&x, &u, cfg.dt, cfg.integrator);
        let (dx, dy) = (x[0] - centre[0], x[1] - centre[1]);
        x[0] -= dx.signum() * w[0];
        x[1] -= dy.signum() * w[1];
        nearest = nearest.min((x[0] - centre[0]).hypot(x[1] - centre[1]) - radius);
    }
    assert!(
        nearest >= cfg.d_safe,
        "clearance {nearest} < d_safe {}",
        cfg.d_safe
    );

    // The same 3 mm inside the workspace's lower side, facing along it, pushed out.
    let low = cfg.workspace[0][1];
    let stand: State = [1.0, low + 0.003, 0.0];
    let mut x = stand;
    let mut lowest = f64::INFINITY;
    for _ in 0..150 {
        let u = c.station_keep(&x, &stand, &[0.0; 3]);
        x = cfg.model.step(&x, &u, cfg.dt, cfg.integrator);
        x[1] -= w[1];
        lowest = lowest.min(x[1] - low);
    }
    assert!(lowest >= 0.0, "{lowest} m outside the workspace");
}
