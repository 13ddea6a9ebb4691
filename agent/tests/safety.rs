//! The safety family: closed-loop runs of the whole fleet through `sim::run`, judged on
//! the true states and applied inputs by `metrics::evaluate`. Separation and clearance
//! are asserted at the tick samples (`Metrics::violations_at_samples`), which is what
//! the controller's constraints guarantee; the continuous-time figures (the arcs between
//! samples) are printed beside them and judged by `fleet sim`.

use tubefleet_agent::metrics::{evaluate, Metrics};
use tubefleet_agent::scenario::Scenario;
use tubefleet_agent::sim::{run, SimOptions, SimResult};

fn scenario(name: &str) -> Scenario {
    let path = format!(
        "{}/../deploy/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    Scenario::from_file(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn simulate(s: &Scenario) -> (SimResult, Metrics) {
    simulate_with(s, SimOptions::default())
}

fn simulate_with(s: &Scenario, opts: SimOptions) -> (SimResult, Metrics) {
    let r = run(s, opts).unwrap_or_else(|e| panic!("{}: {e}", s.name));
    let m = evaluate(s, &r.records, &r.final_states);
    (r, m)
}

fn describe(s: &Scenario, m: &Metrics) -> String {
    let times: Vec<String> = m
        .robots
        .iter()
        .map(|r| format!("{}:{:?}({:.3})", r.id, r.travel_time, r.final_distance))
        .collect();
    format!(
        "{} seed {}: times {} mean {:?} min dist {:.4} (samples {:.4}) clearance {:.4} (samples {:.4}) fallbacks {} violations at the samples {:?}",
        s.name,
        s.seed,
        times.join(" "),
        m.mean_travel_time,
        m.min_pairwise_distance,
        m.min_pairwise_distance_samples,
        m.min_obstacle_clearance,
        m.min_obstacle_clearance_samples,
        m.fallback_ticks,
        m.violations_at_samples(s)
    )
}

fn debug_scenario() -> Scenario {
    let name = std::env::var("SCN").unwrap_or("paper-sim".into());
    let mut s = match name.as_str() {
        "antipodal-4" => antipodal(4, 0.9, 15.0),
        "antipodal-8" => antipodal(8, 1.0, 20.0),
        n => scenario(n),
    };
    if let Some(seed) = std::env::var("SEED").ok().and_then(|v| v.parse().ok()) {
        s.seed = seed;
    }
    if let Ok(name) = std::env::var("SOLVER") {
        s.solver = tubefleet_mpc::Backend::ALL
            .into_iter()
            .find(|b| b.name() == name)
            .unwrap_or_else(|| panic!("SOLVER={name}: not a QP solver"));
    }
    s
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Prints the figures of the paper scenario, the DMPC baseline and solve times.
/// `cargo test -p tubefleet-agent --test safety -- --ignored --nocapture report`
#[test]
#[ignore]
fn report() {
    for name in ["paper-sim", "paper-sim-dmpc"] {
        let s = scenario(name);
        let (r, m) = simulate(&s);
        println!("{}", describe(&s, &m));
        for (label, get) in [
            (
                "stage1",
                (|t: &tubefleet_agent::sim::TickRecord| t.stage1_ms) as fn(&_) -> f64,
            ),
            ("stage2", |t| t.stage2_ms),
            ("both", |t| t.stage1_ms + t.stage2_ms),
        ] {
            let mut v: Vec<f64> = r.records.iter().map(get).collect();
            let med = percentile(&mut v, 0.5);
            let p99 = percentile(&mut v, 0.99);
            let max = percentile(&mut v, 1.0);
            println!("  {label}: median {med:.3} ms p99 {p99:.3} ms max {max:.3} ms");
        }
    }
}

#[test]
#[ignore]
fn debug_trace() {
    let s = debug_scenario();
    let (r, _) = simulate(&s);
    let nr = s.robots.len();
    for tick in r.records.chunks(nr) {
        let mut md = f64::INFINITY;
        let mut pair = (0, 0);
        for a in 0..nr {
            for b in a + 1..nr {
                let d = (tick[a].x[0] - tick[b].x[0]).hypot(tick[a].x[1] - tick[b].x[1]);
                if d < md {
                    md = d;
                    pair = (tick[a].robot, tick[b].robot);
                }
            }
        }
        let st: Vec<String> = tick
            .iter()
            .map(|t| {
                format!(
                    "{}:{:?}/c{} u[{:.2},{:.2}]",
                    t.robot, t.status, t.coupled, t.u[0], t.u[1]
                )
            })
            .collect();
        println!("k {:2} md {:.3} {:?} {}", tick[0].k, md, pair, st.join(" "));
    }
}

#[test]
fn paper_sim_is_safe_on_the_true_states() {
    let s = scenario("paper-sim");
    let (_, m) = simulate(&s);
    assert!(
        m.violations_at_samples(&s).is_empty(),
        "{}",
        describe(&s, &m)
    );
}

#[test]
fn paper_sim_every_robot_arrives_within_the_paper_mean_time() {
    let s = scenario("paper-sim");
    let (_, m) = simulate(&s);
    assert!(m.all_reached(), "{}", describe(&s, &m));
    assert!(
        m.mean_travel_time.is_some_and(|t| t <= 6.20 + 1e-9),
        "{}",
        describe(&s, &m)
    );
}

#[test]
fn same_seed_gives_the_same_states_and_inputs() {
    let mut s = scenario("paper-sim");
    s.duration = 2.0;
    let (a, _) = simulate(&s);
    let (b, _) = simulate(&s);
    assert_eq!(a.records.len(), b.records.len());
    for (x, y) in a.records.iter().zip(&b.records) {
        assert_eq!((x.x, x.u, x.status), (y.x, y.u, y.status));
    }
    assert_eq!(a.final_states, b.final_states);
}

/// Debug harness: the sim loop with the controllers' reports printed for one robot.
#[test]
#[ignore]
fn debug_reports() {
    use tubefleet_agent::disturbance::Disturbance;
    use tubefleet_mpc::*;
    let s = debug_scenario();
    let want: u32 = std::env::var("ROBOT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let cfg = s
        .controller_config()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut ctls: Vec<Controller> = s
        .robots
        .iter()
        .map(|r| Controller::new(&cfg, r.id, r.goal).unwrap_or_else(|e| panic!("{e}")))
        .collect();
    let mut dist: Vec<Disturbance> = s
        .robots
        .iter()
        .map(|r| Disturbance::new(s.seed, r.id, s.disturbance))
        .collect();
    let mut x: Vec<_> = s.robots.iter().map(|r| r.start).collect();
    let mut published: Vec<Plan> = s
        .robots
        .iter()
        .map(|r| Plan::stationary(0, r.start, s.horizon))
        .collect();
    for k in 0..s.ticks() as u64 {
        let mut next = Vec::new();
        let mut us = Vec::new();
        for (i, ctl) in ctls.iter_mut().enumerate() {
            let nbs: Vec<Neighbour<'_>> = published
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(j, p)| Neighbour {
                    id: s.robots[j].id,
                    plan: p,
                    role: NeighbourRole::Cooperative,
                })
                .collect();
            let out = ctl.step(k, &x[i], &nbs);
            if s.robots[i].id == want {
                let g = s.robots[i].goal;
                let last = out.plan.states[s.horizon];
                println!(
                    "k {k:2} x [{:.3} {:.3} {:.3}] d {:.3} u [{:.2} {:.2}] {:?} s1 {:?} s2 {:?} end {:.3} coupled {:?}",
                    x[i][0], x[i][1], x[i][2], (x[i][0] - g[0]).hypot(x[i][1] - g[1]), out.u[0], out.u[1], out.status,
                    out.stage1, out.stage2, (last[0] - g[0]).hypot(last[1] - g[1]), out.coupled
                );
            }
            us.push(out.u);
            next.push(out.plan);
        }
        for i in 0..x.len() {
            let d = dist[i].sample();
            let n = tubefleet_mpc::model::step(&x[i], &us[i], s.dt, s.integrator);
            x[i] = [
                n[0] + d[0],
                n[1] + d[1],
                tubefleet_mpc::model::wrap_angle(n[2] + d[2]),
            ];
        }
        published = next;
    }
}

/// Runs `f` over `items` on all available cores (the seed family is the slowest test).
fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
    let slots = std::sync::Mutex::new(&mut out);
    std::thread::scope(|sc| {
        for _ in 0..threads.min(items.len()) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= items.len() {
                    break;
                }
                let r = f(&items[i]);
                if let Ok(mut g) = slots.lock() {
                    g[i] = Some(r);
                }
            });
        }
    });
    out.into_iter()
        .map(|r| r.unwrap_or_else(|| panic!("a worker panicked")))
        .collect()
}

