//! `fleet run`: the whole fleet as real processes on this machine. Per robot a loopback
//! simulator (motor controller + body), a `gateway` and an `agent`, all talking over
//! Zenoh; this process is a Zenoh router they all connect to (multicast scouting off,
//! since it is unreliable on loopback) and the recorder: it keeps every true pose the
//! robots' simulators publish (`truth`, 50 Hz by default), from which it takes each
//! robot's pose at each tick of the shared clock and its motion in between for the
//! continuous-time figures (`fleet_run_truth.rs`), takes the inputs and solve times from
//! the agents' `status`, measures plan sizes and latencies, and samples each agent's CPU
//! share and resident memory from `/proc`. It stops at the scenario's duration, or once
//! every robot has stayed within goal tolerance for a second, and stops every child
//! (SIGTERM, then SIGKILL after a grace period) on the way out, on Ctrl-C too. With
//! [`RunOptions::foxglove`] it also serves the live view of [`crate::foxglove_live`] at
//! each tick: true poses, the agents' newest Stage-2 plans and statuses. Every plan it
//! receives goes to `run.mcap` ([`SimResult::plans`]).
//!
//! An omni robot's lateral velocity v_y is not in its agent's `status` (which carries
//! v and ω), so for `model = "omni3"` the recorder also reads the agents' `cmd` payloads
//! ([`proto::OmniCmd`]): a status takes the `vy` of its robot's newest command when that
//! command's (v, ω) are bit for bit the status's, which they are when the command of the
//! same tick arrived first (the agent publishes it just before the status, on the same
//! session and link); otherwise its v_y is recorded as 0. A unicycle run subscribes to
//! no commands.

use std::collections::{BTreeMap, HashMap};
use std::io::{IsTerminal, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::process::{Child, Command};
use tubefleet_proto::{self as proto, keys, Goal, PlanMsg, Pose2, Status, Truth};

use crate::foxglove_live::{self, LiveView, Stage};
use crate::node::{now_unix_us, shutdown_signal};
use crate::scenario::Scenario;
use crate::sim::{SimResult, TickRecord};

#[path = "fleet_run_gateway.rs"]
mod gateway_config;
#[path = "fleet_run_plans.rs"]
mod plans;
#[path = "fleet_run_truth.rs"]
mod truth;
pub use gateway_config::loopback_gateway_config;
use tubefleet_mpc::model::State;
use tubefleet_mpc::FallbackReason;
use tubefleet_mpc::TickStatus;

/// Options of a loopback fleet run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Path of the scenario file (passed to the children).
    pub scenario_path: PathBuf,
    /// Folder holding the `agent` and `gateway` binaries.
    pub bin_dir: PathBuf,
    /// Router endpoint of this process, e.g. `tcp/127.0.0.1:7447` (None: a free port).
    pub listen: Option<String>,
    /// Folder for the children's logs and `pids.json` (the output folder).
    pub out_dir: PathBuf,
    /// Show the live per-robot lines.
    pub live: bool,
    /// Serve the Foxglove live view at this address (None: no live view).
    pub foxglove: Option<SocketAddr>,
}

/// What a loopback run measured beyond the trace.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct NetworkFigures {
    /// Encoded plan sizes seen [bytes]: min, median, max.
    pub plan_bytes: [usize; 3],
    /// Plan latency from publish (sender stamp) to receipt here [ms]: median, p99, max.
    pub plan_latency_ms: [f64; 3],
    /// Per robot: latency of the neighbours' plans from publish (sender stamp) to their
    /// arrival at this robot's agent [ms], median, p99, max over its last 1000 (the
    /// agent's last status).
    pub neighbour_latency_ms: Vec<(u32, [f64; 3])>,
    /// Per robot: agent CPU share of one core [%] (mean over the run) and peak RSS [MiB].
    pub agents: Vec<AgentUsage>,
    /// Per robot: the agent's last counters.
    pub counters: Vec<(u32, proto::Counters)>,
    /// Per robot: true poses received on `truth` per second of the recorded run (the
    /// loopback simulators publish 50 a second by default), what the continuous-time
    /// figures of `summary.json` are measured on.
    pub truth_rate_hz: Vec<(u32, f64)>,
}

