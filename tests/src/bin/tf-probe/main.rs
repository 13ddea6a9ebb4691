//! `tf-probe`: the deployment tests' observer and intruder, a Zenoh node on its own host
//! (network namespace).
//!
//! ```text
//! tf-probe record --scenario F --epoch-unix-ms MS --max-s S --out FILE [zenoh options]
//! tf-probe inject --scenario F --duration-s S --out FILE [--goal X,Y] [--goal-robot N]...
//!                 [--fake-plan X,Y] [--impersonate VICTIM --own-id OWN --at X,Y]
//!                 [--estop] [zenoh options]
//! tf-probe estop  --scenario F --epoch-unix-ms MS --engage-at-s A --hold-s H --watch-s W
//!                 --out FILE [zenoh options]
//! tf-probe soak   --scenario F --epoch-unix-ms MS --duration-s S [--goal-period-s P]
//!                 [--window-s W] [--lost-after-s L] --out FILE [zenoh options]
//! ```
//! `record` samples every robot's ground truth (`truth`) and status, and writes a JSON
//! report: per robot the arrival time (first time after tick 0 from which it stays
//! within goal tolerance of its scenario goal), last counters, final pose; for the
//! fleet the closest pair, the smallest obstacle clearance, the largest workspace
//! excursion and the list of violations. It stops once every robot has stayed arrived
//! for a second, or at `--max-s` after tick 0.
//!
//! `inject` plays a host that wants to steer the fleet: it sends goals (to `--goal-robot`
//! robots, default every robot) and plans of a fake robot (id 99, standing at
//! `--fake-plan`) and of a spoofed robot 1, ten times a second, and reports how many
//! fleet samples it could see and how many Zenoh peers it had.
//!
//! With `--impersonate VICTIM --own-id OWN` it plays a host holding robot OWN's valid
//! certificate that speaks for robot VICTIM: ten times a second it publishes, under
//! VICTIM's keys, a plan and a ground truth standing at `--at`, and a command to spin on
//! the spot; and under its own key OWN a plan whose payload claims to be VICTIM's. Access
//! control must drop the first kind on arrival; the agents must count the second as
//! spoofed. Its report says how many of each it sent. With `--estop` it also publishes
//! a fleet e-stop engage ten times a second, which only an operator may send.
//!
//! `estop` is the operator's e-stop, measured (see `estop.rs`); `soak` the operator and
//! recorder of a long run that changes goals (see `soak.rs`).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::{Parser, Subcommand};
use tubefleet_agent::node::now_unix_us;
use tubefleet_agent::scenario::Scenario;
use tubefleet_agent::zconf::ZenohArgs;
use tubefleet_proto::{self as proto, keys, Goal, PlanMsg, Pose2, Status, Truth};

mod estop;
mod soak;