/// Seeds 1–20 of paper-sim for `duration` seconds (None: the scenario file's 10 s),
/// one line per seed.
fn seed_family(duration: Option<f64>) -> Vec<(bool, String)> {
    seed_range(1, duration, 0.0)
}

/// Seeds `first..first + 20` of paper-sim, as [`seed_family`], with `loss` of the plans
/// lost on the way (see `SimOptions::plan_loss`).
fn seed_range(first: u64, duration: Option<f64>, loss: f64) -> Vec<(bool, String)> {
    let mut s = scenario("paper-sim");
    if let Some(d) = duration {
        s.duration = d;
    }
    let seeds: Vec<u64> = (first..first + 20).collect();
    let opts = SimOptions {
        plan_loss: loss,
        ..SimOptions::default()
    };
    run_seeds(&s, &seeds, opts)
}

/// `s` with each of `seeds`, in parallel: whether the run was safe and every robot
/// arrived, and its line.
fn run_seeds(s: &Scenario, seeds: &[u64], opts: SimOptions) -> Vec<(bool, String)> {
    parallel_map(seeds, |&seed| {
        let mut s = s.clone();
        s.seed = seed;
        let (_, m) = simulate_with(&s, opts);
        (
            m.violations_at_samples(&s).is_empty() && m.all_reached(),
            describe(&s, &m),
        )
    })
}