/// One agent's resource use.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct AgentUsage {
    /// Robot id.
    pub robot: u32,
    /// Mean CPU share of one core [%].
    pub cpu_percent: f64,
    /// Peak resident memory [MiB].
    pub rss_mib: f64,
}

/// Why a run could not happen.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A binary is missing.
    #[error("{0} not found; build the binaries first: cargo build --workspace --bins")]
    MissingBinary(PathBuf),
    /// A child could not be started.
    #[error("cannot start {what}: {source}")]
    Spawn {
        /// Which child.
        what: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// Output folder.
    #[error("output folder {0}: {1}")]
    Out(PathBuf, std::io::Error),
}

#[derive(Default)]
struct Recorded {
    /// Each robot's newest true pose.
    truth: HashMap<u32, Pose2>,
    /// Every true pose, for the continuous-time figures.
    truth_log: truth::TruthLog,
    status: BTreeMap<(u32, u64), Status>,
    plan_bytes: Vec<usize>,
    plan_latency_us: Vec<u64>,
    goals: HashMap<u32, Pose2>,
    /// Each robot's newest plan.
    plans: HashMap<u32, PlanMsg>,
    /// Every plan, for `run.mcap`.
    plan_log: plans::PlanLog,
    /// Each robot's newest command (omni3 runs only).
    cmds: HashMap<u32, proto::OmniCmd>,
    /// The lateral velocity v_y of each (robot, tick) status whose command was seen
    /// (omni3 runs only; a tick without one recorded v_y = 0).
    lateral: HashMap<(u32, u64), f64>,
}

struct Proc {
    what: String,
    robot: u32,
    child: Child,
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_or(7447, |a| a.port())
}

fn spawn(what: String, robot: u32, cmd: &mut Command, log: &Path) -> Result<Proc, RunError> {
    let file = std::fs::File::create(log).map_err(|e| RunError::Out(log.to_path_buf(), e))?;
    let child = cmd
        .stdout(std::process::Stdio::null())
        .stderr(file)
        .stdin(std::process::Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .map_err(|source| RunError::Spawn {
            what: what.clone(),
            source,
        })?;
    Ok(Proc { what, robot, child })
}

/// Sends SIGTERM to every child, waits up to `grace`, then SIGKILLs what is left.
async fn stop_all(procs: &mut [Proc], grace: Duration) {
    use nix::sys::signal::{kill, Signal};
    use nix::unistd::Pid;
    for p in procs.iter() {
        if let Some(id) = p.child.id() {
            let _ = kill(Pid::from_raw(id as i32), Signal::SIGTERM);
        }
    }
    let deadline = tokio::time::Instant::now() + grace;
    for p in procs.iter_mut() {
        let left = deadline.saturating_duration_since(tokio::time::Instant::now());
        if tokio::time::timeout(left, p.child.wait()).await.is_err() {
            tracing::warn!(what = %p.what, "did not stop on SIGTERM; killing");
            let _ = p.child.kill().await;
        }
    }
}

/// CPU ticks (utime + stime, 1/100 s) and RSS [KiB] of a process.
fn proc_usage(pid: u32) -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse::<u64>().ok())?;
    Some((ticks, rss))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

type Subscribers = Vec<zenoh::pubsub::Subscriber<()>>;

