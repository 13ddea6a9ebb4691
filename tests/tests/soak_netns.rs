//! The soak (not CI; `deploy/soak.sh` runs it): the paper fleet on network namespaces as in
//! `deploy_netns.rs`, one host per robot with 20 % of its incoming packets dropped, for an
//! hour; an operator-recorder host (`tf-probe soak`, its own link spared, like a motion
//! capture system on its own network) changes every goal every 30 s, and every 10 minutes
//! one agent is killed (SIGKILL) and restarted by its supervisor, the robots in turn.
//!
//! It prints a table: each process's resident memory at the start, every 5 minutes and at
//! the end; the sampled safety minima overall and per 5 minutes; per robot the goals sent
//! and reached, restarts and lost episodes. It fails on a safety violation, a robot lost at
//! the end, or a kill the supervisor did not restart.
//!
//! Environment: `TF_SOAK_MINUTES` (60), `TF_SOAK_KILL_EVERY_MIN` (10), `TF_SOAK_LOSS` (20 %),
//! `TF_SOAK_GOAL_PERIOD_S` (30), `TF_SOAK_RSS_EVERY_MIN` (5).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use tubefleet_agent::scenario::Scenario;
use tubefleet_tests::netns_fleet::{
    cpu_s, fleet_lan, link_robot_bins, now_ms, probe, rss_kb, start_fleet, zenoh_config, Install,
    RobotProcs,
};
use tubefleet_tests::{tmp_scratch, tools, workspace};

fn env_f64(key: &str, default: f64) -> f64 {
    match std::env::var(key) {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("{key}={v}: not a number")),
        Err(_) => default,
    }
}

fn fnum(v: &serde_json::Value) -> String {
    v.as_f64().map_or("-".into(), |x| format!("{x:.3}"))
}

/// One sample: minutes after tick 0, then per process its RSS [kB] and CPU time so far
/// [s] (None: not running).
type RssRow = (f64, BTreeMap<String, (Option<u64>, Option<f64>)>);

fn sample_rss(robots: &[RobotProcs], recorder: u32, t_min: f64) -> RssRow {
    let of = |pid: Option<u32>| (pid.and_then(rss_kb), pid.and_then(cpu_s));
    let mut m = BTreeMap::new();
    for r in robots {
        m.insert(format!("gateway-{}", r.id), of(Some(r.gateway.pid())));
        m.insert(format!("agent-{}", r.id), of(r.agent.pid()));
    }
    m.insert("recorder".into(), of(Some(recorder)));
    (t_min, m)
}

