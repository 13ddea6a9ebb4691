//! Hosts as Linux network namespaces on one Ethernet bridge, like robots on one Wi-Fi
//! LAN. The bridge lives in a namespace of its own, so the machine's own interfaces
//! never see the test traffic. Each host has `lo` and `eth0` (10.77.0.<n>/24) with a
//! route for multicast. Everything is removed on drop (processes killed first), and
//! leftovers of a test process that died are removed when the next [`Lan`] is made.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn run(args: &[&str]) -> Result<(), String> {
    let out = Command::new(args[0])
        .args(&args[1..])
        .output()
        .map_err(|e| format!("{}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

fn list_netns() -> Vec<String> {
    Command::new("ip")
        .args(["netns", "list"])
        .output()
        .map(|o| {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .filter_map(|l| l.split_whitespace().next().map(str::to_string))
                .collect()
        })
        .unwrap_or_default()
}

fn kill_netns_pids(ns: &str) {
    if let Ok(o) = Command::new("ip").args(["netns", "pids", ns]).output() {
        for pid in String::from_utf8_lossy(&o.stdout).split_whitespace() {
            if let Ok(p) = pid.parse::<i32>() {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(p),
                    nix::sys::signal::Signal::SIGKILL,
                );
            }
        }
    }
}

/// Removes namespaces `tf<pid>-…` of test processes that are gone.
fn remove_stale() {
    for ns in list_netns() {
        let Some(rest) = ns.strip_prefix("tf") else {
            continue;
        };
        let Some((pid, _)) = rest.split_once('-') else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        if !Path::new(&format!("/proc/{pid}")).exists() {
            kill_netns_pids(&ns);
            let _ = run(&["ip", "netns", "del", &ns]);
        }
    }
}

/// One host of a [`Lan`].
#[derive(Debug, Clone)]
pub struct Host {
    /// Namespace name.
    pub ns: String,
    /// Address on the LAN.
    pub ip: String,
    /// LAN interface inside the namespace.
    pub iface: String,
}

/// Hosts on a bridge.
#[derive(Debug)]
pub struct Lan {
    switch: String,
    /// The hosts, in order (addresses 10.77.0.1, .2, …).
    pub hosts: Vec<Host>,
}

static LANS: AtomicU32 = AtomicU32::new(0);

impl Lan {
    /// Makes `n` hosts on a fresh bridge.
    ///
    /// # Errors
    /// The `ip` command that failed.
    pub fn new(n: usize) -> Result<Self, String> {
        remove_stale();
        let pid = std::process::id();
        let c = LANS.fetch_add(1, Ordering::SeqCst);
        let switch = format!("tf{pid}-{c}-sw");
        run(&["ip", "netns", "add", &switch])?;
        let mut lan = Lan {
            switch: switch.clone(),
            hosts: Vec::new(),
        };
        let sw = |a: &[&str]| {
            let mut v = vec!["ip", "netns", "exec", switch.as_str()];
            v.extend_from_slice(a);
            run(&v)
        };
        sw(&[
            "ip",
            "link",
            "add",
            "br0",
            "type",
            "bridge",
            "mcast_snooping",
            "0",
        ])?;
        sw(&["ip", "link", "set", "br0", "up"])?;
        for i in 1..=n {
            let ns = format!("tf{pid}-{c}-h{i}");
            run(&["ip", "netns", "add", &ns])?;
            let ip = format!("10.77.0.{i}");
            let host = Host {
                ns: ns.clone(),
                ip: ip.clone(),
                iface: "eth0".into(),
            };
            lan.hosts.push(host);
            // The veth's switch end is made in the switch namespace directly.
            let port = format!("p{i}");
            sw(&[
                "ip", "link", "add", &port, "type", "veth", "peer", "name", "eth0", "netns", &ns,
            ])?;
            sw(&["ip", "link", "set", &port, "master", "br0", "up"])?;
            let h = |a: &[&str]| {
                let mut v = vec!["ip", "netns", "exec", ns.as_str()];
                v.extend_from_slice(a);
                run(&v)
            };
            h(&["ip", "link", "set", "lo", "up"])?;
            h(&["ip", "addr", "add", &format!("{ip}/24"), "dev", "eth0"])?;
            h(&["ip", "link", "set", "eth0", "up"])?;
            h(&["ip", "route", "add", "224.0.0.0/4", "dev", "eth0"])?;
        }
        Ok(lan)
    }

    /// Drops `percent` % of the packets arriving at `host` from the LAN, at random
    /// (`nft … numgen random mod 100 < percent drop`), except those from the addresses
    /// in `spared`. Traffic on `lo` is spared too: a robot's agent and gateway share a
    /// computer.
    ///
    /// # Errors
    /// The `nft` command that failed.
    pub fn set_loss(&self, host: &Host, percent: u32, spared: &[&str]) -> Result<(), String> {
        let ns = host.ns.as_str();
        let nft = |rule: &str| run(&["ip", "netns", "exec", ns, "nft", rule]);
        nft("add table inet tubefleet_loss")?;
        nft("add chain inet tubefleet_loss input { type filter hook input priority -100; policy accept; }")?;
        let from = if spared.is_empty() {
            String::new()
        } else {
            format!("ip saddr != {{ {} }} ", spared.join(", "))
        };
        nft(&format!(
            "add rule inet tubefleet_loss input iifname \"{}\" {from}numgen random mod 100 < {percent} counter drop",
            host.iface
        ))?;
        Ok(())
    }

    /// Packets `set_loss` dropped at `host` so far.
    pub fn dropped(&self, host: &Host) -> Option<u64> {
        let o = Command::new("ip")
            .args([
                "netns",
                "exec",
                &host.ns,
                "nft",
                "list",
                "table",
                "inet",
                "tubefleet_loss",
            ])
            .output()
            .ok()?;
        let text = String::from_utf8_lossy(&o.stdout);
        let i = text.find("packets ")?;
        text[i + 8..].split_whitespace().next()?.parse().ok()
    }
}

impl Drop for Lan {
    fn drop(&mut self) {
        for h in &self.hosts {
            kill_netns_pids(&h.ns);
        }
        std::thread::sleep(Duration::from_millis(100));
        for h in &self.hosts {
            let _ = run(&["ip", "netns", "del", &h.ns]);
        }
        kill_netns_pids(&self.switch);
        let _ = run(&["ip", "netns", "del", &self.switch]);
    }
}

/// What to run in a namespace.
#[derive(Debug, Clone)]
pub struct Spec {
    /// Short name for logs.
    pub name: String,
    /// Namespace.
    pub ns: String,
    /// Program.
    pub program: PathBuf,
    /// Arguments.
    pub args: Vec<String>,
    /// Extra environment.
    pub env: Vec<(String, String)>,
    /// Log file (stdout and stderr, appended).
    pub log: PathBuf,
}

impl Spec {
    fn spawn(&self) -> Result<Child, String> {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .map_err(|e| format!("{}: {e}", self.log.display()))?;
        let err = log.try_clone().map_err(|e| e.to_string())?;
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns])
            .arg(&self.program)
            .args(&self.args)
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(err);
        for (k, v) in &self.env {
            c.env(k, v);
        }
        c.spawn()
            .map_err(|e| format!("cannot start {}: {e}", self.name))
    }
}