/// The recorder's subscriptions: truth, status, plans (sizes, latency) and goals.
async fn subscribe(
    session: &zenoh::Session,
    s: &Scenario,
    rec: &Arc<Mutex<Recorded>>,
) -> Result<Subscribers, RunError> {
    let fleet = s.name.clone();
    let r = rec.clone();
    let f = fleet.clone();
    let truth = session
        .declare_subscriber(keys::all_truth(&fleet))
        .callback(move |smp| {
            if let (Some(id), Ok(t)) = (
                keys::robot_of(&f, smp.key_expr().as_str()),
                proto::decode::<Truth>(&smp.payload().to_bytes()),
            ) {
                if t.robot == id {
                    if let Ok(mut g) = r.lock() {
                        g.truth.insert(id, t.pose);
                        g.truth_log.push(id, t.stamp_us, t.pose);
                    }
                }
            }
        })
        .await
        .map_err(|e| RunError::Zenoh(e.to_string()))?;
    let r = rec.clone();
    let f = fleet.clone();
    let tag = proto::fleet_tag(&fleet);
    let status = session
        .declare_subscriber(keys::all_status(&fleet))
        .callback(move |smp| {
            if let (Some(id), Ok(st)) = (
                keys::robot_of(&f, smp.key_expr().as_str()),
                proto::decode::<Status>(&smp.payload().to_bytes()),
            ) {
                if st.robot == id && st.fleet == tag {
                    if let Ok(mut g) = r.lock() {
                        let same = |c: &proto::OmniCmd| {
                            c.cmd.v.to_bits() == st.v.to_bits()
                                && c.cmd.omega.to_bits() == st.omega.to_bits()
                        };
                        if let Some(vy) = g.cmds.get(&id).filter(|c| same(c)).map(|c| c.vy) {
                            g.lateral.insert((id, st.k), vy);
                        }
                        g.status.insert((id, st.k), st);
                    }
                }
            }
        })
        .await
        .map_err(|e| RunError::Zenoh(e.to_string()))?;
    let r = rec.clone();
    let plans = session
        .declare_subscriber(keys::all_plans(&fleet))
        .callback(move |smp| {
            let bytes = smp.payload().to_bytes();
            let now = now_unix_us();
            if let Ok(p) = proto::decode::<PlanMsg>(&bytes) {
                if p.fleet == tag {
                    if let Ok(mut g) = r.lock() {
                        g.plan_bytes.push(bytes.len());
                        g.plan_latency_us.push(now.saturating_sub(p.stamp_us));
                        g.plan_log.insert(&p);
                        if g.plans.get(&p.robot).is_none_or(|q| q.k < p.k) {
                            g.plans.insert(p.robot, p);
                        }
                    }
                }
            }
        })
        .await
        .map_err(|e| RunError::Zenoh(e.to_string()))?;
    let r = rec.clone();
    let f = fleet.clone();
    let goals = session
        .declare_subscriber(format!("{}/{}/*/goal", keys::ROOT, fleet))
        .callback(move |smp| {
            if let (Some(id), Ok(g)) = (
                keys::robot_of(&f, smp.key_expr().as_str()),
                proto::decode::<Goal>(&smp.payload().to_bytes()),
            ) {
                if g.robot == id && g.fleet == tag {
                    if let Ok(mut rg) = r.lock() {
                        rg.goals.insert(id, g.pose);
                    }
                }
            }
        })
        .await
        .map_err(|e| RunError::Zenoh(e.to_string()))?;

    let mut subs = vec![truth, status, plans, goals];
    if s.model != crate::scenario::ModelName::Unicycle {
        let r = rec.clone();
        let f = fleet.clone();
        let cmds = session
            .declare_subscriber(format!("{}/{}/*/cmd", keys::ROOT, fleet))
            .callback(move |smp| {
                if let (Some(id), Ok(c)) = (
                    keys::robot_of(&f, smp.key_expr().as_str()),
                    proto::decode::<proto::OmniCmd>(&smp.payload().to_bytes()),
                ) {
                    if c.cmd.robot == id {
                        if let Ok(mut g) = r.lock() {
                            g.cmds.insert(id, c);
                        }
                    }
                }
            })
            .await
            .map_err(|e| RunError::Zenoh(e.to_string()))?;
        subs.push(cmds);
    }
    Ok(subs)
}

