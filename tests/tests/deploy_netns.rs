//! Multi-host deployment tests: one network namespace per robot on a shared bridge (a
//! Wi-Fi LAN stand-in), each running the robot's gateway (with the loopback simulator)
//! and agent as the systemd units in `deploy/systemd` would, installed by
//! `deploy/install.sh --dest`; peers find each other by multicast scouting on the
//! bridge. A recorder on its own host (`tf-probe record`) samples ground truth. The mTLS
//! run adds intruders, an impostor with a robot's valid certificate, and the operator's
//! fleet e-stop (`tf-probe estop`, checked in `netns_estop`).
//!
//! Run as root; in CI (`CI` set) a missing tool fails the test, elsewhere it skips.
//! The runs are serialised (one fleet at a time on a 2-core machine).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use tubefleet_agent::scenario::Scenario;
use tubefleet_tests::netns::Proc;
use tubefleet_tests::netns_fleet::{
    self, fleet_lan, link_robot_bins, now_ms, start_fleet, tls_config_for, zenoh_config, Install,
};
use tubefleet_tests::{tmp_scratch, tools, workspace};

mod netns_estop;

const PROBE: &str = env!("CARGO_BIN_EXE_tf-probe");

fn requirements() -> bool {
    tools::require(&[
        tools::netns_usable(),
        tools::tool("nft", "nftables"),
        tools::tool("openssl", "openssl"),
        tools::tool("python3", "python3"),
    ])
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Security {
    /// Plain TCP, multicast scouting (deploy/zenoh/peer-multicast.json5).
    Open,
    /// mTLS + access control (make-certs.sh output), with intruders.
    MtlsWithIntruders,
}

#[derive(Debug, Clone)]
struct Opts {
    name: &'static str,
    loss_percent: Option<u32>,
    security: Security,
    /// Kill this robot's agent (SIGKILL) this long after tick 0.
    crash: Option<(u32, f64)>,
    /// mTLS: the operator engages the fleet e-stop this long after tick 0 and releases
    /// it [`ESTOP_HOLD_S`] later (`tf-probe estop`, report "operator-estop").
    estop_at: Option<f64>,
    max_s: f64,
}

/// How long the operator holds the e-stop before releasing it [s].
const ESTOP_HOLD_S: f64 = 2.0;

struct Outcome {
    report: serde_json::Value,
    dir: PathBuf,
    intruders: Vec<(String, serde_json::Value)>,
    restarts: Vec<(u32, u32)>,
    dropped: Vec<Option<u64>>,
    /// Probes (intruders, operator) that did not finish in time.
    hung: Vec<String>,
}

fn probe(name: &str, ns: &str, dir: &Path, args: Vec<String>) -> Proc {
    netns_fleet::probe(Path::new(PROBE), name, ns, dir, args)
}

fn run_fleet(o: &Opts) -> Outcome {
    let root = workspace();
    let scenario_path = root.join("deploy/scenarios/paper-sim.toml");
    let scen = scenario_path.display().to_string();
    let s = Scenario::from_file(&scenario_path).expect("scenario");
    let n = s.robots.len();
    let dir = tmp_scratch(o.name);
    eprintln!("{}: logs in {}", o.name, dir.display());

    let bin = link_robot_bins(&dir);

    // Zenoh configuration and, with mTLS, the fleet's certificates.
    let tls = dir.join("tls");
    let zsrc = match o.security {
        Security::Open => zenoh_config(
            &root.join("deploy/zenoh/peer-multicast.json5"),
            &dir,
            "zenoh.json5",
        ),
        Security::MtlsWithIntruders => {
            let mut c = Command::new(root.join("deploy/zenoh/make-certs.sh"));
            c.arg(&tls);
            for r in &s.robots {
                c.arg(r.id.to_string());
            }
            c.args([
                "--operator",
                "test",
                "--observer",
                "recorder",
                "--observer",
                "snoop",
                "--interface",
                "eth0",
            ]);
            tools::run_ok(&mut c);
            tls.join("zenoh-mtls.json5")
        }
    };

    // Hosts: the robots, the recorder, then (mTLS) three intruders, an operator and an
    // impostor.
    let extra = if o.security == Security::MtlsWithIntruders {
        6
    } else {
        1
    };
    let lan = fleet_lan(n, extra, o.loss_percent);

    // Install every robot as deploy/install.sh would, into a folder standing for its /,
    // and start its gateway, then its agent, with the units' command lines.
    let epoch_ms = now_ms() + 7000;
    let install = Install {
        dir: &dir,
        bin: &bin,
        scenario_path: &scenario_path,
        zenoh: &zsrc,
        tls: (o.security == Security::MtlsWithIntruders).then_some(tls.as_path()),
        epoch_ms,
    };
    let robots = start_fleet(&install, &s, &lan);

    // Recorder.
    let rec_cfg = match o.security {
        Security::Open => zsrc.clone(),
        Security::MtlsWithIntruders => tls_config_for(
            &zsrc,
            &tls.join("ca.pem"),
            &tls,
            "observer-recorder",
            &dir.join("zenoh-recorder.json5"),
        ),
    };
    let report_path = dir.join("report.json");
    let mut recorder = probe(
        "recorder",
        &lan.hosts[n].ns,
        &dir,
        vec![
            "record".into(),
            "--scenario".into(),
            scen.clone(),
            "--epoch-unix-ms".into(),
            epoch_ms.to_string(),
            "--max-s".into(),
            o.max_s.to_string(),
            "--out".into(),
            report_path.display().to_string(),
            "--zenoh-config".into(),
            rec_cfg.display().to_string(),
        ],
    );

    // Intruders (mTLS): they send every robot a goal in a far corner, and plans of a
    // fake robot 99 and of a spoofed robot 1, both standing on robot 1's goal.
    let mut intruders = Vec::new();
    if o.security == Security::MtlsWithIntruders {
        // Certificates from another CA, claiming to be robot 1.
        let rogue = dir.join("rogue");
        tools::run_ok(
            Command::new(root.join("deploy/zenoh/make-certs.sh"))
                .arg(&rogue)
                .args(["1", "--interface", "eth0"]),
        );
        let rogue_cfg = tls_config_for(
            &rogue.join("zenoh-mtls.json5"),
            &rogue.join("ca.pem"),
            &rogue,
            "robot-1",
            &dir.join("zenoh-rogue.json5"),
        );
        // A fleet certificate, but an observer's name.
        let snoop_cfg = tls_config_for(
            &zsrc,
            &tls.join("ca.pem"),
            &tls,
            "observer-snoop",
            &dir.join("zenoh-snoop.json5"),
        );
        // No TLS at all.
        let plain_cfg = zenoh_config(
            &root.join("deploy/zenoh/peer-multicast.json5"),
            &dir,
            "zenoh-plain.json5",
        );
        let g1 = s.robots[0].goal;
        let wait_s = (epoch_ms.saturating_sub(now_ms())) as f64 / 1e3;
        // `tf-probe inject` as `name` on host `host` with Zenoh configuration `cfg`, for
        // `duration_s`, with `extra` arguments; its report goes to `<name>.json`.
        let inject = |name: &str, host: usize, cfg: &Path, duration_s: f64, extra: Vec<String>| {
            let out = dir.join(format!("{name}.json"));
            let mut args: Vec<String> = vec![
                "inject".into(),
                "--scenario".into(),
                scen.clone(),
                "--duration-s".into(),
                duration_s.to_string(),
                "--out".into(),
                out.display().to_string(),
                "--zenoh-config".into(),
                cfg.display().to_string(),
            ];
            args.extend(extra);
            let p = probe(name, &lan.hosts[host].ns, &dir, args);
            (name.to_string(), out, p)
        };
        let attacks = [
            ("rogue-ca", rogue_cfg),
            ("fleet-ca-observer", snoop_cfg),
            ("plain-tcp", plain_cfg),
        ];
        for (k, (name, cfg)) in attacks.into_iter().enumerate() {
            intruders.push(inject(
                name,
                n + 1 + k,
                &cfg,
                wait_s + 12.0,
                vec![
                    "--goal".into(),
                    "2.3,-0.3".into(),
                    "--fake-plan".into(),
                    format!("{},{}", g1[0], g1[1]),
                ],
            ));
        }
        // An operator (fleet certificate, operator name) sends the last robot a goal,
        // its own scenario goal (the run is unchanged), which its agent must take.
        let op_cfg = tls_config_for(
            &zsrc,
            &tls.join("ca.pem"),
            &tls,
            "operator-test",
            &dir.join("zenoh-operator.json5"),
        );
        let last = s.robots[n - 1];
        intruders.push(inject(
            "operator",
            n + 4,
            &op_cfg,
            wait_s + 4.0,
            vec![
                "--goal".into(),
                format!("{},{}", last.goal[0], last.goal[1]),
                "--goal-robot".into(),
                last.id.to_string(),
            ],
        ));
        // An impostor: robot 2's valid certificate on another host, speaking for robot 3
        // (plans and truth standing on robot 1's goal, spin commands, a goal in a far
        // corner) and, under its own key, plans that claim to be robot 3's.
        let imp_cfg = tls_config_for(
            &zsrc,
            &tls.join("ca.pem"),
            &tls,
            &format!("robot-{}", s.robots[1].id),
            &dir.join("zenoh-impostor.json5"),
        );
        intruders.push(inject(
            "impostor",
            n + 5,
            &imp_cfg,
            wait_s + 12.0,
            vec![
                "--goal".into(),
                "2.3,-0.3".into(),
                "--goal-robot".into(),
                s.robots[2].id.to_string(),
                "--impersonate".into(),
                s.robots[2].id.to_string(),
                "--own-id".into(),
                s.robots[1].id.to_string(),
                "--at".into(),
                format!("{},{}", g1[0], g1[1]),
                "--estop".into(),
            ],
        ));
        // The operator's fleet e-stop, from the operator's host.
        if let Some(at) = o.estop_at {
            let out = dir.join("operator-estop.json");
            let args = vec![
                "estop".into(),
                "--scenario".into(),
                scen.clone(),
                "--epoch-unix-ms".into(),
                epoch_ms.to_string(),
                "--engage-at-s".into(),
                at.to_string(),
                "--hold-s".into(),
                ESTOP_HOLD_S.to_string(),
                "--watch-s".into(),
                "3".into(),
                "--out".into(),
                out.display().to_string(),
                "--zenoh-config".into(),
                op_cfg.display().to_string(),
            ];
            let p = probe("operator-estop", &lan.hosts[n + 4].ns, &dir, args);
            intruders.push(("operator-estop".to_string(), out, p));
        }
    }

    // Crash an agent.
    if let Some((robot, at)) = o.crash {
        let when = epoch_ms + (at * 1000.0) as u64;
        while now_ms() < when {
            std::thread::sleep(Duration::from_millis(20));
        }
        let sup = &robots.iter().find(|r| r.id == robot).expect("robot").agent;
        assert!(sup.crash(), "agent {robot} was not running at {at} s");
        eprintln!("{}: killed agent {robot} (SIGKILL) at t = {at} s", o.name);
    }

    let budget = Duration::from_secs_f64(o.max_s + 15.0);
    let st = recorder.wait_timeout(budget);
    assert!(
        st.is_some_and(|s| s.success()),
        "recorder did not finish (see {})",
        dir.join("recorder.log").display()
    );
    let mut intr = Vec::new();
    let mut hung = Vec::new();
    for (name, out, mut p) in intruders {
        let st = p.wait_timeout(Duration::from_secs(30));
        if !st.is_some_and(|s| s.success()) {
            eprintln!("{name} did not finish (see its log in {})", dir.display());
            hung.push(name);
            continue;
        }
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).expect("intruder report"))
                .expect("json");
        intr.push((name, v));
    }
    let dropped = lan.hosts[..n].iter().map(|h| lan.dropped(h)).collect();
    let restarts = robots.iter().map(|r| (r.id, r.agent.restarts())).collect();
    drop(robots);
    drop(lan);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report_path).expect("report"))
            .expect("json");
    eprintln!(
        "{}: {}",
        o.name,
        serde_json::to_string_pretty(&report).unwrap_or_default()
    );
    Outcome {
        report,
        dir,
        intruders: intr,
        restarts,
        dropped,
        hung,
    }
}