fn stop_child(child: &mut Child, grace: Duration) {
    if let Ok(Some(_)) = child.try_wait() {
        return;
    }
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    let end = Instant::now() + grace;
    while Instant::now() < end {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// A process in a namespace, stopped (SIGTERM, then SIGKILL) on drop.
#[derive(Debug)]
pub struct Proc {
    /// Its spec.
    pub spec: Spec,
    child: Child,
}

impl Proc {
    /// Starts it.
    ///
    /// # Errors
    /// When it cannot be started.
    pub fn start(spec: Spec) -> Result<Self, String> {
        let child = spec.spawn()?;
        Ok(Proc { spec, child })
    }

    /// Waits up to `timeout` for it to exit; its exit code (None: still running or
    /// killed by a signal).
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let end = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Its process id (`ip netns exec` execs the program, so this is the program's).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        stop_child(&mut self.child, Duration::from_secs(2));
    }
}

/// A process kept running like systemd's `Restart=on-failure`: when it exits with a
/// failure or dies of a signal other than SIGTERM/SIGINT, it is started again after
/// `restart_sec`. Stopped on drop.
#[derive(Debug)]
pub struct Supervised {
    stop: Arc<AtomicBool>,
    pid: Arc<Mutex<Option<u32>>>,
    restarts: Arc<AtomicU32>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Supervised {
    /// Starts `spec` under supervision.
    pub fn start(spec: Spec, restart_sec: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let pid = Arc::new(Mutex::new(None));
        let restarts = Arc::new(AtomicU32::new(0));
        let (s, p, r) = (stop.clone(), pid.clone(), restarts.clone());
        let thread = std::thread::spawn(move || {
            let mut first = true;
            while !s.load(Ordering::SeqCst) {
                let mut child = match spec.spawn() {
                    Ok(c) => c,
                    Err(_) => return,
                };
                if !first {
                    r.fetch_add(1, Ordering::SeqCst);
                }
                first = false;
                if let Ok(mut g) = p.lock() {
                    *g = Some(child.id());
                }
                let status = loop {
                    if s.load(Ordering::SeqCst) {
                        stop_child(&mut child, Duration::from_secs(2));
                        return;
                    }
                    if let Ok(Some(st)) = child.try_wait() {
                        break st;
                    }
                    std::thread::sleep(Duration::from_millis(20));
                };
                if let Ok(mut g) = p.lock() {
                    *g = None;
                }
                use std::os::unix::process::ExitStatusExt;
                let clean = status.success() || matches!(status.signal(), Some(15) | Some(2));
                if clean {
                    return;
                }
                let until = Instant::now() + restart_sec;
                while Instant::now() < until {
                    if s.load(Ordering::SeqCst) {
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
        });
        Supervised {
            stop,
            pid,
            restarts,
            thread: Some(thread),
        }
    }

    /// Pid of the running instance.
    pub fn pid(&self) -> Option<u32> {
        self.pid.lock().ok().and_then(|g| *g)
    }

    /// Kills the running instance with SIGKILL (a crash); the supervisor restarts it.
    pub fn crash(&self) -> bool {
        match self.pid() {
            Some(p) => nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(p as i32),
                nix::sys::signal::Signal::SIGKILL,
            )
            .is_ok(),
            None => false,
        }
    }

    /// How many times it was started again.
    pub fn restarts(&self) -> u32 {
        self.restarts.load(Ordering::SeqCst)
    }
}

impl Drop for Supervised {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