/// Runs the scenario as processes and returns what the recorder saw, in the same shape
/// as the lock-step simulator's result (so the same outputs are written).
///
/// # Errors
/// [`RunError`] when a binary is missing, a child cannot start or Zenoh fails.
pub async fn run(s: &Scenario, opts: &RunOptions) -> Result<(SimResult, NetworkFigures), RunError> {
    let agent_bin = opts.bin_dir.join("agent");
    let gateway_bin = opts.bin_dir.join("gateway");
    let loopback_bin = opts.bin_dir.join("loopback");
    for b in [&agent_bin, &gateway_bin, &loopback_bin] {
        if !b.exists() {
            return Err(RunError::MissingBinary(b.clone()));
        }
    }
    let logs = opts.out_dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| RunError::Out(logs.clone(), e))?;
    let endpoint = opts
        .listen
        .clone()
        .unwrap_or_else(|| format!("tcp/127.0.0.1:{}", free_port()));

    // This process: router + recorder.
    let mut zc = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| RunError::Zenoh(e.to_string()))
    };
    set(&mut zc, "mode", "\"router\"")?;
    set(&mut zc, "listen/endpoints", &format!("[\"{endpoint}\"]"))?;
    set(&mut zc, "scouting/multicast/enabled", "false")?;
    let session = zenoh::open(zc)
        .await
        .map_err(|e| RunError::Zenoh(e.to_string()))?;
    let rec = Arc::new(Mutex::new(Recorded::default()));
    let _subs = subscribe(&session, s, &rec).await?;
    let mut view = LiveView::start_or_warn(s, opts.foxglove).await;

    // Children. Tick 0 is far enough ahead for every process to start and connect.
    let startup_ms = 4000 + 400 * s.robots.len() as u64;
    let epoch_ms = now_unix_us() / 1000 + startup_ms;
    let mut procs: Vec<Proc> = Vec::new();
    let spawned = spawn_children(
        s,
        opts,
        &endpoint,
        epoch_ms,
        &agent_bin,
        &gateway_bin,
        &loopback_bin,
        &mut procs,
    );
    if let Err(e) = spawned {
        stop_all(&mut procs, Duration::from_secs(2)).await;
        return Err(e);
    }
    let pids: BTreeMap<String, u32> = procs
        .iter()
        .filter_map(|p| {
            p.child
                .id()
                .map(|id| (format!("{}-{}", p.what, p.robot), id))
        })
        .collect();
    let pids_path = opts.out_dir.join("pids.json");
    std::fs::write(
        &pids_path,
        serde_json::to_string_pretty(&pids).unwrap_or_default(),
    )
    .map_err(|e| RunError::Out(pids_path.clone(), e))?;
    let agent_pids: Vec<(u32, u32)> = procs
        .iter()
        .filter(|p| p.what == "agent")
        .filter_map(|p| p.child.id().map(|id| (p.robot, id)))
        .collect();
    let out = record_loop(
        s,
        &rec,
        epoch_ms * 1000,
        0,
        &agent_pids,
        opts.live,
        view.as_mut(),
    )
    .await;
    stop_all(&mut procs, Duration::from_secs(3)).await;
    if let Some(v) = view {
        v.stop().await;
    }
    let _ = session.close().await;
    out
}

/// Records an already running fleet (on any hosts) from this Zenoh session: the
/// recorder of `fleet run` without the children. Ticks follow the agents' default
/// shared clock (multiples of dt since the UNIX epoch); recording starts at the next
/// tick and lasts the scenario's duration or until every robot has arrived. With
/// `foxglove`, it serves the live view there as `fleet run` does.
///
/// # Errors
/// [`RunError::Zenoh`] when the session cannot be opened.
pub async fn record(
    s: &Scenario,
    zcfg: zenoh::Config,
    live: bool,
    foxglove: Option<SocketAddr>,
) -> Result<(SimResult, NetworkFigures), RunError> {
    let session = zenoh::open(zcfg)
        .await
        .map_err(|e| RunError::Zenoh(e.to_string()))?;
    let rec = Arc::new(Mutex::new(Recorded::default()));
    let _subs = subscribe(&session, s, &rec).await?;
    let mut view = LiveView::start_or_warn(s, foxglove).await;
    let dt_us = (s.dt * 1e6).round() as u64;
    let k0 = now_unix_us().div_ceil(dt_us) + 1;
    let out = record_loop(s, &rec, 0, k0, &[], live, view.as_mut()).await;
    if let Some(v) = view {
        v.stop().await;
    }
    let _ = session.close().await;
    out
}