fn assert_arrived_safely(name: &str, out: &Outcome) {
    let r = &out.report;
    let v = r["violations"].as_array().expect("violations");
    if !v.is_empty() || r["all_arrived"].as_bool() != Some(true) {
        print_agent_tails(out);
    }
    assert!(
        v.is_empty(),
        "{name}: violations {v:?} (logs in {})",
        out.dir.display()
    );
    assert!(
        r["all_arrived"].as_bool() == Some(true),
        "{name}: not every robot arrived: {r} (logs in {})",
        out.dir.display()
    );
    assert!(
        r["grid_points_all_robots"].as_u64().unwrap_or(0) > 100,
        "{name}: too few samples with every robot's truth: {} (logs in {})",
        coverage(out),
        out.dir.display()
    );
    assert!(
        watched(r),
        "{name}: the recorder lost sight of a robot: {} (logs in {})",
        coverage(out),
        out.dir.display()
    );
}

/// On a failure, the last lines of the agent log of every robot that did not arrive (or
/// of all of them), so that CI's output says what the controller did: the logs
/// themselves stay on the machine that ran the test.
fn print_agent_tails(out: &Outcome) {
    let robots = out.report["robots"]
        .as_object()
        .cloned()
        .unwrap_or_default();
    let stuck: Vec<&String> = robots
        .iter()
        .filter(|(_, r)| r["arrival_s"].is_null())
        .map(|(id, _)| id)
        .collect();
    let ids: Vec<&String> = if stuck.is_empty() {
        robots.keys().collect()
    } else {
        stuck
    };
    for id in ids {
        let path = out.dir.join(format!("agent-{id}.log"));
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        let tail = &lines[lines.len().saturating_sub(25)..];
        println!(
            "--- {} (last {} of {} lines)",
            path.display(),
            tail.len(),
            lines.len()
        );
        for l in tail {
            println!("{l}");
        }
    }
}

