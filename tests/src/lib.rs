//! Helpers for tubefleet's cross-crate integration tests: finding the workspace's
//! binaries, scratch folders, scenario variants, and serialising the tests that start a
//! whole fleet of processes (two fleets at once on a 2-core machine would measure the
//! machine, not the software).
//!
//! The binaries are those `cargo test --workspace` builds next to the test executables
//! (`target/debug/{fleet,agent,gateway,loopback}`); a clear panic says what to build
//! when one is missing.
//!
//! Deployment tests (`deploy_*.rs`) also use:
//! - [`tools`]: what a test needs from the machine (root, `ip`, `nft`, ...): in CI
//!   (`CI` set) a missing tool fails the test, elsewhere it is skipped with the reason.
//! - [`bins`]: the robot binaries, built on demand (or from `TUBEFLEET_BIN_DIR`).
//! - [`netns`]: hosts as network namespaces on a shared bridge (a Wi-Fi LAN stand-in),
//!   random packet loss with `nft`, processes inside them that are stopped on drop, and
//!   a systemd-like supervisor that restarts a process that fails.
//! - [`unit`]: the command line a systemd unit of `deploy/systemd` would run.
//! - [`netns_fleet`]: a fleet on such a LAN, each robot installed and started as on a
//!   real robot.
#![warn(missing_docs)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

pub mod bins;
pub mod netns;
pub mod netns_fleet;
pub mod tools;
pub mod unit;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The folder holding the workspace binaries built for these tests.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash> → target/<profile>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target profile folder")
        .to_path_buf();
    for b in ["fleet", "agent", "gateway", "loopback"] {
        assert!(
            dir.join(b).exists(),
            "{} missing: run the tests with `cargo test --workspace` (or `cargo build --workspace --bins` first)",
            dir.join(b).display()
        );
    }
    dir
}

/// A fresh scratch folder under the target directory, named after the test.
pub fn scratch(name: &str) -> PathBuf {
    let d = bin_dir()
        .join("test-scratch")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch folder");
    d
}

/// Holds the one-fleet-at-a-time lock for the life of the guard.
pub fn one_fleet_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Writes a copy of `deploy/scenarios/<base>` into `dir` with top-level keys replaced
/// (`edits` are `key = value` TOML lines), returning its path.
pub fn scenario_variant(base: &str, dir: &Path, edits: &[(&str, &str)]) -> PathBuf {
    let text =
        std::fs::read_to_string(workspace().join("deploy/scenarios").join(base)).expect("scenario");
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        match edits.iter().find(|(k, _)| *k == key) {
            Some((k, v)) if !line.starts_with(' ') && !line.starts_with('[') => {
                out.push_str(&format!("{k} = {v}\n"));
            }
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    let p = dir.join(base);
    std::fs::write(&p, out).expect("write scenario");
    p
}

/// Reads a JSON file.
pub fn read_json(p: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&t).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Starts `cmd` with its stderr (where our binaries log) in the file `log` and its stdout
/// discarded.
pub fn spawn_logged(cmd: &mut std::process::Command, log: &Path) -> std::process::Child {
    let f = std::fs::File::create(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    cmd.stdout(std::process::Stdio::null())
        .stderr(f)
        .spawn()
        .unwrap_or_else(|e| panic!("start {:?}: {e}", cmd.get_program()))
}

/// Waits for `child` to exit and returns its status; past `limit` it is killed and the
/// test fails.
pub fn wait_child(
    mut child: std::process::Child,
    limit: std::time::Duration,
) -> std::process::ExitStatus {
    let t = std::time::Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("wait") {
            return s;
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            panic!("child process did not finish within {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

/// Starts `fleet run SCENARIO --out OUT --quiet` (with `--listen ENDPOINT` when given: the
/// fleet's Zenoh router listens there for a test's own session), output discarded.
pub fn start_fleet_run(scenario: &Path, out: &Path, listen: Option<&str>) -> std::process::Child {
    let mut c = std::process::Command::new(bin_dir().join("fleet"));
    c.arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .arg("--quiet");
    if let Some(l) = listen {
        c.arg("--listen").arg(l);
    }
    c.stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start fleet run")
}

/// A Zenoh configuration for a test's session: a peer that connects to `endpoint` (a
/// fleet started with `--listen`), multicast scouting off.
pub fn zenoh_peer_of(endpoint: &str) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").expect("mode");
    c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    c
}

/// A free TCP port on 127.0.0.1.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

/// Whether no process with this pid exists any more (zombies count as gone).
pub fn process_gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s
            .rsplit_once(')')
            .map(|(_, r)| r.trim_start().starts_with('Z'))
            .unwrap_or(true),
    }
}

/// The target directory's `tmp` folder (what cargo gives integration tests as
/// `CARGO_TARGET_TMPDIR`).
pub fn tmp_dir() -> PathBuf {
    bins::profile_dir()
        .parent()
        .map_or_else(std::env::temp_dir, |t| t.join("tmp"))
}

/// A fresh scratch folder under the target directory's `tmp` folder, kept after the
/// test for its logs; unlike [`scratch`], needs no binaries.
pub fn tmp_scratch(name: &str) -> PathBuf {
    let d = tmp_dir().join(name);
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::create_dir_all(&d);
    d
}

/// The Python that imports `module` (`$TUBEFLEET_PYTHON`, else the venv `.ci/run` makes,
/// `/opt/tf-venv/bin/python3`), or None, with the reason printed, when a test that needs it
/// is to be skipped. Under `CI` a missing module fails instead: CI must install `package`.
pub fn python_with(module: &str, package: &str) -> Option<PathBuf> {
    let py = std::env::var_os("TUBEFLEET_PYTHON")
        .map_or_else(|| PathBuf::from("/opt/tf-venv/bin/python3"), PathBuf::from);
    let why = match std::process::Command::new(&py)
        .args(["-c", &format!("import {module}")])
        .output()
    {
        Ok(o) if o.status.success() => return Some(py),
        Ok(o) => format!(
            "{} cannot import {module}: {}",
            py.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => format!("cannot run {}: {e}", py.display()),
    };
    assert!(
        std::env::var_os("CI").is_none(),
        "{why}; CI must install {package} (see .ci/run)"
    );
    eprintln!("SKIPPED: {why} (/opt/tf-venv/bin/pip install {package}, or set TUBEFLEET_PYTHON)");
    None
}