/// The record of robot `robot` at recorded tick `k` (of period `dt`): its true pose `x`,
/// the inputs, solve times, outcome and neighbours of its agent's status `st` for that
/// tick (none: zero input, NaN solve times), with the lateral velocity `vy` of that
/// tick's command.
fn tick_record(k: u64, dt: f64, robot: u32, x: State, st: Option<&Status>, vy: f64) -> TickRecord {
    TickRecord {
        k,
        t: k as f64 * dt,
        robot,
        x,
        u: st.map_or([0.0; 3], |st| [st.v, st.omega, vy]),
        stage1_ms: st.map_or(f64::NAN, |st| f64::from(st.stage1_ms)),
        stage2_ms: st.map_or(f64::NAN, |st| f64::from(st.stage2_ms)),
        status: match st {
            Some(st) if st.fallback => TickStatus::Fallback(
                FallbackReason::from_code(st.fallback_reason).unwrap_or(FallbackReason::Unreported),
            ),
            _ => TickStatus::Solved,
        },
        coupled: st.map_or(0, |st| usize::from(st.neighbours)),
    }
}

/// One tick of the live view: the scene (with the goals robots were sent), the true
/// poses, each agent's newest status (ticks counted from `k0`, with the lateral velocity
/// in `lateral` of an omni robot) and Stage-2 plan.
#[allow(clippy::too_many_arguments)]
fn live_frame(
    view: &mut LiveView,
    s: &Scenario,
    k0: u64,
    snap: &HashMap<u32, Pose2>,
    goals: &HashMap<u32, Pose2>,
    latest: &HashMap<u32, Status>,
    lateral: &HashMap<u32, f64>,
    plans: &HashMap<u32, PlanMsg>,
) {
    let ns = foxglove_live::now_ns();
    let goals: Vec<(u32, [f64; 3])> = goals
        .iter()
        .map(|(id, p)| (*id, [p.x, p.y, p.theta]))
        .collect();
    view.scene(ns, &goals);
    let poses: Vec<(u32, [f64; 3])> = s
        .robots
        .iter()
        .filter_map(|r| snap.get(&r.id).map(|p| (r.id, [p.x, p.y, p.theta])))
        .collect();
    view.poses(ns, &poses);
    for r in &s.robots {
        if let Some(st) = latest.get(&r.id) {
            let p = snap.get(&r.id).copied().unwrap_or(st.pose);
            let vy = lateral.get(&r.id).copied().unwrap_or(0.0);
            view.tick(
                ns,
                &tick_record(
                    st.k.saturating_sub(k0),
                    s.dt,
                    r.id,
                    truth::pose(p),
                    Some(st),
                    vy,
                ),
            );
        }
        if let Some(plan) = plans.get(&r.id) {
            view.plan(ns, r.id, plan.k, &plan.states(), Stage::Two);
        }
    }
}

/// What a tick of the recorder reads: true poses, goals sent, each robot's newest status
/// and (for the live view) that status's lateral velocity and the newest plan.
type Snapshot = (
    HashMap<u32, Pose2>,
    HashMap<u32, Pose2>,
    HashMap<u32, Status>,
    HashMap<u32, f64>,
    HashMap<u32, PlanMsg>,
);

