//! A fleet on a [`Lan`](crate::netns::Lan), one robot per host, set up as on real robots:
//! each robot installed by `deploy/install.sh --dest` into a folder standing for its `/`,
//! its gateway (with the loopback simulator) and agent started with the command lines of
//! the systemd units in `deploy/systemd`, the agent under a `Restart=on-failure`
//! supervisor. Used by the deployment tests (`deploy_netns.rs`) and the soak
//! (`soak_netns.rs`, `deploy/soak.sh`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use tubefleet_agent::scenario::{RobotSpec, Scenario};

use crate::netns::{Host, Lan, Proc, Spec, Supervised};
use crate::{bins, tools, unit, workspace};

/// Wall clock [UNIX ms] (0 before 1970).
pub fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// Links the robot binaries (`agent`, `gateway`) into `<dir>/bin`, its path (what
/// `install.sh --bin-dir` takes). The debug build is fine: the dev profile optimises.
pub fn link_robot_bins(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).expect("bin dir");
    for b in ["agent", "gateway"] {
        let src = bins::robot_bin(b);
        assert!(src.exists(), "{} missing", src.display());
        let _ = std::fs::remove_file(bin.join(b));
        std::os::unix::fs::symlink(&src, bin.join(b)).expect("symlink");
    }
    bin
}

/// The shipped gateway configuration for the loopback simulator: the body starts at the
/// robot's start pose, with the scenario's velocity bounds and disturbance (a seed per
/// robot), as `fleet run` sets up its loopback robots; no acceleration limits (the
/// controller's model has none).
pub fn gateway_config(dir: &Path, s: &Scenario, id: u32, start: [f64; 3]) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join("deploy/config/gateway.toml"))
        .expect("gateway.toml");
    let mut out = String::new();
    let mut section = String::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('[') {
            section = t.to_string();
        }
        let key = t.split('=').next().unwrap_or("").trim();
        let bounds = match section.as_str() {
            "[limits.linear]" => s.v_bounds,
            _ => s.omega_bounds,
        };
        let new = match (section.as_str(), key) {
            (_, "min_acceleration" | "max_acceleration") => continue,
            ("[limits.linear]" | "[limits.angular]", "min_velocity") => {
                format!("min_velocity = {:?}", bounds[0])
            }
            ("[limits.linear]" | "[limits.angular]", "max_velocity") => {
                format!("max_velocity = {:?}", bounds[1])
            }
            ("[loopback]", "start") => format!("start = {:?}", start),
            // As in `fleet run`: velocity-controlled motors (10 ms time constant).
            ("[loopback]", "wheel_time_constant") => "wheel_time_constant = 0.01".to_string(),
            ("[loopback]", "seed") => format!("seed = {}", s.seed * 1000 + u64::from(id)),
            ("[loopback]", "dt") => format!("dt = {:?}", s.dt),
            ("[loopback]", "disturbance") => format!("disturbance = {:?}", s.disturbance),
            _ => line.to_string(),
        };
        out.push_str(&new);
        out.push('\n');
    }
    assert!(
        out.contains("start = ["),
        "deploy/config/gateway.toml has no loopback start"
    );
    let p = dir.join(format!("gateway-{id}.toml"));
    std::fs::write(&p, out).expect("write gateway config");
    p
}

/// A shipped Zenoh configuration with the multicast interface set to the LAN's.
pub fn zenoh_config(src: &Path, dir: &Path, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(src).expect("zenoh config");
    let text = text.replace("interface: \"wlan0\"", "interface: \"eth0\"");
    assert!(
        text.contains("interface: \"eth0\""),
        "{} names no wlan0",
        src.display()
    );
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write zenoh config");
    p
}

/// The mTLS configuration for a holder of `<cert_dir>/<cn>.pem` and `.key`.
pub fn tls_config_for(mtls: &Path, ca: &Path, cert_dir: &Path, cn: &str, out: &Path) -> PathBuf {
    let text = std::fs::read_to_string(mtls).expect("zenoh-mtls.json5");
    let text = text
        .replace("/etc/tubefleet/tls/ca.pem", &ca.display().to_string())
        .replace(
            "/etc/tubefleet/tls/robot.pem",
            &cert_dir.join(format!("{cn}.pem")).display().to_string(),
        )
        .replace(
            "/etc/tubefleet/tls/robot.key",
            &cert_dir.join(format!("{cn}.key")).display().to_string(),
        );
    std::fs::write(out, text).expect("write");
    out.to_path_buf()
}

/// Starts `program` (a `tf-probe`) as `name` on namespace `ns`, logging to
/// `<dir>/<name>.log`.
pub fn probe(program: &Path, name: &str, ns: &str, dir: &Path, args: Vec<String>) -> Proc {
    Proc::start(Spec {
        name: name.into(),
        ns: ns.into(),
        program: program.into(),
        args,
        env: vec![],
        log: dir.join(format!("{name}.log")),
    })
    .expect("tf-probe")
}

/// Where a robot is installed and what it runs with.
#[derive(Debug, Clone, Copy)]
pub struct Install<'a> {
    /// The run's folder: the robot's `/` is `<dir>/robot-<id>`, logs `<dir>/<name>.log`.
    pub dir: &'a Path,
    /// Folder with the `agent` and `gateway` binaries ([`link_robot_bins`]).
    pub bin: &'a Path,
    /// The scenario file every robot gets.
    pub scenario_path: &'a Path,
    /// The Zenoh configuration every robot gets.
    pub zenoh: &'a Path,
    /// The fleet's TLS folder (`make-certs.sh` output), for an mTLS fleet.
    pub tls: Option<&'a Path>,
    /// Tick 0 of the fleet's clock [UNIX ms].
    pub epoch_ms: u64,
}