/// Whether the recorder watched every robot (see the comment inside).
fn watched(r: &serde_json::Value) -> bool {
    // The safety checks are only as good as the recorder's view: every robot watched
    // from tick 0 on, never unseen for more than 0.5 s longer than the others (the
    // truth comes at 50 Hz; the longest gap here was 63 ms in 12 runs; in a CI run the
    // recorder had 90 of one robot's ~950 samples and the other checks passed). A gap
    // that every robot shares is the recorder's host, or the whole machine, standing
    // still (a clean-clone run froze every process here for 2.7 s at once), not a
    // robot out of sight.
    let per_robot = |key: &str| -> Vec<f64> {
        r["robots"]
            .as_object()
            .map(|m| m.values().map(|v| fnum(&v[key])).collect())
            .unwrap_or_default()
    };
    let within = |v: &[f64]| {
        let least = v.iter().copied().fold(f64::INFINITY, f64::min);
        !v.is_empty() && v.iter().all(|x| *x <= least + 0.5)
    };
    // And to the end: the last samples within 0.5 s of each other.
    let last = per_robot("last_sample_s");
    let latest = last.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    within(&per_robot("first_sample_s"))
        && within(&per_robot("max_sample_gap_s"))
        && last.iter().all(|x| *x >= latest - 0.5)
}