/// Prints the seed table (`DURATION` [s] and `FIRST_SEED` override the 10 s and seed 1,
/// `PLAN_LOSS` sets a probability of losing each plan).
/// `cargo test -p tubefleet-agent --test safety -- --ignored --nocapture --exact seed_table`
#[test]
#[ignore]
fn seed_table() {
    let duration = std::env::var("DURATION").ok().and_then(|v| v.parse().ok());
    let first = std::env::var("FIRST_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let loss = std::env::var("PLAN_LOSS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let rows = seed_range(first, duration, loss);
    let ok = rows.iter().filter(|r| r.0).count();
    for (_, line) in &rows {
        println!("{line}");
    }
    println!("{ok}/20 seeds: safe and every robot arrived");
}

fn assert_seed_family(duration: Option<f64>) {
    assert_all_pass(seed_family(duration));
}

fn assert_all_pass(rows: Vec<(bool, String)>) {
    let failures: Vec<String> = rows.into_iter().filter(|r| !r.0).map(|r| r.1).collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Seeds 1–20 with a fifth of the plans lost on the way (each plan to each neighbour,
/// independently; `SimOptions::plan_loss`), the agents' neighbour rules in lock step:
/// every run is safe and every robot arrives within 30 s. Treating a late neighbour
/// as an obstacle around its older plan (the rule before) brought pairs to 0.09 and
/// 0.23 m here (seeds 20 and 11).
#[test]
fn paper_sim_seeds_1_to_20_are_safe_and_arrive_when_a_fifth_of_the_plans_are_lost() {
    assert_all_pass(seed_range(1, Some(30.0), 0.2));
}

/// Seeds 1–20 within the scenario's own 10 s: every run is safe and every robot arrives.
/// (Close to the edge: with small numerical changes to the controller a few seeds have
/// arrived at 10.2–12.6 s instead; the 15 s variant below checks the margin.)
#[test]
fn paper_sim_seeds_1_to_20_are_safe_and_arrive() {
    assert_seed_family(None);
}

/// Seeds 1–20 simulated for 15 s (safe, everyone arrives and stays). Run with `--ignored`.
#[test]
#[ignore]
fn paper_sim_seeds_1_to_20_are_safe_and_arrive_within_15_s() {
    assert_seed_family(Some(15.0));
}

/// `n` robots evenly on a circle of radius `radius` around the workspace centre, each
/// going to the antipodal point, facing its direction of travel; no obstacles.
fn antipodal(n: usize, radius: f64, duration: f64) -> Scenario {
    let mut s = scenario("paper-sim");
    s.name = format!("antipodal-{n}");
    s.obstacles.clear();
    s.duration = duration;
    let c = [1.0, 1.0];
    s.robots = (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            let (sa, ca) = a.sin_cos();
            let heading = tubefleet_mpc::model::wrap_angle(a + std::f64::consts::PI);
            tubefleet_agent::scenario::RobotSpec {
                id: i as u32 + 1,
                start: [c[0] + radius * ca, c[1] + radius * sa, heading],
                goal: [c[0] - radius * ca, c[1] - radius * sa, heading],
            }
        })
        .collect();
    s.validate().unwrap_or_else(|e| panic!("{e}"));
    s
}

/// Four robots on a circle of radius 0.9 m swap to the antipodal points (15 s).
#[test]
fn antipodal_swap_of_4_robots_is_safe_and_arrives() {
    let s = antipodal(4, 0.9, 15.0);
    let (_, m) = simulate(&s);
    assert!(
        m.violations_at_samples(&s).is_empty() && m.all_reached(),
        "{}",
        describe(&s, &m)
    );
}

/// Eight robots on a circle of radius 1.0 m swap to the antipodal points (20 s).
#[test]
fn antipodal_swap_of_8_robots_is_safe_and_arrives() {
    let s = antipodal(8, 1.0, 20.0);
    let (_, m) = simulate(&s);
    assert!(
        m.violations_at_samples(&s).is_empty() && m.all_reached(),
        "{}",
        describe(&s, &m)
    );
}

/// The DMPC baseline is only required to run and stay safe; its figures are reported.
#[test]
fn dmpc_baseline_runs_and_is_safe() {
    let s = scenario("paper-sim-dmpc");
    let (_, m) = simulate(&s);
    println!("{}", describe(&s, &m));
    assert!(
        m.violations_at_samples(&s).is_empty(),
        "{}",
        describe(&s, &m)
    );
}

#[test]
#[ignore]
fn tuning_summary() {
    for (name, seed) in [
        ("paper-sim", 1),
        ("paper-sim", 2),
        ("paper-sim", 3),
        ("antipodal-4", 1),
        ("antipodal-8", 1),
    ] {
        std::env::set_var("SCN", name);
        std::env::set_var("SEED", seed.to_string());
        let s = debug_scenario();
        let (_, m) = simulate(&s);
        println!("{}", describe(&s, &m));
    }
}

#[test]
#[ignore]
fn timing_quick() {
    let s = debug_scenario();
    let (r, m) = simulate(&s);
    let mut a: Vec<f64> = r.records.iter().map(|t| t.stage1_ms).collect();
    let mut b: Vec<f64> = r.records.iter().map(|t| t.stage2_ms).collect();
    let mut c: Vec<f64> = r
        .records
        .iter()
        .map(|t| t.stage1_ms + t.stage2_ms)
        .collect();
    println!(
        "s1 {:.3} s2 {:.3} both {:.3} p99 {:.3} | mean {:?} fb {}",
        percentile(&mut a, 0.5),
        percentile(&mut b, 0.5),
        percentile(&mut c, 0.5),
        percentile(&mut c, 0.99),
        m.mean_travel_time,
        m.fallback_ticks
    );
}

#[test]
fn non_finite_state_or_neighbour_plan_falls_back_without_panic() {
    use tubefleet_mpc::*;
    let s = scenario("paper-sim");
    let cfg = s
        .controller_config()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut c =
        Controller::new(&cfg, s.robots[0].id, s.robots[0].goal).unwrap_or_else(|e| panic!("{e}"));
    let bad = Plan::stationary(0, [f64::NAN, 0.5, 0.0], s.horizon);
    let nbs = [Neighbour {
        id: 2,
        plan: &bad,
        role: NeighbourRole::Cooperative,
    }];
    let out = c.step(0, &s.robots[0].start, &nbs);
    assert!(out.u.iter().all(|v| v.is_finite()));
    assert!(
        !out.coupled.contains(&2),
        "a neighbour with NaN data must not be coupled"
    );
    let out = c.step(1, &[f64::NAN, 0.2, 0.0], &[]);
    assert_eq!(
        out.status,
        TickStatus::Fallback(FallbackReason::InvalidState)
    );
    let [v, w, _] = out.u;
    assert!(
        v >= s.v_bounds[0]
            && v <= s.v_bounds[1]
            && w >= s.omega_bounds[0]
            && w <= s.omega_bounds[1]
    );
    assert!(out
        .plan
        .states
        .iter()
        .all(|x| x.iter().all(|v| v.is_finite())));
}

/// A late neighbour (its previous plan did not arrive) constrains a robot only against
/// itself and only as near as its missing plan can be: far away the robot solves and
/// drives on; where the neighbour may be on the robot's previous plan, the new plan keeps
/// to the previous one there; a neighbour of which no plan has arrived at all (it may be
/// anywhere) makes the robot hold its course, and it solves afresh once that neighbour is
/// punctual again.
#[test]
fn a_late_neighbour_constrains_the_robot_only_where_it_may_be() {
    use tubefleet_mpc::*;
    let s = scenario("paper-sim");
    let cfg = s
        .controller_config()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let me = &s.robots[0];
    let apart = |r: &&tubefleet_agent::scenario::RobotSpec| {
        (r.start[0] - me.start[0]).hypot(r.start[1] - me.start[1])
    };
    let other = s.robots[1..]
        .iter()
        .max_by(|a, b| apart(a).total_cmp(&apart(b)))
        .unwrap_or_else(|| panic!("paper-sim has 4 robots"));
    let theirs = Plan::stationary(0, other.start, s.horizon);
    fn punctual(id: u32, plan: &Plan) -> [Neighbour<'_>; 1] {
        [Neighbour {
            id,
            plan,
            role: NeighbourRole::Cooperative,
        }]
    }
    fn late(id: u32, plan: &Plan, extra_margin: f64) -> [Neighbour<'_>; 1] {
        [Neighbour {
            id,
            plan,
            role: NeighbourRole::Late { extra_margin },
        }]
    }
    // A controller after its first solved tick (the first ticks may fall back, a cold
    // start), the same each time: the controller is deterministic.
    let warmed = || {
        let mut c = Controller::new(&cfg, me.id, me.goal).unwrap_or_else(|e| panic!("{e}"));
        let mut x = me.start;
        let mut first = c.step(1, &x, &punctual(other.id, &theirs));
        let mut k = 1;
        while first.status != TickStatus::Solved && k < 6 {
            k += 1;
            x = first.plan.states[1];
            first = c.step(k, &x, &punctual(other.id, &theirs));
        }
        assert_eq!(first.status, TickStatus::Solved);
        let x = first.plan.states[1];
        (c, first, k + 1, x)
    };
    let (mut c, first, k, x) = warmed();
    let d0 = (me.start[0] - other.start[0]).hypot(me.start[1] - other.start[1]);
    assert!(d0 > 1.9, "the pair starts {d0} m apart");

    // Far away and late: the tick solves, reports it, and drives on.
    let (mut far, _, _, _) = warmed();
    let out = far.step(k, &x, &late(other.id, &theirs, 0.1));
    assert_eq!(out.status, TickStatus::Solved);
    assert_eq!(out.late, vec![other.id]);
    assert!(out.coupled.contains(&other.id));
    assert!(
        out.u[0] > 0.0,
        "a far late neighbour does not stop the robot"
    );

    // Late, and where it may be lies on this robot's previous plan from step 4 on: from
    // there the new plan keeps to the previous plan (within the rows' buffers).
    let near_point = first.plan.state_at(k + 4);
    let near = Plan::stationary(0, [near_point[0] + 0.3, near_point[1], 0.0], s.horizon);
    let (mut pinned, _, _, _) = warmed();
    let out = pinned.step(k, &x, &late(other.id, &near, 0.1));
    assert_eq!(out.late, vec![other.id]);
    assert_eq!(out.status, TickStatus::Solved);
    for kk in k + 4..=k + s.horizon as u64 {
        let (a, b) = (out.plan.state_at(kk), first.plan.state_at(kk));
        let off = (a[0] - b[0]).hypot(a[1] - b[1]);
        assert!(off < 0.01, "step {kk}: {off} m off the previous plan");
    }

    // No plan of it has arrived (a placeholder, infinite margin): hold the course.
    let held = c.step(k, &x, &late(other.id, &theirs, f64::INFINITY));
    assert_eq!(
        held.status,
        TickStatus::Fallback(FallbackReason::NeighbourLate)
    );
    assert!(held.coupled.contains(&other.id));
    assert_eq!(held.plan.k, k);
    for kk in k..k + s.horizon as u64 {
        let (a, b) = (held.plan.state_at(kk), first.plan.state_at(kk));
        assert!(
            (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12,
            "step {kk}: {a:?} is not the previous plan's {b:?}"
        );
    }
    assert!(held.u[0] > 0.0, "holding the course is not braking");
    let theirs2 = Plan::stationary(k, other.start, s.horizon);
    let again = c.step(k + 1, &held.plan.states[1], &punctual(other.id, &theirs2));
    assert_eq!(again.status, TickStatus::Solved);
}

/// A robot whose commands stop reaching the wheels (a gateway or motor link that
/// stalled) falls behind its nominal. The first tick that finds it outside the tube
/// stops it where it is and publishes that, instead of chasing the nominal with the
/// control law saturated; once the wheels follow again it plans afresh from there,
/// keeps to its new plans and arrives.
#[test]
fn a_robot_whose_wheels_stopped_following_stops_and_replans_from_where_it_is() {
    use tubefleet_mpc::model::{step, wrap_angle};
    use tubefleet_mpc::*;
    let s = scenario("paper-sim");
    let cfg = tubefleet_agent::realtime::agent_config(&s, 0.015).unwrap();
    let me = &s.robots[0];
    let mut c = Controller::new(&cfg, me.id, me.goal).unwrap_or_else(|e| panic!("{e}"));
    let off =
        |x: &[f64; 3], z: &[f64; 3]| ((x[0] - z[0]).hypot(x[1] - z[1]), wrap_angle(x[2] - z[2]));
    let mut x = me.start;
    let mut k = 0;
    // Drive for a second: the wheels follow, nothing is lost.
    for _ in 0..5 {
        k += 1;
        let out = c.step(k, &x, &[]);
        assert_ne!(
            out.status,
            TickStatus::Fallback(FallbackReason::TrackingLost),
            "tick {k}"
        );
        x = step(&x, &out.u, s.dt, s.integrator);
    }
    let moving = c.step(k + 1, &x, &[]);
    k += 1;
    assert!(
        moving.u[0] > 0.2,
        "should be driving by now: {:?}",
        moving.u
    );
    // The wheels stop following: the robot stands while the controller ticks on.
    let mut stopped_at = None;
    for _ in 0..3 {
        k += 1;
        let out = c.step(k, &x, &[]);
        if out.status == TickStatus::Fallback(FallbackReason::TrackingLost) {
            assert_eq!(out.u, [0.0; 3], "tick {k}: a lost robot stops");
            for st in &out.plan.states {
                assert_eq!(st, &x, "tick {k}: the plan stands where the robot is");
            }
            stopped_at = Some(k);
            break;
        }
    }
    stopped_at.expect("no tick noticed that the robot stood still");
    // The wheels follow again: the next plans start at the robot and it keeps to them.
    let mut worst: (f64, f64) = (0.0, 0.0);
    let mut arrived = None;
    for _ in 0..80 {
        k += 1;
        let out = c.step(k, &x, &[]);
        assert_ne!(
            out.status,
            TickStatus::Fallback(FallbackReason::TrackingLost),
            "tick {k}: lost again after the wheels followed"
        );
        let (p, h) = off(&x, &out.plan.states[0]);
        worst = (worst.0.max(p), worst.1.max(h.abs()));
        x = step(&x, &out.u, s.dt, s.integrator);
        if (x[0] - me.goal[0]).hypot(x[1] - me.goal[1]) <= s.goal_tolerance {
            arrived = Some(k);
            break;
        }
    }
    assert!(arrived.is_some(), "never arrived; at {x:?}");
    assert!(
        worst.0 < 0.03 && worst.1 < 0.5,
        "tracking after the stall: {worst:?}"
    );
}

/// A robot waiting just south of paper-sim's central obstacle, its goal beyond it, with
/// robot 3 standing at its goal 0.9 m away: the cooperative plane between them (rotated
/// for the right-hand rule) closes the way round the obstacle's east side, the way the
/// go-to-goal seed takes. It takes the west side at once instead of needing a slack
/// tick after tick (in a `fleet run` such a robot stood for 6 s).
#[test]
fn a_robot_whose_way_round_an_obstacle_is_closed_goes_round_the_other_side() {
    use tubefleet_mpc::model::step;
    use tubefleet_mpc::*;
    let s = scenario("paper-sim");
    let cfg = tubefleet_agent::realtime::agent_config(&s, 0.015).unwrap();
    let mut me = s.robots[0].clone();
    me.start = [0.848, 0.720, 0.94];
    let three = s.robots.iter().find(|r| r.id == 3).expect("robot 3");
    let mut c = Controller::new(&cfg, me.id, me.goal).unwrap_or_else(|e| panic!("{e}"));
    let mut x = me.start;
    let mut left_at = None;
    let mut arrived = None;
    for k in 1..45u64 {
        let theirs = Plan::stationary(k - 1, three.goal, s.horizon);
        let nb = [Neighbour {
            id: 3,
            plan: &theirs,
            role: NeighbourRole::Cooperative,
        }];
        let out = c.step(k, &x, &nb);
        x = step(&x, &out.u, s.dt, s.integrator);
        let pair = (x[0] - three.goal[0]).hypot(x[1] - three.goal[1]);
        assert!(pair >= s.g_min, "tick {k}: {pair:.3} m from robot 3");
        for o in &s.obstacles {
            let cl = (x[0] - o.center[0]).hypot(x[1] - o.center[1]) - o.radius;
            assert!(cl >= s.d_safe, "tick {k}: {cl:.3} m from an obstacle");
        }
        if left_at.is_none() && (x[0] - me.start[0]).hypot(x[1] - me.start[1]) > 0.05 {
            left_at = Some(k);
        }
        if (x[0] - me.goal[0]).hypot(x[1] - me.goal[1]) <= s.goal_tolerance {
            arrived = Some(k);
            break;
        }
    }
    assert!(
        left_at.is_some_and(|k| k <= 4),
        "left its spot at tick {left_at:?}"
    );
    assert!(arrived.is_some(), "never arrived; at {x:?}");
}

/// Robots 1 and 4 of paper-sim face to face in the gap between obstacles 0 and 1, each
/// pressed against its obstacle, 0.33 m apart (the state a 20 % loss netns run and lock
/// step over 36 % plan loss, seed 85, ended in); robots 2 and 3 stand at their goals.
/// With the agents' margin neither has a plan that keeps every row, tick after tick:
/// without a deadlock rule both stood for the whole 40 s of every seed tried. Now
/// robot 4 yields to robot 1 (`tubefleet_mpc::liveness`, "Yielding") and both arrive,
/// safely, within 20 s (seeds 1–5).
#[test]
fn two_robots_wedged_between_two_obstacles_back_off_and_arrive() {
    let (s, opts) = wedge_state();
    assert_all_pass(run_seeds(&s, &[1, 2, 3, 4, 5], opts));
}

/// The wedge state of the test above and the options it runs with.
fn wedge_state() -> (Scenario, SimOptions) {
    let mut s = scenario("paper-sim");
    s.name = "wedge".into();
    s.duration = 20.0;
    for r in &mut s.robots {
        match r.id {
            1 => r.start = [0.747, 0.999, 2.53],
            4 => r.start = [0.602, 1.297, -2.39],
            _ => r.start = r.goal,
        }
    }
    s.validate().unwrap_or_else(|e| panic!("{e}"));
    let opts = SimOptions {
        agent_margin: Some(tubefleet_agent::realtime::DEFAULT_REALTIME_MARGIN),
        ..SimOptions::default()
    };
    (s, opts)
}

/// The stall state of the test below and the options it runs with.
fn stall_state() -> (Scenario, SimOptions) {
    let mut s = scenario("paper-sim");
    s.name = "stall".into();
    s.duration = 40.0;
    for r in &mut s.robots {
        r.start = if r.id == 3 {
            [0.125, 0.816, -0.67]
        } else {
            r.goal
        };
    }
    s.validate().unwrap_or_else(|e| panic!("{e}"));
    let opts = SimOptions {
        plan_loss: 0.36,
        agent_margin: Some(tubefleet_agent::realtime::DEFAULT_REALTIME_MARGIN),
        ..SimOptions::default()
    };
    (s, opts)
}

/// The wedge and stall states on `SEEDS` seeds (default 16) each: how many arrive.
/// `SEEDS=16 cargo test -p tubefleet-agent --test safety -- --ignored --nocapture --exact deadlock_state_table`
#[test]
#[ignore]
fn deadlock_state_table() {
    let n: u64 = std::env::var("SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(16);
    let seeds: Vec<u64> = (1..=n).collect();
    for (name, (s, opts)) in [("wedge", wedge_state()), ("stall", stall_state())] {
        let rows = run_seeds(&s, &seeds, opts);
        for (_, line) in &rows {
            println!("{name}: {line}");
        }
        let ok = rows.iter().filter(|r| r.0).count();
        println!("{name}: {ok}/{n} seeds safe with every robot arrived");
    }
}

/// Robot 3 of paper-sim west of robot 4, which stands on its goal right in robot 3's
/// way; robots 1 and 2 on their goals; 36 % of the plans lost (the state a 20 % loss
/// netns run ended in). Robot 3's plans solved but stood, tick after tick: without a
/// deadlock rule seeds 1 and 4 never arrived in 40 s. Now parked robot 4 yields to
/// robot 3 and every seed arrives.
#[test]
fn a_robot_stalled_beside_a_robot_parked_on_its_goal_gets_round_it_over_a_lossy_link() {
    let (s, opts) = stall_state();
    assert_all_pass(run_seeds(&s, &[1, 2, 3, 4, 5], opts));
}

/// On-CPU time of this thread [ms] (Linux schedstat; NaN elsewhere): solve times that
/// do not count the time other processes hold the core on a shared machine.
fn thread_cpu_ms() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |ns| ns * 1e-6)
}

/// Per-robot per-tick solve time on the CPU (not wall clock), Stage 1, Stage 2 and both,
/// and the mean interior-point iterations, for `SCN`/`SEED`/`SOLVER` (default paper-sim,
/// seed 1, the scenario's solver).
/// `cargo test -p tubefleet-agent --test safety -- --ignored --nocapture --exact cpu_timing`
#[test]
#[ignore]
fn cpu_timing() {
    use tubefleet_agent::disturbance::Disturbance;
    use tubefleet_mpc::*;
    let s = debug_scenario();
    let cfg = s
        .controller_config()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut ctls: Vec<Controller> = s
        .robots
        .iter()
        .map(|r| Controller::new(&cfg, r.id, r.goal).unwrap_or_else(|e| panic!("{e}")))
        .collect();
    let mut dist: Vec<Disturbance> = s
        .robots
        .iter()
        .map(|r| Disturbance::new(s.seed, r.id, s.disturbance))
        .collect();
    let mut x: Vec<_> = s.robots.iter().map(|r| r.start).collect();
    let mut published: Vec<Plan> = s
        .robots
        .iter()
        .map(|r| Plan::stationary(0, r.start, s.horizon))
        .collect();
    let (mut t1, mut t2, mut tb) = (Vec::new(), Vec::new(), Vec::new());
    let (mut qi1, mut qi2, mut n) = (0u64, 0u64, 0u64);
    let (mut sq1, mut sq2) = (0u64, 0u64);
    for k in 0..s.ticks() as u64 {
        let mut next = Vec::new();
        let mut us = Vec::new();
        for (i, ctl) in ctls.iter_mut().enumerate() {
            let nbs: Vec<Neighbour<'_>> = published
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(j, p)| Neighbour {
                    id: s.robots[j].id,
                    plan: p,
                    role: NeighbourRole::Cooperative,
                })
                .collect();
            let a = thread_cpu_ms();
            ctl.stage1(k, &x[i], &nbs);
            let b = thread_cpu_ms();
            let out = ctl.stage2(k, &x[i], &nbs);
            let c = thread_cpu_ms();
            t1.push(b - a);
            t2.push(c - b);
            tb.push(c - a);
            qi1 += u64::from(out.stage1.qp_iterations);
            qi2 += u64::from(out.stage2.qp_iterations);
            sq1 += u64::from(out.stage1.sqp_iterations);
            sq2 += u64::from(out.stage2.sqp_iterations);
            n += 1;
            us.push(out.u);
            next.push(out.plan);
        }
        for i in 0..x.len() {
            let d = dist[i].sample();
            let nx = tubefleet_mpc::model::step(&x[i], &us[i], s.dt, s.integrator);
            x[i] = [
                nx[0] + d[0],
                nx[1] + d[1],
                tubefleet_mpc::model::wrap_angle(nx[2] + d[2]),
            ];
        }
        published = next;
    }
    for (label, v) in [("stage1", &mut t1), ("stage2", &mut t2), ("both", &mut tb)] {
        let (med, p99, max) = (percentile(v, 0.5), percentile(v, 0.99), percentile(v, 1.0));
        println!("{label}: median {med:.3} p99 {p99:.3} max {max:.3} ms (CPU)");
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    println!(
        "mean CPU per tick (exact on average; schedstat is tick-granular per sample): stage1 {:.3} stage2 {:.3} both {:.3} ms",
        mean(&t1),
        mean(&t2),
        mean(&tb)
    );
    println!(
        "mean IPM iterations per tick: stage1 {:.1} stage2 {:.1}",
        qi1 as f64 / n as f64,
        qi2 as f64 / n as f64
    );
    println!(
        "QPs per tick: stage1 {:.2} stage2 {:.2}; IPM iterations per QP: stage1 {:.1} stage2 {:.1}; CPU per IPM iteration: stage1 {:.4} stage2 {:.4} ms",
        sq1 as f64 / n as f64,
        sq2 as f64 / n as f64,
        qi1 as f64 / sq1.max(1) as f64,
        qi2 as f64 / sq2.max(1) as f64,
        t1.iter().sum::<f64>() / qi1.max(1) as f64,
        t2.iter().sum::<f64>() / qi2.max(1) as f64
    );
}