async fn record_loop(
    s: &Scenario,
    rec: &Arc<Mutex<Recorded>>,
    epoch_us: u64,
    k0: u64,
    agent_pids: &[(u32, u32)],
    live: bool,
    mut view: Option<&mut LiveView>,
) -> Result<(SimResult, NetworkFigures), RunError> {
    // Record.
    let dt_us = (s.dt * 1e6).round() as u64;
    let ticks = s.ticks() as u64;
    let mut truth_at: Vec<HashMap<u32, Pose2>> = Vec::new();
    let mut cpu: HashMap<u32, (u64, u64, f64)> = HashMap::new(); // robot → (first ticks, last ticks, peak rss KiB)
    let tty = std::io::stderr().is_terminal();
    let mut drawn = 0usize;
    let mut stop = Box::pin(shutdown_signal());
    let mut interrupted = false;
    let mut settled = 0u64;
    let t_first = now_unix_us();
    for k in 0..=ticks {
        let at = epoch_us + (k0 + k) * dt_us;
        let wait = at.saturating_sub(now_unix_us());
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_micros(wait)) => {}
            _ = &mut stop => { interrupted = true; break; }
        }
        let (snap, goals, latest, lateral, plans): Snapshot = match rec.lock() {
            Ok(g) => {
                // Each robot's newest status (the map is ordered by (robot, tick)).
                let latest = s
                    .robots
                    .iter()
                    .filter_map(|r| {
                        g.status
                            .range((r.id, 0)..=(r.id, u64::MAX))
                            .next_back()
                            .map(|(_, st)| (r.id, *st))
                    })
                    .collect::<HashMap<u32, Status>>();
                let (lateral, plans) = if view.is_some() {
                    let lateral = latest
                        .iter()
                        .filter_map(|(id, st)| g.lateral.get(&(*id, st.k)).map(|vy| (*id, *vy)))
                        .collect();
                    (lateral, g.plans.clone())
                } else {
                    (HashMap::new(), HashMap::new())
                };
                (g.truth.clone(), g.goals.clone(), latest, lateral, plans)
            }
            Err(_) => break,
        };
        if let Some(v) = view.as_deref_mut() {
            live_frame(v, s, k0, &snap, &goals, &latest, &lateral, &plans);
        }
        for (robot, pid) in agent_pids {
            if let Some((t, rss)) = proc_usage(*pid) {
                let e = cpu.entry(*robot).or_insert((t, t, 0.0));
                e.1 = t;
                e.2 = e.2.max(rss as f64);
            }
        }
        let all_in = s.robots.iter().all(|r| {
            let g = goals
                .get(&r.id)
                .map_or([r.goal[0], r.goal[1]], |p| [p.x, p.y]);
            snap.get(&r.id)
                .is_some_and(|p| (p.x - g[0]).hypot(p.y - g[1]) <= s.goal_tolerance)
        });
        truth_at.push(snap.clone());
        if live {
            let mut lines = Vec::new();
            lines.push(format!("t = {:5.1} s", k as f64 * s.dt));
            for r in &s.robots {
                let g = goals
                    .get(&r.id)
                    .map_or([r.goal[0], r.goal[1]], |p| [p.x, p.y]);
                let d = snap
                    .get(&r.id)
                    .map_or(f64::NAN, |p| (p.x - g[0]).hypot(p.y - g[1]));
                let st = latest.get(&r.id);
                lines.push(format!(
                    "  robot {:>3}: {:6.3} m to goal | solve {:6.2} ms | {} neighbours{}",
                    r.id,
                    d,
                    st.map_or(f64::NAN, |s| f64::from(s.stage1_ms + s.stage2_ms)),
                    st.map_or(0, |s| s.neighbours),
                    if d <= s.goal_tolerance {
                        " | arrived"
                    } else {
                        ""
                    }
                ));
            }
            let mut err = std::io::stderr().lock();
            if tty && drawn > 0 {
                let _ = write!(err, "\x1b[{drawn}A");
            }
            if tty || k % 5 == 0 {
                for l in &lines {
                    let _ = writeln!(err, "\x1b[2K{l}");
                }
                drawn = lines.len();
            }
        }
        settled = if all_in { settled + 1 } else { 0 };
        if settled > (1.0 / s.dt).round() as u64 {
            break;
        }
    }
    let wall_s = (now_unix_us() - t_first) as f64 / 1e6;
    tokio::time::sleep(Duration::from_millis(300)).await;
    if interrupted {
        eprintln!("fleet run: interrupted; every child stopped");
    }

    // Assemble records as the simulator does.
    let g = rec
        .lock()
        .map_err(|_| RunError::Zenoh("recorder poisoned".into()))?;
    let mut sc = s.clone();
    for r in sc.robots.iter_mut() {
        if let Some(p) = g.goals.get(&r.id) {
            r.goal = [p.x, p.y, p.theta];
        }
    }
    let n_rec = truth_at.len().saturating_sub(1);
    sc.duration = n_rec as f64 * s.dt;
    let ids: Vec<u32> = s.robots.iter().map(|r| r.id).collect();
    let mut stream = g
        .truth_log
        .stream(&ids, epoch_us + k0 * dt_us, dt_us, n_rec as u64);
    let mut poses = truth::tick_poses(&mut stream, &ids, &truth_at);
    let final_states = poses.pop().unwrap_or_default();
    let mut records = Vec::new();
    for (k, at) in poses.into_iter().enumerate() {
        for (id, x) in at {
            let st = g.status.get(&(id, k0 + k as u64));
            let vy = g.lateral.get(&(id, k0 + k as u64)).copied().unwrap_or(0.0);
            records.push(tick_record(k as u64, s.dt, id, x, st, vy));
        }
    }
    let mut sizes = g.plan_bytes.clone();
    sizes.sort_unstable();
    let mut lat: Vec<f64> = g.plan_latency_us.iter().map(|&u| u as f64 / 1e3).collect();
    lat.sort_by(f64::total_cmp);
    let mut counters = Vec::new();
    let mut neighbour_latency_ms = Vec::new();
    for r in &s.robots {
        if let Some(st) = g.status.range((r.id, 0)..=(r.id, u64::MAX)).next_back() {
            counters.push((r.id, st.1.counters));
            let us = st.1.plan_latency_us;
            neighbour_latency_ms.push((r.id, us.map(|u| f64::from(u) / 1e3)));
        }
    }
    let agents = s
        .robots
        .iter()
        .filter_map(|r| {
            cpu.get(&r.id).map(|(a, b, rss)| AgentUsage {
                robot: r.id,
                cpu_percent: (b - a) as f64 / 100.0 / wall_s.max(1e-3) * 100.0,
                rss_mib: rss / 1024.0,
            })
        })
        .collect();
    let figures = NetworkFigures {
        plan_bytes: [
            sizes.first().copied().unwrap_or(0),
            sizes.get(sizes.len() / 2).copied().unwrap_or(0),
            sizes.last().copied().unwrap_or(0),
        ],
        plan_latency_ms: [
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            lat.last().copied().unwrap_or(f64::NAN),
        ],
        neighbour_latency_ms,
        agents,
        counters,
        truth_rate_hz: stream.rate_hz.clone(),
    };
    Ok((
        SimResult {
            scenario: sc,
            records,
            final_states,
            warm_starts: Vec::new(),
            plans: g.plan_log.samples(k0, n_rec as u64, &ids),
            truth: Some(stream),
        },
        figures,
    ))
}