#[test]
#[ignore = "an hour by default; deploy/soak.sh runs it"]
fn netns_soak_with_loss_goal_changes_and_agent_restarts() {
    if !tools::require(&[tools::netns_usable(), tools::tool("nft", "nftables")]) {
        return;
    }
    let minutes = env_f64("TF_SOAK_MINUTES", 60.0);
    let kill_every = env_f64("TF_SOAK_KILL_EVERY_MIN", 10.0);
    let loss = env_f64("TF_SOAK_LOSS", 20.0) as u32;
    let goal_period = env_f64("TF_SOAK_GOAL_PERIOD_S", 30.0);
    let rss_every = env_f64("TF_SOAK_RSS_EVERY_MIN", 5.0);
    assert!(
        minutes > 0.0 && kill_every > 0.0 && rss_every > 0.0 && loss < 100,
        "soak settings out of range"
    );
    let root = workspace();
    let scenario_path = root.join("deploy/scenarios/paper-sim.toml");
    let s = Scenario::from_file(&scenario_path).expect("scenario");
    let n = s.robots.len();
    let dir = tmp_scratch("soak-netns");
    eprintln!("soak: logs in {}", dir.display());
    let bin = link_robot_bins(&dir);
    let zsrc = zenoh_config(
        &root.join("deploy/zenoh/peer-multicast.json5"),
        &dir,
        "zenoh.json5",
    );
    let lan = fleet_lan(n, 1, Some(loss));
    let epoch_ms = now_ms() + 7000;
    let install = Install {
        dir: &dir,
        bin: &bin,
        scenario_path: &scenario_path,
        zenoh: &zsrc,
        tls: None,
        epoch_ms,
    };
    let robots = start_fleet(&install, &s, &lan);
    let report_path = dir.join("soak.json");
    let duration_s = minutes * 60.0;
    let mut recorder = probe(
        Path::new(env!("CARGO_BIN_EXE_tf-probe")),
        "recorder",
        &lan.hosts[n].ns,
        &dir,
        vec![
            "soak".into(),
            "--scenario".into(),
            scenario_path.display().to_string(),
            "--epoch-unix-ms".into(),
            epoch_ms.to_string(),
            "--duration-s".into(),
            duration_s.to_string(),
            "--goal-period-s".into(),
            goal_period.to_string(),
            "--window-s".into(),
            (rss_every * 60.0).to_string(),
            "--out".into(),
            report_path.display().to_string(),
            "--zenoh-config".into(),
            zsrc.display().to_string(),
        ],
    );

    // The schedule, in minutes after tick 0: RSS at 10 s, every `rss_every` and just
    // before the end; a kill every `kill_every`.
    let at_ms = |min: f64| epoch_ms + (min * 60_000.0) as u64;
    let mut rss_times: Vec<f64> = vec![10.0 / 60.0];
    let mut t = rss_every;
    while t < minutes - 0.1 {
        rss_times.push(t);
        t += rss_every;
    }
    rss_times.push(minutes - 5.0 / 60.0);
    let mut kills: Vec<(f64, usize)> = Vec::new();
    let mut t = kill_every;
    while t < minutes - 0.5 {
        kills.push((t, kills.len() % n));
        t += kill_every;
    }
    let mut rss: Vec<RssRow> = Vec::new();
    let mut killed: Vec<(f64, u32)> = Vec::new();
    let (mut ri, mut ki) = (0, 0);
    while ri < rss_times.len() {
        let now = now_ms();
        if now >= at_ms(rss_times[ri]) {
            let row = sample_rss(&robots, recorder.pid(), rss_times[ri]);
            eprintln!("soak: {:.1} min: RSS {:?}", row.0, row.1);
            rss.push(row);
            ri += 1;
        }
        if ki < kills.len() && now >= at_ms(kills[ki].0) {
            let r = &robots[kills[ki].1];
            let ok = r.agent.crash();
            eprintln!(
                "soak: {:.1} min: killed agent {} (SIGKILL): {ok}",
                kills[ki].0, r.id
            );
            if ok {
                killed.push((kills[ki].0, r.id));
            }
            ki += 1;
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    let st = recorder.wait_timeout(Duration::from_secs(60));
    let restarts: BTreeMap<u32, u32> = robots.iter().map(|r| (r.id, r.agent.restarts())).collect();
    let dropped: Vec<Option<u64>> = lan.hosts[..n].iter().map(|h| lan.dropped(h)).collect();
    drop(robots);
    drop(lan);
    assert!(
        st.is_some_and(|s| s.success()),
        "the soak recorder failed (see {})",
        dir.join("recorder.log").display()
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report_path).expect("soak report"))
            .expect("json");

    let table = table(
        &r,
        &rss,
        &killed,
        &restarts,
        &dropped,
        minutes,
        loss,
        goal_period,
        kill_every,
    );
    println!("{table}");
    std::fs::write(dir.join("soak-table.txt"), &table).expect("write table");

    let violations = r["violations_count"].as_u64().unwrap_or(u64::MAX);
    assert_eq!(violations, 0, "violations: {}", r["violations"]);
    for (id, rr) in r["robots"].as_object().expect("robots") {
        assert_eq!(
            rr["lost_at_end"].as_bool(),
            Some(false),
            "robot {id} was lost at the end: {rr}"
        );
        let k = killed.iter().filter(|(_, r)| r.to_string() == *id).count() as u32;
        assert_eq!(
            restarts.get(&id.parse().unwrap_or(0)).copied(),
            Some(k),
            "robot {id}: {k} kills but other restarts"
        );
    }
}

/// The soak's summary table.
#[allow(clippy::too_many_arguments)]
fn table(
    r: &serde_json::Value,
    rss: &[RssRow],
    killed: &[(f64, u32)],
    restarts: &BTreeMap<u32, u32>,
    dropped: &[Option<u64>],
    minutes: f64,
    loss: u32,
    goal_period: f64,
    kill_every: f64,
) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "SOAK {minutes} min, {} robots, {loss} % loss on the robots' hosts (packets dropped per host {dropped:?}), goals changed every {goal_period} s, an agent killed every {kill_every} min (at {killed:?} [min, robot])",
        restarts.len()
    );
    let _ = write!(o, "\nRSS [MB]      ");
    for (t, _) in rss {
        let _ = write!(o, "{:>8}", format!("{t:.1}m"));
    }
    let _ = writeln!(o);
    if let Some((_, first)) = rss.first() {
        for name in first.keys() {
            let _ = write!(o, "{name:<14}");
            for (_, row) in rss {
                let v = row
                    .get(name)
                    .and_then(|(kb, _)| *kb)
                    .map_or("-".into(), |kb| format!("{:.1}", kb as f64 / 1024.0));
                let _ = write!(o, "{v:>8}");
            }
            let _ = writeln!(o);
        }
    }
    if let Some((t, last)) = rss.last() {
        let cpu: Vec<String> = last
            .iter()
            .map(|(name, (_, c))| format!("{name} {}", c.map_or("-".into(), |c| format!("{c:.0}"))))
            .collect();
        let _ = writeln!(
            o,
            "CPU time [s] by {t:.1} min (an agent's since its last start): {}",
            cpu.join(", ")
        );
    }
    let _ = writeln!(
        o,
        "(a sample at a kill's minute is taken just before it; later ones are the new process)\n\nSafety ({}):\n  min robot-robot {} m (g_min 0.25) {}\n  min robot-obstacle {} m (d_safe 0.05) {}\n  workspace excursion {}; violations {}; samples with every robot {}",
        r["minima_kind"].as_str().unwrap_or("?"),
        fnum(&r["min_pairwise_distance"]),
        r["closest"],
        fnum(&r["min_obstacle_clearance"]),
        r["nearest_obstacle"],
        fnum(&r["max_workspace_excursion"]),
        r["violations_count"],
        r["grid_points_all_robots"],
    );
    let _ = writeln!(
        o,
        "  per window: from [min]  min pair [m]  min clearance [m]"
    );
    for w in r["windows"].as_array().into_iter().flatten() {
        let _ = writeln!(
            o,
            "  {:>16.1}  {:>12}  {:>17}",
            w["from_s"].as_f64().unwrap_or(0.0) / 60.0,
            fnum(&w["min_pairwise_distance"]),
            fnum(&w["min_obstacle_clearance"])
        );
    }
    let _ = writeln!(
        o,
        "\n{:<6}{:>11}{:>9}{:>28}{:>28}{:>24}{:>15}{:>13}",
        "robot",
        "goals sent",
        "reached",
        "reach time median/max [s]",
        "restarts supervisor/seen",
        "longest status gap [s]",
        "lost episodes",
        "lost at end"
    );
    for (id, rr) in r["robots"].as_object().into_iter().flatten() {
        let q = &rr["reach_time_s"];
        let _ = writeln!(
            o,
            "{id:<6}{:>11}{:>9}{:>28}{:>28}{:>24}{:>15}{:>13}",
            rr["goals_sent"].to_string(),
            rr["goals_reached"].to_string(),
            format!("{}/{}", fnum(&q["median"]), fnum(&q["max"])),
            format!(
                "{}/{}",
                restarts.get(&id.parse().unwrap_or(0)).copied().unwrap_or(0),
                rr["restarts_seen"]
            ),
            fnum(&rr["longest_status_gap_s"]),
            rr["lost_episodes"].to_string(),
            rr["lost_at_end"].to_string(),
        );
    }
    o
}