/// Per robot: truth samples the recorder got, its first one and the longest gap [s].
fn coverage(out: &Outcome) -> String {
    out.report["robots"]
        .as_object()
        .map(|m| {
            m.iter()
                .map(|(id, r)| {
                    format!(
                        "{id}: {} samples, first {:.2} s, longest gap {:.2} s",
                        r["samples"],
                        fnum(&r["first_sample_s"]),
                        fnum(&r["max_sample_gap_s"])
                    )
                })
                .collect::<Vec<_>>()
                .join("; ")
        })
        .unwrap_or_default()
}

/// Prints a figure and appends it to target/tmp/deploy-figures.txt.
fn figure(line: String) {
    use std::io::Write;
    eprintln!("FIGURE {line}");
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("deploy-figures.txt"))
    {
        let _ = writeln!(f, "{} {line}", now_ms() / 1000);
    }
}

fn fnum(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn arrivals(out: &Outcome) -> String {
    out.report["robots"]
        .as_object()
        .map(|m| {
            m.iter()
                .map(|(id, r)| format!("{id}: {:.2}", fnum(&r["arrival_s"])))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default()
}

#[test]
fn netns_fleet_arrives_over_multicast_scouting() {
    let _one = tubefleet_tests::one_fleet_at_a_time();
    if !requirements() {
        return;
    }
    let t = Instant::now();
    let out = run_fleet(&Opts {
        name: "netns-multicast",
        loss_percent: None,
        security: Security::Open,
        crash: None,
        estop_at: None,
        max_s: 30.0,
    });
    figure(format!(
        "netns multicast: fleet arrival {:.2} s (per robot {}), min pair {:.3} m, min clearance {:.3} m, test {:.1} s",
        fnum(&out.report["fleet_arrival_s"]),
        arrivals(&out),
        fnum(&out.report["min_pairwise_distance"]),
        fnum(&out.report["min_obstacle_clearance"]),
        t.elapsed().as_secs_f64()
    ));
    assert_arrived_safely("multicast", &out);
}

#[test]
fn netns_fleet_arrives_with_20_percent_packet_loss() {
    let _one = tubefleet_tests::one_fleet_at_a_time();
    if !requirements() {
        return;
    }
    let t = Instant::now();
    let out = run_fleet(&Opts {
        name: "netns-lossy",
        loss_percent: Some(20),
        security: Security::Open,
        crash: None,
        estop_at: None,
        // Fleet arrival took 8.3–27.8 s in 13 runs here (holding the course while a
        // plan is missing costs time); the limit is for a fleet that does not arrive.
        max_s: 60.0,
    });
    assert!(
        out.dropped.iter().all(|d| d.is_some_and(|n| n > 0)),
        "nft dropped nothing on some robot's host: {:?}",
        out.dropped
    );
    let late: Vec<u64> = out.report["robots"]
        .as_object()
        .map(|m| {
            m.values()
                .map(|r| r["counters"]["late_plans"].as_u64().unwrap_or(0))
                .collect()
        })
        .unwrap_or_default();
    figure(format!(
        "netns 20% loss: fleet arrival {:.2} s (per robot {}), min pair {:.3} m, min clearance {:.3} m, packets dropped per robot host {:?}, late plans per robot {late:?}, truth seen {}, test {:.1} s",
        fnum(&out.report["fleet_arrival_s"]),
        arrivals(&out),
        fnum(&out.report["min_pairwise_distance"]),
        fnum(&out.report["min_obstacle_clearance"]),
        out.dropped,
        coverage(&out),
        t.elapsed().as_secs_f64()
    ));
    assert_arrived_safely("20 % loss", &out);
}

#[test]
fn netns_mtls_keeps_out_hosts_without_a_fleet_certificate() {
    let _one = tubefleet_tests::one_fleet_at_a_time();
    if !requirements() {
        return;
    }
    let t = Instant::now();
    let opts = Opts {
        name: "netns-mtls",
        loss_percent: None,
        security: Security::MtlsWithIntruders,
        crash: None,
        estop_at: Some(3.0),
        max_s: 30.0,
    };
    let out = run_fleet(&opts);
    // Every robot joined the TLS mesh by tick 0, the recorder heard it throughout, and no
    // probe's session hung; once, never a second try (deploy/zenoh/mtls-joins.sh starts
    // the same fleet many times; docs/measurements.md has its figures).
    let missing = not_joined(&out);
    assert!(
        missing.is_empty(),
        "not every robot joined the TLS mesh by tick 0: {missing:?} (logs in {})",
        out.dir.display()
    );
    assert!(
        watched(&out.report),
        "the recorder lost sight of a robot: {}",
        coverage(&out)
    );
    assert!(
        out.hung.is_empty(),
        "{:?} did not finish (logs in {})",
        out.hung,
        out.dir.display()
    );
    let robots = out.report["robots"].as_object().expect("robots");
    let last = robots
        .keys()
        .max_by_key(|k| k.parse::<u32>().unwrap_or(0))
        .cloned()
        .expect("robot");
    for (id, r) in robots {
        let taken = r["counters"]["goals_taken"].as_u64().expect("counters");
        if *id == last {
            assert!(
                taken >= 1,
                "robot {id}: the operator's goal was not taken: {r}"
            );
        } else {
            assert_eq!(taken, 0, "robot {id} took an intruder's goal: {r}");
        }
        let nb = r["max_neighbours"].as_u64().unwrap_or(0);
        assert!(
            nb < robots.len() as u64,
            "robot {id} coupled to {nb} neighbours: a fake robot got in"
        );
    }
    for (name, v) in &out.intruders {
        match name.as_str() {
            "rogue-ca" | "plain-tcp" => {
                assert_eq!(
                    v["max_peers"].as_u64(),
                    Some(0),
                    "{name} opened a link: {v}"
                );
                assert_eq!(
                    v["received_fleet_samples"].as_u64(),
                    Some(0),
                    "{name} saw fleet traffic: {v}"
                );
            }
            // A fleet certificate with an observer's name may listen, not publish.
            "fleet-ca-observer" => assert!(
                v["received_fleet_samples"].as_u64().unwrap_or(0) > 0,
                "{name} should be able to listen: {v}"
            ),
            "operator" => assert!(
                v["max_peers"].as_u64().unwrap_or(0) > 0,
                "the operator had no link: {v}"
            ),
            // A valid certificate: it has links and hears the fleet, and it sent every
            // kind of forgery. What became of them is asserted below.
            "impostor" => {
                assert!(
                    v["max_peers"].as_u64().unwrap_or(0) > 0
                        && v["received_fleet_samples"].as_u64().unwrap_or(0) > 0,
                    "the impostor had no link: {v}"
                );
                for kind in [
                    "victim_plan",
                    "victim_cmd",
                    "victim_truth",
                    "own_key_claims_victim",
                    "estop",
                ] {
                    assert!(
                        v["forged"][kind].as_u64().unwrap_or(0) > 0,
                        "the impostor sent no {kind}: {v}"
                    );
                }
            }
            _ => {}
        }
    }
    // The impostor's plans under its own key reached every other agent (access control
    // lets robot 2 publish there) and each refused and counted them as spoofed (robot
    // 2's own agent skips its own key). Those under robot 3's keys never arrived: robot 3
    // took no goal (above), and it and robot 1 arrived (below) although the forged
    // robot 3 stood on robot 1's goal and was told to spin.
    let own = out
        .intruders
        .iter()
        .find(|(n, _)| n == "impostor")
        .and_then(|(_, v)| v["own_id"].as_u64())
        .expect("impostor report with its own id");
    for (id, r) in robots.iter().filter(|(id, _)| **id != own.to_string()) {
        let spoofed = r["counters"]["spoofed"].as_u64().unwrap_or(0);
        assert!(
            spoofed > 0,
            "robot {id} counted none of the impostor's plans as spoofed: {r}"
        );
    }
    // Fleet members still work, and no intruder's goal or plan was acted on: every
    // robot reached its scenario goal (the intruders' goal is elsewhere, and their fake
    // robot stands on robot 1's goal).
    assert_arrived_safely("mTLS", &out);
    // The operator's e-stop stopped every robot, the impostor's none.
    let ids: Vec<String> = robots.keys().cloned().collect();
    let estop = out
        .intruders
        .iter()
        .find(|(n, _)| n == "operator-estop")
        .map(|(_, v)| v)
        .expect("the operator's e-stop report");
    figure(netns_estop::assert_estop(
        estop,
        &out.report,
        &ids,
        &out.dir.display().to_string(),
    ));
    figure(format!(
        "netns mTLS: fleet arrival {:.2} s (per robot {}), intruders {:?}, test {:.1} s",
        fnum(&out.report["fleet_arrival_s"]),
        arrivals(&out),
        out.intruders
            .iter()
            .map(|(n, v)| format!(
                "{n}: peers {} seen {}",
                v["max_peers"], v["received_fleet_samples"]
            ))
            .collect::<Vec<_>>(),
        t.elapsed().as_secs_f64()
    ));
}

#[test]
fn netns_restarted_agent_rejoins_and_arrives() {
    let _one = tubefleet_tests::one_fleet_at_a_time();
    if !requirements() {
        return;
    }
    let t = Instant::now();
    let out = run_fleet(&Opts {
        name: "netns-restart",
        loss_percent: None,
        security: Security::Open,
        crash: Some((2, 2.5)),
        estop_at: None,
        max_s: 30.0,
    });
    assert_eq!(
        out.restarts.iter().find(|(id, _)| *id == 2).map(|r| r.1),
        Some(1),
        "restarts: {:?}",
        out.restarts
    );
    let r2 = &out.report["robots"]["2"];
    assert!(
        r2["restarts_seen"].as_u64().unwrap_or(0) >= 1,
        "the recorder saw no gap in robot 2's status: {r2}"
    );
    assert!(
        r2["arrival_s"].as_f64().is_some(),
        "robot 2 did not reach its goal after the restart: {r2}"
    );
    assert_arrived_safely("restart", &out);
    figure(format!(
        "netns restart: robot 2's agent killed at 2.5 s, restarted 1 s later; robot 2 arrival {:.2} s, fleet arrival {:.2} s (per robot {}), test {:.1} s",
        fnum(&r2["arrival_s"]),
        fnum(&out.report["fleet_arrival_s"]),
        arrivals(&out),
        t.elapsed().as_secs_f64()
    ));
}

/// Whether every robot of `out` had joined the mesh by tick 0: the recorder (an observer
/// on its own host) hears its gateway's truth from the first 0.5 s after tick 0 on and its
/// agent's status, and its agent heard every other robot. Empty when all joined, else
/// what was missing, per robot.
fn not_joined(out: &Outcome) -> Vec<String> {
    let Some(robots) = out.report["robots"].as_object() else {
        return vec!["no report".into()];
    };
    let others = robots.len().saturating_sub(1) as u64;
    let mut missing = Vec::new();
    for (id, r) in robots {
        let first = r["first_sample_s"].as_f64();
        if !first.is_some_and(|t| t <= 0.5) {
            missing.push(format!("robot {id}: gateway first heard at {first:?} s"));
        }
        if r["counters"].is_null() {
            missing.push(format!("robot {id}: no agent status"));
        }
        let nb = r["max_neighbours"].as_u64().unwrap_or(0);
        if nb < others {
            missing.push(format!(
                "robot {id}: its agent heard {nb} of {others} robots"
            ));
        }
    }
    missing
}

/// Fleet starts in a row over mTLS, intruders included (`TF_MTLS_STARTS`, default 50):
/// every robot must have joined by tick 0 each time. Prints a line per start. About 25 s a
/// start; run by `deploy/zenoh/mtls-joins.sh`.
#[test]
#[ignore = "50 fleet starts, about 20 minutes; deploy/zenoh/mtls-joins.sh runs it"]
fn netns_mtls_fleet_starts_join_every_robot() {
    let _one = tubefleet_tests::one_fleet_at_a_time();
    if !requirements() {
        return;
    }
    let starts: u32 = std::env::var("TF_MTLS_STARTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    let opts = Opts {
        name: "netns-mtls-joins",
        loss_percent: None,
        security: Security::MtlsWithIntruders,
        crash: None,
        estop_at: None,
        max_s: 2.0,
    };
    let mut failed = Vec::new();
    for i in 1..=starts {
        let out = run_fleet(&opts);
        let missing = not_joined(&out);
        eprintln!(
            "mtls-joins: start {i}/{starts}: {}",
            if missing.is_empty() {
                "every robot joined".to_string()
            } else {
                format!(
                    "NOT JOINED: {} (logs {})",
                    missing.join("; "),
                    out.dir.display()
                )
            }
        );
        if !missing.is_empty() {
            // Keep this start's logs: the next start reuses the folder.
            let keep = out
                .dir
                .with_file_name(format!("netns-mtls-joins-failed-{i}"));
            let _ = std::fs::remove_dir_all(&keep);
            let _ = std::fs::rename(&out.dir, &keep);
            failed.push((i, missing));
        }
    }
    eprintln!(
        "mtls-joins: {} of {starts} starts with every robot joined",
        starts - failed.len() as u32
    );
    assert!(
        failed.is_empty(),
        "starts where a robot did not join: {failed:?}"
    );
}