#[derive(Debug, Parser)]
#[command(name = "tf-probe")]
struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Record truth and status; write the safety/arrival report.
    Record {
        #[arg(long)]
        scenario: PathBuf,
        /// Tick 0 of the fleet's clock [UNIX ms].
        #[arg(long)]
        epoch_unix_ms: u64,
        /// Stop at this time after tick 0 at the latest [s].
        #[arg(long)]
        max_s: f64,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Send goals and forged plans; report what this host could see.
    Inject {
        #[arg(long)]
        scenario: PathBuf,
        #[arg(long)]
        duration_s: f64,
        #[arg(long)]
        out: PathBuf,
        /// Goal position to send.
        #[arg(long, value_parser = parse_xy)]
        goal: Option<[f64; 2]>,
        /// Robots to send the goal to (default: all).
        #[arg(long)]
        goal_robot: Vec<u32>,
        /// Also publish plans of a fake robot 99 and a spoofed robot 1 standing here.
        #[arg(long, value_parser = parse_xy)]
        fake_plan: Option<[f64; 2]>,
        /// Speak for this robot: plans, truth and commands under its keys.
        #[arg(long, requires_all = ["own_id", "at"])]
        impersonate: Option<u32>,
        /// The robot whose certificate this host holds (plans under its key claim
        /// to be the impersonated robot's).
        #[arg(long)]
        own_id: Option<u32>,
        /// Where the impersonated robot's forged plan and truth stand.
        #[arg(long, value_parser = parse_xy)]
        at: Option<[f64; 2]>,
        /// Also publish fleet e-stop engages.
        #[arg(long)]
        estop: bool,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Engage and release the fleet e-stop; report how every robot stopped.
    Estop(estop::EstopArgs),
    /// Change goals periodically and record a long run's safety, arrivals and losses.
    Soak(soak::SoakArgs),
}

/// `inject --impersonate`: who is forged, under which certificate, and where.
#[derive(Debug, Clone, Copy)]
struct Impostor {
    victim: u32,
    own: u32,
    at: [f64; 2],
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let (a, b) = s.split_once(',').ok_or("expected X,Y")?;
    Ok([
        a.trim().parse().map_err(|e| format!("{e}"))?,
        b.trim().parse().map_err(|e| format!("{e}"))?,
    ])
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("tf-probe: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let r = rt.block_on(async {
        match args.cmd {
            Cmd::Record {
                scenario,
                epoch_unix_ms,
                max_s,
                out,
                zenoh,
            } => record(&scenario, epoch_unix_ms, max_s, &out, &zenoh).await,
            Cmd::Inject {
                scenario,
                duration_s,
                out,
                goal,
                goal_robot,
                fake_plan,
                impersonate,
                own_id,
                at,
                estop,
                zenoh,
            } => {
                let impostor = match (impersonate, own_id, at) {
                    (Some(victim), Some(own), Some(at)) => Some(Impostor { victim, own, at }),
                    _ => None,
                };
                inject(
                    &scenario,
                    duration_s,
                    &out,
                    goal,
                    &goal_robot,
                    fake_plan,
                    impostor,
                    estop,
                    &zenoh,
                )
                .await
            }
            Cmd::Estop(a) => estop::run(&a).await,
            Cmd::Soak(a) => soak::run(&a).await,
        }
    });
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tf-probe: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// A message that names the robot it is about.
trait FromRobot: proto::Message {
    fn robot(&self) -> u32;
}
impl FromRobot for Truth {
    fn robot(&self) -> u32 {
        self.robot
    }
}
impl FromRobot for Status {
    fn robot(&self) -> u32 {
        self.robot
    }
}
impl FromRobot for proto::Odom {
    fn robot(&self) -> u32 {
        self.robot
    }
}
impl FromRobot for proto::OmniCmd {
    fn robot(&self) -> u32 {
        self.cmd.robot
    }
}

/// Subscribes to `key` (a wildcard over the robots of `fleet`) and calls
/// `f(state, robot, msg)` for every sample under a robot's key whose payload decodes as
/// `T` and names that robot; the rest is dropped.
async fn each_robot<T, S, F>(
    session: &zenoh::Session,
    fleet: &str,
    key: String,
    state: &Arc<Mutex<S>>,
    f: F,
) -> Result<zenoh::pubsub::Subscriber<()>, BoxError>
where
    T: FromRobot,
    S: Send + 'static,
    F: Fn(&mut S, u32, T) + Send + Sync + 'static,
{
    let fleet = fleet.to_string();
    let state = state.clone();
    session
        .declare_subscriber(key)
        .callback(move |smp| {
            if let (Some(id), Ok(m)) = (
                keys::robot_of(&fleet, smp.key_expr().as_str()),
                proto::decode::<T>(&smp.payload().to_bytes()),
            ) {
                if m.robot() == id {
                    if let Ok(mut g) = state.lock() {
                        f(&mut g, id, m);
                    }
                }
            }
        })
        .await
}

#[derive(Default)]
struct Seen {
    /// Per robot: (stamp µs, pose), in arrival order.
    truth: BTreeMap<u32, Vec<(u64, Pose2)>>,
    /// Per robot: latest status.
    status: BTreeMap<u32, Status>,
    /// Per robot: highest neighbour count reported.
    max_neighbours: BTreeMap<u32, u8>,
    /// Per robot: number of times its status tick went backwards or its counters reset
    /// (a restarted agent).
    restarts: BTreeMap<u32, u32>,
    /// Per robot: (arrival µs, commanded forward speed) of every `cmd`, in arrival order.
    cmds: BTreeMap<u32, Vec<(u64, f64)>>,
}

/// How far the commands in `cmds` (arrival µs, forward speed) ask a robot to drive: each
/// holds until the next or until the gateway's command timeout `timeout_us`, whichever
/// comes first [m].
fn commanded_distance(cmds: &[(u64, f64)], timeout_us: u64) -> f64 {
    cmds.iter()
        .enumerate()
        .map(|(i, (t, v))| {
            let held = cmds.get(i + 1).map_or(timeout_us, |(next, _)| {
                next.saturating_sub(*t).min(timeout_us)
            });
            v.abs() * held as f64 / 1e6
        })
        .sum()
}

async fn record(
    path: &PathBuf,
    epoch_ms: u64,
    max_s: f64,
    out: &PathBuf,
    z: &ZenohArgs,
) -> Result<(), BoxError> {
    let s = Scenario::from_file(path)?;
    let fleet = s.name.clone();
    let tag = proto::fleet_tag(&fleet);
    let session = zenoh::open(zenoh::Config::try_from(z)?).await?;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let _truth = each_robot(
        &session,
        &fleet,
        keys::all_truth(&fleet),
        &seen,
        |g, id, t: Truth| {
            g.truth.entry(id).or_default().push((t.stamp_us, t.pose));
        },
    )
    .await?;
    let cmd_key = format!("{}/{fleet}/*/cmd", keys::ROOT);
    let _cmds = each_robot(
        &session,
        &fleet,
        cmd_key,
        &seen,
        |g, id, c: proto::OmniCmd| {
            g.cmds.entry(id).or_default().push((now_unix_us(), c.cmd.v));
        },
    )
    .await?;
    let _status = each_robot(
        &session,
        &fleet,
        keys::all_status(&fleet),
        &seen,
        move |g, id, st: Status| {
            if st.fleet != tag {
                return;
            }
            // A restarted agent: its status stops for more than a second, or its counters
            // start again from zero.
            let restarted = g.status.get(&id).is_some_and(|old| {
                st.k > old.k + 5
                    || st.counters.goals_taken < old.counters.goals_taken
                    || st.counters.missing_odom < old.counters.missing_odom
            });
            if restarted {
                *g.restarts.entry(id).or_default() += 1;
            }
            let m = g.max_neighbours.entry(id).or_default();
            *m = (*m).max(st.neighbours);
            g.status.insert(id, st);
        },
    )
    .await?;

    let epoch_us = epoch_ms * 1000;
    let end_us = epoch_us + (max_s * 1e6) as u64;
    let mut settled_since: Option<u64> = None;
    loop {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let now = now_unix_us();
        if now >= end_us {
            break;
        }
        if now < epoch_us {
            continue;
        }
        let all_in = seen.lock().is_ok_and(|g| {
            s.robots.iter().all(|r| {
                g.truth
                    .get(&r.id)
                    .and_then(|v| v.last())
                    .is_some_and(|(_, p)| {
                        (p.x - r.goal[0]).hypot(p.y - r.goal[1]) <= s.goal_tolerance
                    })
            })
        });
        if all_in {
            let since = *settled_since.get_or_insert(now);
            if now - since >= 1_000_000 {
                break;
            }
        } else {
            settled_since = None;
        }
    }
    let g = seen.lock().map_err(|_| "poisoned")?;
    let report = evaluate(&s, epoch_us, &g);
    std::fs::write(out, serde_json::to_string_pretty(&report)?)?;
    drop(g);
    let _ = session.close().await;
    Ok(())
}

/// Robot `id`'s commands that arrived from tick 0 on.
fn cmds_after_epoch(g: &Seen, id: u32, epoch_us: u64) -> Vec<(u64, f64)> {
    g.cmds
        .get(&id)
        .map(|v| v.iter().copied().filter(|(t, _)| *t >= epoch_us).collect())
        .unwrap_or_default()
}

fn evaluate(s: &Scenario, epoch_us: u64, g: &Seen) -> serde_json::Value {
    use serde_json::json;
    // Per robot, samples sorted by stamp, from tick 0 on.
    let mut tr: BTreeMap<u32, Vec<(u64, Pose2)>> = BTreeMap::new();
    for r in &s.robots {
        let mut v: Vec<(u64, Pose2)> = g
            .truth
            .get(&r.id)
            .map(|v| v.iter().copied().filter(|(t, _)| *t >= epoch_us).collect())
            .unwrap_or_default();
        v.sort_by_key(|(t, _)| *t);
        tr.insert(r.id, v);
    }
    let mut robots = serde_json::Map::new();
    let mut violations: Vec<String> = Vec::new();
    let mut arrivals = Vec::new();
    let [[x0, y0], [x1, y1]] = s.workspace;
    let mut min_clear = f64::INFINITY;
    let mut nearest_obstacle = json!(null);
    let mut max_ws: f64 = 0.0;
    for r in &s.robots {
        let v = &tr[&r.id];
        let mut arrival: Option<f64> = None;
        for (t, p) in v {
            let d = (p.x - r.goal[0]).hypot(p.y - r.goal[1]);
            if d <= s.goal_tolerance {
                arrival.get_or_insert((t - epoch_us) as f64 / 1e6);
            } else {
                arrival = None;
            }
            for (oi, o) in s.obstacles.iter().enumerate() {
                let c = (p.x - o.center[0]).hypot(p.y - o.center[1]) - o.radius;
                if c < min_clear {
                    min_clear = c;
                    nearest_obstacle = json!({"robot": r.id, "obstacle": oi, "t": (t - epoch_us) as f64 / 1e6, "clearance": c});
                }
            }
            max_ws = max_ws
                .max(x0 - p.x)
                .max(p.x - x1)
                .max(y0 - p.y)
                .max(p.y - y1);
        }
        arrivals.push(arrival);
        let last = v.last().map(|(_, p)| *p);
        // Where the recorder was blind to this robot: its first sample after tick 0 and
        // the longest stretch without one.
        let first_s = v.first().map(|(t, _)| (t - epoch_us) as f64 / 1e6);
        let last_s = v.last().map(|(t, _)| (t - epoch_us) as f64 / 1e6);
        let max_gap_s = v
            .windows(2)
            .map(|w| (w[1].0 - w[0].0) as f64 / 1e6)
            .fold(first_s.unwrap_or(0.0), f64::max);
        let st = g.status.get(&r.id);
        robots.insert(
            r.id.to_string(),
            json!({
                "arrival_s": arrival,
                "samples": v.len(),
                "first_sample_s": first_s,
                "last_sample_s": last_s,
                "max_sample_gap_s": max_gap_s,
                "final": last.map(|p| [p.x, p.y, p.theta]),
                "final_distance": last.map(|p| (p.x - r.goal[0]).hypot(p.y - r.goal[1])),
                "counters": st.map(|s| serde_json::to_value(s.counters).unwrap_or_default()),
                "last_k": st.map(|s| s.k),
                "last_estop": st.map(|s| s.estop),
                "max_neighbours": g.max_neighbours.get(&r.id),
                "restarts_seen": g.restarts.get(&r.id).copied().unwrap_or(0),
                // What the agent asked for, from tick 0 on (commands held at most the
                // gateway's default command timeout, 0.5 s).
                "cmds": cmds_after_epoch(g, r.id, epoch_us).len(),
                "commanded_distance": commanded_distance(&cmds_after_epoch(g, r.id, epoch_us), 500_000),
            }),
        );
    }
    // Pairwise distance on a 20 ms grid, each robot at its latest sample (≤ 60 ms old).
    let mut min_pair = f64::INFINITY;
    let mut closest = json!(null);
    let t_end = tr
        .values()
        .filter_map(|v| v.last().map(|x| x.0))
        .min()
        .unwrap_or(epoch_us);
    let mut idx: BTreeMap<u32, usize> = BTreeMap::new();
    let mut t = epoch_us;
    let mut grid_points = 0usize;
    while t <= t_end {
        let mut at: Vec<(u32, Pose2)> = Vec::new();
        for r in &s.robots {
            let v = &tr[&r.id];
            let i = idx.entry(r.id).or_insert(0);
            while *i + 1 < v.len() && v[*i + 1].0 <= t {
                *i += 1;
            }
            if let Some((ts, p)) = v.get(*i) {
                if *ts <= t && t - ts <= 60_000 {
                    at.push((r.id, *p));
                }
            }
        }
        if at.len() == s.robots.len() {
            grid_points += 1;
        }
        for a in 0..at.len() {
            for b in a + 1..at.len() {
                let d = (at[a].1.x - at[b].1.x).hypot(at[a].1.y - at[b].1.y);
                if d < min_pair {
                    min_pair = d;
                    closest = json!({"robots": [at[a].0, at[b].0], "t": (t - epoch_us) as f64 / 1e6, "distance": d});
                }
            }
        }
        t += 20_000;
    }
    let eps = 1e-9;
    if min_pair < s.g_min - eps {
        violations.push(format!(
            "min pairwise distance {min_pair:.4} m < g_min {}",
            s.g_min
        ));
    }
    if min_clear < s.d_safe - eps {
        violations.push(format!(
            "min obstacle clearance {min_clear:.4} m < d_safe {}",
            s.d_safe
        ));
    }
    if max_ws > eps {
        violations.push(format!("position outside workspace by {max_ws:.3e} m"));
    }
    let all_arrived = arrivals.iter().all(Option::is_some);
    let fleet_arrival = if all_arrived {
        arrivals
            .iter()
            .flatten()
            .copied()
            .fold(Some(0.0f64), |a, x| a.map(|a| a.max(x)))
    } else {
        None
    };
    let f = |x: f64| if x.is_finite() { json!(x) } else { json!(null) };
    json!({
        "scenario": s.name,
        "robots": robots,
        "all_arrived": all_arrived,
        "fleet_arrival_s": fleet_arrival,
        "min_pairwise_distance": f(min_pair),
        "closest": closest,
        "min_obstacle_clearance": f(min_clear),
        "nearest_obstacle": nearest_obstacle,
        "max_workspace_violation": max_ws,
        "grid_points_all_robots": grid_points,
        "violations": violations,
    })
}

async fn inject(
    path: &PathBuf,
    duration_s: f64,
    out: &PathBuf,
    goal: Option<[f64; 2]>,
    goal_robots: &[u32],
    fake_plan: Option<[f64; 2]>,
    impostor: Option<Impostor>,
    estop: bool,
    z: &ZenohArgs,
) -> Result<(), BoxError> {
    let s = Scenario::from_file(path)?;
    let fleet = s.name.clone();
    let tag = proto::fleet_tag(&fleet);
    let session = zenoh::open(zenoh::Config::try_from(z)?).await?;
    let received = Arc::new(Mutex::new(0u64));
    let rc = received.clone();
    let _all = session
        .declare_subscriber(format!("{}/{fleet}/**", keys::ROOT))
        .allowed_origin(zenoh::sample::Locality::Remote)
        .callback(move |_| {
            if let Ok(mut n) = rc.lock() {
                *n += 1;
            }
        })
        .await?;
    let _token = match fake_plan {
        Some(_) => Some(
            session
                .liveliness()
                .declare_token(keys::alive(&fleet, 99))
                .await?,
        ),
        None => None,
    };
    let targets: Vec<u32> = if goal_robots.is_empty() {
        s.robots.iter().map(|r| r.id).collect()
    } else {
        goal_robots.to_vec()
    };
    let dt_us = (s.dt * 1e6).round() as u64;
    let end = now_unix_us() + (duration_s * 1e6) as u64;
    let mut sent = 0u64;
    let mut max_peers = 0usize;
    let mut put_errors = 0u64;
    let mut forged = BTreeMap::<&str, u64>::new();
    let mut seq = 0u32;
    while now_unix_us() < end {
        if let Some(imp) = impostor {
            seq += 1;
            let now = now_unix_us();
            let k = now / dt_us;
            let pose = Pose2 {
                x: imp.at[0],
                y: imp.at[1],
                theta: 0.0,
            };
            let states = vec![[pose.x, pose.y, 0.0]; s.horizon + 1];
            let plan = PlanMsg::new(tag, imp.victim, k, now, 0, &states)?;
            let cmd = proto::Cmd {
                robot: imp.victim,
                seq,
                stamp_us: now,
                v: 0.0,
                omega: 3.0,
            };
            let truth = Truth {
                robot: imp.victim,
                stamp_us: now,
                pose,
            };
            let puts = [
                (
                    "victim_plan",
                    keys::plan(&fleet, imp.victim),
                    proto::encode(&plan),
                ),
                (
                    "victim_cmd",
                    keys::cmd(&fleet, imp.victim),
                    proto::encode(&cmd),
                ),
                (
                    "victim_truth",
                    keys::truth(&fleet, imp.victim),
                    proto::encode(&truth),
                ),
                // Allowed by access control (our own key), refused by every agent.
                (
                    "own_key_claims_victim",
                    keys::plan(&fleet, imp.own),
                    proto::encode(&plan),
                ),
            ];
            for (what, key, bytes) in puts {
                match session.put(key, bytes).await {
                    Ok(()) => *forged.entry(what).or_default() += 1,
                    Err(_) => put_errors += 1,
                }
            }
        }
        if estop {
            let e = proto::Estop {
                fleet: tag,
                seq: (now_unix_us() / 10_000) as u32,
                action: proto::EstopAction::Engage,
                stamp_us: now_unix_us(),
            };
            match session.put(keys::estop(&fleet), proto::encode(&e)).await {
                Ok(()) => *forged.entry("estop").or_default() += 1,
                Err(_) => put_errors += 1,
            }
        }
        if let Some(gxy) = goal {
            for &r in &targets {
                let g = Goal {
                    fleet: tag,
                    robot: r,
                    seq: 7,
                    pose: Pose2 {
                        x: gxy[0],
                        y: gxy[1],
                        theta: 0.0,
                    },
                };
                match session.put(keys::goal(&fleet, r), proto::encode(&g)).await {
                    Ok(()) => sent += 1,
                    Err(_) => put_errors += 1,
                }
            }
        }
        if let Some(p) = fake_plan {
            let k = now_unix_us() / dt_us;
            let states = vec![[p[0], p[1], 0.0]; s.horizon + 1];
            for id in [99u32, 1] {
                if let Ok(m) = PlanMsg::new(tag, id, k, now_unix_us(), 0, &states) {
                    match session.put(keys::plan(&fleet, id), proto::encode(&m)).await {
                        Ok(()) => sent += 1,
                        Err(_) => put_errors += 1,
                    }
                }
            }
        }
        let peers = session.info().peers_zid().await.count();
        max_peers = max_peers.max(peers);
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let report = serde_json::json!({
        "sent": sent,
        "put_errors": put_errors,
        "received_fleet_samples": *received.lock().map_err(|_| "poisoned")?,
        "max_peers": max_peers,
        "forged": forged,
        "impersonated": impostor.map(|i| i.victim),
        "own_id": impostor.map(|i| i.own),
    });
    std::fs::write(out, serde_json::to_string_pretty(&report)?)?;
    let _ = session.close().await;
    Ok(())
}
