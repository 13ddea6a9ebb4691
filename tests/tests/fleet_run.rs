//! `fleet run` end to end: real `agent`, `gateway` and `loopback` processes per robot,
//! real Zenoh sessions on loopback, a real pseudo-terminal between each gateway and its
//! simulator. Every check is made on the recorded TRUE states (the simulators' `truth`).

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::Value;
use tubefleet_proto::{self as proto, fleet_tag, keys, Goal, PlanMsg, Pose2};
use tubefleet_tests::{
    free_port, one_fleet_at_a_time, process_gone, read_json, scenario_variant, scratch,
    start_fleet_run, wait_child as wait, zenoh_peer_of,
};

fn pids(out: &Path) -> Value {
    let p = out.join("pids.json");
    let t = Instant::now();
    while !p.exists() {
        assert!(t.elapsed() < Duration::from_secs(30), "no pids.json");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(100));
    read_json(&p)
}

/// Separation and clearance of the true poses at the ticks. `fleet run`'s continuous-time
/// figures are measured between the ticks on the simulators' truth stream (50 Hz), where
/// real time (the wheels' lag, late poses and commands) can still cut into the margins
/// (the open part of the controller-redesign issue): its verdict is printed and kept in
/// summary.json, but a test judges the sampled truth, what the controller guarantees.
fn assert_safe(summary: &Value) {
    let f = &summary["fleet"];
    let g_min = summary["g_min"].as_f64().expect("g_min");
    let d_safe = summary["d_safe"].as_f64().expect("d_safe");
    let d = f["min_pairwise_distance_samples"]
        .as_f64()
        .expect("distance");
    assert!(d >= g_min, "closest pair {d} m < g_min {g_min}");
    if let Some(c) = f["min_obstacle_clearance_samples"].as_f64() {
        assert!(c >= d_safe, "obstacle clearance {c} m < d_safe {d_safe}");
    }
    assert_eq!(f["max_input_violation"].as_f64(), Some(0.0));
}

fn assert_no_children_left(pids: &Value) {
    for (what, pid) in pids.as_object().expect("pids") {
        let pid = pid.as_u64().expect("pid") as u32;
        assert!(
            process_gone(pid),
            "{what} (pid {pid}) still running after fleet run ended"
        );
    }
}

fn reached(summary: &Value, id: u64) -> bool {
    summary["robots"]
        .as_array()
        .expect("robots")
        .iter()
        .find(|r| r["id"].as_u64() == Some(id))
        .and_then(|r| r["reached"].as_bool())
        .unwrap_or(false)
}