#[allow(clippy::too_many_arguments)]
fn spawn_children(
    s: &Scenario,
    opts: &RunOptions,
    endpoint: &str,
    epoch_ms: u64,
    agent_bin: &Path,
    gateway_bin: &Path,
    loopback_bin: &Path,
    procs: &mut Vec<Proc>,
) -> Result<(), RunError> {
    let logs = opts.out_dir.join("logs");
    let common = |c: &mut Command| {
        c.arg("--mode")
            .arg("peer")
            .arg("--connect")
            .arg(endpoint)
            .arg("--no-multicast-scouting")
            .env(
                "RUST_LOG",
                std::env::var("RUST_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()),
            );
    };
    for r in &s.robots {
        let pty = opts.out_dir.join(format!("robot-{}.pty", r.id));
        let cfg_path = opts.out_dir.join(format!("gateway-{}.toml", r.id));
        std::fs::write(&cfg_path, loopback_gateway_config(s, r, &pty))
            .map_err(|e| RunError::Out(cfg_path.clone(), e))?;
        let mut l = Command::new(loopback_bin);
        l.arg("--config").arg(&cfg_path).arg("--link").arg(&pty);
        common(&mut l);
        procs.push(spawn(
            "loopback".into(),
            r.id,
            &mut l,
            &logs.join(format!("loopback-{}.log", r.id)),
        )?);
        let mut g = Command::new(gateway_bin);
        g.arg("--config").arg(&cfg_path);
        common(&mut g);
        procs.push(spawn(
            "gateway".into(),
            r.id,
            &mut g,
            &logs.join(format!("gateway-{}.log", r.id)),
        )?);
        let mut a = Command::new(agent_bin);
        a.arg("--scenario")
            .arg(&opts.scenario_path)
            .arg("--id")
            .arg(r.id.to_string())
            .arg("--epoch-unix-ms")
            .arg(epoch_ms.to_string())
            // The loopback simulator's true pose stands in for the lab's motion capture,
            // as in the paper's experiments; odometry alone drifts with the disturbance.
            .arg("--pose-source")
            .arg("truth");
        common(&mut a);
        procs.push(spawn(
            "agent".into(),
            r.id,
            &mut a,
            &logs.join(format!("agent-{}.log", r.id)),
        )?);
    }
    Ok(())
}