/// One robot's running processes.
#[derive(Debug)]
pub struct RobotProcs {
    /// Robot id.
    pub id: u32,
    /// Its gateway (stopped on drop).
    pub gateway: Proc,
    /// Its agent, restarted on failure like the unit (stopped on drop).
    pub agent: Supervised,
}

/// Installs robot `r` of `s` as `deploy/install.sh` would and starts its gateway, then
/// its agent, on `host` with the units' command lines. The agent takes its pose from
/// the loopback's ground truth (a motion-capture stand-in, as in the paper's
/// experiments and `fleet run`: odometry alone drifts with the disturbance, and the
/// safety figures are measured on the true pose).
pub fn start_robot(at: &Install<'_>, s: &Scenario, r: &RobotSpec, host: &Host) -> RobotProcs {
    let root = workspace();
    let dir = at.dir;
    let dest = dir.join(format!("robot-{}", r.id));
    let gcfg = gateway_config(dir, s, r.id, r.start);
    let mut c = Command::new(root.join("deploy/install.sh"));
    c.arg("--dest")
        .arg(&dest)
        .arg("--bin-dir")
        .arg(at.bin)
        .arg("--scenario")
        .arg(at.scenario_path)
        .arg("--gateway-config")
        .arg(&gcfg)
        .arg("--zenoh-config")
        .arg(at.zenoh);
    if let Some(tls) = at.tls {
        c.arg("--tls-dir").arg(tls);
    }
    c.arg(format!("robot-{}.lan", r.id)).arg(r.id.to_string());
    tools::run_ok(&mut c);
    let units = dest.join("etc/systemd/system");
    let id = r.id.to_string();
    let g = unit::command(
        &units.join("tubefleet-gateway@.service"),
        &id,
        &[("GATEWAY_ARGS", "--loopback")],
    )
    .expect("gateway unit");
    let epoch = format!("--epoch-unix-ms {} --pose-source truth", at.epoch_ms);
    let a = unit::command(
        &units.join("tubefleet-agent@.service"),
        &id,
        &[("AGENT_ARGS", &epoch)],
    )
    .expect("agent unit");
    assert_eq!(a.restart, "on-failure");
    let spec = |name: String, u: &unit::UnitCommand| Spec {
        log: dir.join(format!("{name}.log")),
        name,
        ns: host.ns.clone(),
        program: u.program.clone(),
        args: u.args.clone(),
        // The unit's RUST_LOG; `TF_NETNS_RUST_LOG` replaces it (e.g.
        // `info,tubefleet_agent=debug` logs every tick of every agent).
        env: u
            .env
            .iter()
            .filter(|(k, _)| k.as_str() == "RUST_LOG")
            .map(|(k, v)| {
                let v = std::env::var("TF_NETNS_RUST_LOG").unwrap_or(v.clone());
                (k.clone(), v)
            })
            .collect(),
    };
    let gateway = Proc::start(spec(format!("gateway-{id}"), &g)).expect("gateway");
    let agent = Supervised::start(
        spec(format!("agent-{id}"), &a),
        Duration::from_secs_f64(a.restart_sec),
    );
    RobotProcs {
        id: r.id,
        gateway,
        agent,
    }
}

/// The fleet's LAN: `robots` hosts for the robots, then `extra` more, the first of them
/// (host `robots`) the recorder. With `loss_percent`, the robots' hosts drop that share of
/// the packets arriving from the LAN, except the recorder's: it stands for a motion
/// capture system on its own wired network, and the safety figures are only as good as
/// its samples (with loss on its link too, it once got 90 of robot 4's ~950 truth
/// samples in CI and could not tell whether robot 4 kept its distance).
pub fn fleet_lan(robots: usize, extra: usize, loss_percent: Option<u32>) -> Lan {
    assert!(extra >= 1, "the fleet's LAN needs a recorder host");
    let lan = Lan::new(robots + extra).expect("namespaces");
    if let Some(p) = loss_percent {
        let recorder = lan.hosts[robots].ip.as_str();
        for h in &lan.hosts[..robots] {
            lan.set_loss(h, p, &[recorder]).expect("nft");
        }
    }
    lan
}

/// Starts every robot of `s` ([`start_robot`]), robot `i` on host `i` of `lan`.
pub fn start_fleet(at: &Install<'_>, s: &Scenario, lan: &Lan) -> Vec<RobotProcs> {
    s.robots
        .iter()
        .zip(&lan.hosts)
        .map(|(r, host)| start_robot(at, s, r, host))
        .collect()
}

/// Resident set size of process `pid` [kB] (`VmRSS` in `/proc/<pid>/status`); None
/// when it is gone.
pub fn rss_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// CPU time process `pid` has used, user and system [s] (`/proc/<pid>/stat`, in the
/// kernel's USER_HZ of 100 ticks a second); None when it is gone.
pub fn cpu_s(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces, in parentheses): the 14th
    // and 15th of the line are utime and stime.
    let rest = &s[s.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok());
    Some((ticks(11)? + ticks(12)?) as f64 / 100.0)
}