#[test]
fn the_paper_scenario_arrives_over_zenoh_with_every_check_on_true_states() {
    let _g = one_fleet_at_a_time();
    let out = scratch("paper-run");
    // The paper scenario as it is: every robot within its goal tolerance by the
    // scenario's 10 s (the run ends when all have arrived), on the true states.
    let scenario = scenario_variant("paper-sim.toml", &out, &[]);
    let child = start_fleet_run(&scenario, &out, None);
    let pids = pids(&out);
    let status = wait(child, Duration::from_secs(90));
    assert!(status.success(), "fleet run failed: {status:?}");
    let summary = read_json(&out.join("summary.json"));
    let times: Vec<&Value> = summary["robots"]
        .as_array()
        .map(|r| r.iter().map(|r| &r["travel_time"]).collect())
        .unwrap_or_default();
    eprintln!("paper scenario over zenoh: travel times {times:?}");
    assert_safe(&summary);
    assert_eq!(
        summary["fleet"]["all_reached"],
        Value::Bool(true),
        "{:#}",
        summary["robots"]
    );
    let trace = std::fs::read_to_string(out.join("trace.csv")).expect("trace");
    assert!(trace.starts_with("t,robot,x,y,theta,v,omega,stage1_ms,stage2_ms\n"));
    let net = read_json(&out.join("network.json"));
    let max_plan = net["plan_bytes"][2].as_u64().expect("plan size");
    assert!(max_plan > 0 && max_plan <= 200, "plan of {max_plan} bytes");
    // Every agent received its neighbours' plans and timed them (publish → arrival).
    let lat = net["neighbour_latency_ms"].as_array().expect("latencies");
    assert_eq!(lat.len(), 4, "{lat:?}");
    for l in lat {
        let (med, max) = (
            l[1][0].as_f64().unwrap_or(0.0),
            l[1][2].as_f64().unwrap_or(0.0),
        );
        assert!(
            med > 0.0 && med <= max && max < 200.0,
            "agent {}: {l}",
            l[0]
        );
    }
    // The truth stream: every simulator published at least 45 true poses a second of the
    // run (50 by default) and the recorder kept them all; the continuous-time minima come
    // from it, on a grid that holds the tick samples, so they are at most the sampled ones.
    let rates = net["truth_rate_hz"].as_array().expect("truth rates");
    assert_eq!(rates.len(), 4, "{rates:?}");
    for r in rates {
        let hz = r[1].as_f64().unwrap_or(0.0);
        assert!(hz >= 45.0, "robot {}: truth at {hz} Hz", r[0]);
    }
    let f = &summary["fleet"];
    let hz = f["truth_rate_hz"].as_f64().expect("truth_rate_hz");
    assert!(hz >= 45.0, "summary: truth at {hz} Hz");
    for (cont, at_samples) in [
        ("min_pairwise_distance", "min_pairwise_distance_samples"),
        ("min_obstacle_clearance", "min_obstacle_clearance_samples"),
    ] {
        let c = f[cont].as_f64().expect(cont);
        let s = f[at_samples].as_f64().expect(at_samples);
        assert!(c <= s, "{cont} {c} m > {at_samples} {s} m");
    }
    for f in ["trajectories.svg", "distances.svg", "solve_times.svg"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // run.mcap through the same writer as `fleet sim` (agent/tests/mcap.rs reads that one
    // back): here only that it is a finished file, the MCAP magic at both ends.
    let mcap = std::fs::read(out.join("run.mcap")).expect("run.mcap");
    let magic = b"\x89MCAP0\r\n";
    assert!(
        mcap.len() > 2 * magic.len() && mcap.starts_with(magic) && mcap.ends_with(magic),
        "run.mcap is not a finished MCAP file ({} bytes)",
        mcap.len()
    );
    // ... and the Stage-2 plans the recorder received, read by the Python `mcap` package.
    if let Some(py) = tubefleet_tests::python_with("mcap", "mcap") {
        let check = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mcap_run_plans.py");
        let o = std::process::Command::new(py)
            .arg(check)
            .arg(&out)
            .arg(&scenario)
            .output()
            .expect("run mcap_run_plans.py");
        let said = String::from_utf8_lossy(&o.stdout);
        eprintln!("{said}{}", String::from_utf8_lossy(&o.stderr));
        assert!(o.status.success(), "run.mcap plans: {said}");
    }
    assert_no_children_left(&pids);
}

#[test]
fn an_agent_killed_mid_run_is_avoided_and_the_others_still_arrive() {
    let _g = one_fleet_at_a_time();
    let out = scratch("kill-run");
    // More time: the others must route around a robot that stopped in their way.
    let scenario = scenario_variant("paper-sim.toml", &out, &[("duration", "30.0")]);
    let child = start_fleet_run(&scenario, &out, None);
    let pids = pids(&out);
    // Tick 0 is 4 s + 0.4 s per robot after start; kill robot 2's agent 1.5 s into the run.
    std::thread::sleep(Duration::from_millis(5600 + 1500));
    let victim = pids["agent-2"].as_u64().expect("agent-2 pid") as i32;
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(victim),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("SIGKILL");
    let status = wait(child, Duration::from_secs(120));
    assert!(status.success(), "fleet run failed: {status:?}");
    let summary = read_json(&out.join("summary.json"));
    assert_safe(&summary);
    for id in [1, 3, 4] {
        assert!(
            reached(&summary, id),
            "robot {id} did not arrive: {:#}",
            summary["robots"]
        );
    }
    // Robot 2 was stopped by its gateway's command timeout, short of its goal.
    assert!(
        !reached(&summary, 2),
        "robot 2 cannot arrive without its agent"
    );
    let net = read_json(&out.join("network.json"));
    let lost: u64 = net["counters"]
        .as_array()
        .expect("counters")
        .iter()
        .filter(|c| c[0].as_u64() != Some(2))
        .map(|c| c[1]["lost_neighbours"].as_u64().unwrap_or(0))
        .sum();
    assert!(lost >= 1, "no agent noticed robot 2 leaving: {net:#}");
    assert_no_children_left(&pids);
}

#[test]
fn garbage_truncated_spoofed_and_foreign_plans_are_counted_and_nobody_stops() {
    let _g = one_fleet_at_a_time();
    let out = scratch("garbage-run");
    let scenario = scenario_variant("paper-sim.toml", &out, &[("duration", "30.0")]);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let child = start_fleet_run(&scenario, &out, Some(&endpoint));
    let pids = pids(&out);
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async {
        let s = zenoh::open(zenoh_peer_of(&endpoint)).await.expect("zenoh");
        let fleet = "paper-sim";
        let good = |robot: u32, tag: u32| {
            let states: Vec<[f64; 3]> =
                (0..31).map(|i| [1.0 + 0.01 * i as f64, 1.0, 0.0]).collect();
            proto::encode(&PlanMsg::new(tag, robot, 1, 1, 0, &states).expect("plan"))
        };
        let t = Instant::now();
        let mut i = 0u32;
        while t.elapsed() < Duration::from_secs(14) {
            for robot in 1..=4u32 {
                let key = keys::plan(fleet, robot);
                let bytes = match i % 4 {
                    0 => vec![0xde, 0xad, 0xbe, 0xef, i as u8],
                    1 => {
                        let g = good(robot, fleet_tag(fleet));
                        g[..g.len() / 2].to_vec()
                    }
                    2 => good(robot, fleet_tag("another-fleet")),
                    _ => good(robot % 4 + 1, fleet_tag(fleet)), // claims another robot's id
                };
                s.put(key, bytes).await.expect("put");
            }
            i += 1;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let _ = s.close().await;
    });
    let status = wait(child, Duration::from_secs(90));
    assert!(status.success(), "fleet run failed: {status:?}");
    let summary = read_json(&out.join("summary.json"));
    assert_safe(&summary);
    assert_eq!(
        summary["fleet"]["all_reached"],
        Value::Bool(true),
        "{:#}",
        summary["robots"]
    );
    let net = read_json(&out.join("network.json"));
    let counters = net["counters"].as_array().expect("counters");
    assert_eq!(counters.len(), 4, "every agent kept publishing its status");
    for c in counters {
        let c1 = &c[1];
        for field in ["malformed", "foreign_fleet", "spoofed"] {
            assert!(
                c1[field].as_u64().unwrap_or(0) > 0,
                "robot {} counted no {field}: {c1}",
                c[0]
            );
        }
    }
    assert_no_children_left(&pids);
}

#[test]
fn a_goal_changed_during_a_run_is_reached() {
    let _g = one_fleet_at_a_time();
    let out = scratch("goal-run");
    let scenario = scenario_variant("paper-sim.toml", &out, &[("duration", "30.0")]);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let child = start_fleet_run(&scenario, &out, Some(&endpoint));
    let pids = pids(&out);
    let new_goal = Pose2 {
        x: 1.0,
        y: 0.3,
        theta: 0.0,
    };
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async {
        let s = zenoh::open(zenoh_peer_of(&endpoint)).await.expect("zenoh");
        // A second into the run: three goals that are not finite (NaN x, infinite y,
        // NaN heading), each refused and counted as malformed; the robot keeps driving.
        tokio::time::sleep(Duration::from_millis(5600 + 1000)).await;
        for (i, pose) in [
            Pose2 {
                x: f64::NAN,
                ..new_goal
            },
            Pose2 {
                y: f64::INFINITY,
                ..new_goal
            },
            Pose2 {
                theta: f64::NAN,
                ..new_goal
            },
        ]
        .into_iter()
        .enumerate()
        {
            let bad = Goal {
                fleet: fleet_tag("paper-sim"),
                robot: 4,
                seq: 100 + i as u32,
                pose,
            };
            s.put(keys::goal("paper-sim", 4), proto::encode(&bad))
                .await
                .expect("put");
        }
        // Two seconds into the run; sent a few times, taken once (same seq).
        tokio::time::sleep(Duration::from_millis(1000)).await;
        let g = Goal {
            fleet: fleet_tag("paper-sim"),
            robot: 4,
            seq: 1,
            pose: new_goal,
        };
        for _ in 0..5 {
            s.put(keys::goal("paper-sim", 4), proto::encode(&g))
                .await
                .expect("put");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let _ = s.close().await;
    });
    let status = wait(child, Duration::from_secs(90));
    assert!(status.success(), "fleet run failed: {status:?}");
    let summary = read_json(&out.join("summary.json"));
    assert_safe(&summary);
    assert!(
        reached(&summary, 4),
        "robot 4 did not reach its new goal: {:#}",
        summary["robots"]
    );
    // The last recorded true position of robot 4 is at the new goal, not the old one.
    let trace = std::fs::read_to_string(out.join("trace.csv")).expect("trace");
    let last = trace
        .lines()
        .filter(|l| l.split(',').nth(1) == Some("4"))
        .last()
        .expect("robot 4 rows");
    let f: Vec<f64> = last
        .split(',')
        .skip(2)
        .take(2)
        .map(|v| v.parse().expect("number"))
        .collect();
    let d = (f[0] - new_goal.x).hypot(f[1] - new_goal.y);
    assert!(d <= 0.05, "robot 4 ended {d:.3} m from its new goal");
    let net = read_json(&out.join("network.json"));
    let taken = net["counters"]
        .as_array()
        .expect("counters")
        .iter()
        .find(|c| c[0].as_u64() == Some(4))
        .map(|c| {
            let n = |k: &str| c[1][k].as_u64().unwrap_or(u64::MAX);
            (n("goals_taken"), n("malformed"))
        });
    assert_eq!(
        taken,
        Some((1, 3)),
        "(goals taken, malformed): the goal once, the three non-finite ones refused"
    );
    assert_no_children_left(&pids);
}

#[test]
fn ctrl_c_stops_the_run_and_leaves_no_process_behind() {
    let _g = one_fleet_at_a_time();
    let out = scratch("sigint-run");
    let scenario = tubefleet_tests::workspace().join("deploy/scenarios/paper-sim.toml");
    let child = start_fleet_run(&scenario, &out, None);
    let pids = pids(&out);
    // Into the run, then Ctrl-C (SIGINT) to the fleet process only.
    std::thread::sleep(Duration::from_millis(5600 + 1000));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .expect("SIGINT");
    let status = wait(child, Duration::from_secs(30));
    assert!(
        status.success(),
        "an interrupted run still writes its outputs and exits 0: {status:?}"
    );
    assert!(
        out.join("summary.json").exists(),
        "outputs of the partial run"
    );
    assert_no_children_left(&pids);
}

/// A robot whose agent and gateway never meet (here neither scouts nor has an endpoint,
/// as when one of them is outside the fleet's TLS mesh) is not a silent robot: five
/// seconds after start the agent warns that no pose came on its `odom` key (it publishes
/// no plan and commands zero) and the gateway that no command came on its `cmd` key (its
/// wheels stay at zero); both stop cleanly on SIGTERM. The logs are polled, so a slow
/// machine only makes the test longer.
#[test]
fn an_agent_and_a_gateway_that_never_meet_each_warn_after_five_seconds() {
    use nix::sys::signal::{kill, Signal};
    use nix::unistd::Pid;
    // Not a fleet, but two more processes on the cores: the real-time fleets of the
    // other tests keep them to themselves.
    let _g = one_fleet_at_a_time();
    let out = scratch("never-meet");
    let ws = tubefleet_tests::workspace();
    let scenario = ws.join("deploy/scenarios/paper-sim.toml");
    let gateway_cfg = ws.join("deploy/config/gateway.toml");
    let start = |name: &str, args: &[&std::ffi::OsStr]| {
        tubefleet_tests::spawn_logged(
            std::process::Command::new(tubefleet_tests::bin_dir().join(name))
                .args(args)
                .env("RUST_LOG", "info,zenoh=warn"),
            &out.join(format!("{name}.log")),
        )
    };
    let os = std::ffi::OsStr::new;
    let agent = start(
        "agent",
        &[
            os("--scenario"),
            scenario.as_os_str(),
            os("--id"),
            os("1"),
            os("--no-multicast-scouting"),
        ],
    );
    let gateway = start(
        "gateway",
        &[
            os("--config"),
            gateway_cfg.as_os_str(),
            os("--loopback"),
            os("--no-multicast-scouting"),
        ],
    );
    let log =
        |name: &str| std::fs::read_to_string(out.join(format!("{name}.log"))).unwrap_or_default();
    let agent_warned = |l: &str| {
        l.contains("no pose in 5 s since start") && l.contains("tubefleet/paper-sim/1/odom")
    };
    let gateway_warned = |l: &str| {
        l.contains("no cmd from this robot's agent in 5 s since start")
            && l.contains("tubefleet/paper-sim/1/cmd")
    };
    let t = Instant::now();
    while !(agent_warned(&log("agent")) && gateway_warned(&log("gateway")))
        && t.elapsed() < Duration::from_secs(60)
    {
        std::thread::sleep(Duration::from_millis(200));
    }
    let waited = t.elapsed();
    for c in [&agent, &gateway] {
        let pid = Pid::from_raw(i32::try_from(c.id()).expect("pid"));
        kill(pid, Signal::SIGTERM).expect("SIGTERM");
    }
    let (a, g) = (
        wait(agent, Duration::from_secs(30)),
        wait(gateway, Duration::from_secs(30)),
    );
    let (alog, glog) = (log("agent"), log("gateway"));
    assert!(
        agent_warned(&alog),
        "no warning in {waited:?}; agent log:\n{alog}"
    );
    assert!(
        gateway_warned(&glog),
        "no warning in {waited:?}; gateway log:\n{glog}"
    );
    assert!(
        waited >= Duration::from_secs(5),
        "warned before 5 s: {waited:?}"
    );
    assert!(a.success(), "agent: {a:?}\n{alog}");
    assert!(g.success(), "gateway: {g:?}\n{glog}");
}
