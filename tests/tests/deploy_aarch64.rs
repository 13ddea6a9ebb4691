//! The robot build: `deploy/build-aarch64.sh` cross-compiles the agent for
//! aarch64-unknown-linux-gnu; the result is an aarch64 ELF, runs under qemu-user
//! (`--version`), and, in a network namespace of its own, drives a (native) gateway
//! with its loopback simulator over Zenoh for a few ticks.
//!
//! The test runs the script as a user would, with `--profile cross-test` (unoptimised
//! but for the solver, clarabel and the agent's crate: the cheapest build that runs in
//! real time under qemu, where a release cross build of zenoh takes about 10 minutes on
//! CI's 2 cores); it also prints the stripped sizes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use tubefleet_tests::netns::{Lan, Proc, Spec};
use tubefleet_tests::{bins, tmp_scratch, tools, workspace};

const TARGET: &str = "aarch64-unknown-linux-gnu";
/// The workspace's quick cross-build profile (Cargo.toml).
const PROFILE: &str = "cross-test";

fn target_installed() -> Result<(), String> {
    let out = Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .map_err(|e| format!("rustup: {e}"))?;
    if String::from_utf8_lossy(&out.stdout)
        .lines()
        .any(|l| l.trim() == TARGET)
    {
        Ok(())
    } else {
        Err(format!(
            "rust target {TARGET} missing (rustup target add {TARGET})"
        ))
    }
}

fn sysroot() -> Result<(), String> {
    if Path::new("/usr/aarch64-linux-gnu/lib/ld-linux-aarch64.so.1").exists() {
        Ok(())
    } else {
        Err("aarch64 sysroot missing (apt-get install libc6-dev-arm64-cross)".into())
    }
}

/// Builds the aarch64 binaries once (`cross-test` profile) with the deploy script.
fn aarch64_agent() -> PathBuf {
    static ONCE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let target_dir = bins::profile_dir()
            .parent()
            .map(Path::to_path_buf)
            .expect("target dir");
        let mut cmd = Command::new(workspace().join("deploy/build-aarch64.sh"));
        cmd.args(["--profile", PROFILE]);
        let out = bins::clean_cargo_env(&mut cmd)
            .env("CARGO_TARGET_DIR", &target_dir)
            .output()
            .expect("build-aarch64.sh");
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "build-aarch64.sh failed:\n{text}");
        eprintln!(
            "{}",
            text.lines()
                .filter(|l| !l.trim_start().starts_with("Compiling"))
                .collect::<Vec<_>>()
                .join("\n")
        );
        assert!(text.contains("stripped"), "no sizes printed:\n{text}");
        target_dir.join(TARGET).join(PROFILE).join("agent")
    })
    .clone()
}

fn requirements() -> bool {
    tools::require(&[
        tools::tool("aarch64-linux-gnu-gcc", "gcc-aarch64-linux-gnu"),
        tools::tool("qemu-aarch64", "qemu-user"),
        target_installed(),
        sysroot(),
    ])
}

#[test]
fn aarch64_agent_is_an_arm64_elf_and_runs_under_qemu() {
    if !requirements() {
        return;
    }
    let agent = aarch64_agent();
    let head = std::fs::read(&agent).expect("agent binary");
    // ELF, 64-bit, little endian, e_machine = EM_AARCH64 (183).
    assert_eq!(&head[..4], b"\x7fELF", "not an ELF");
    assert_eq!(head[4], 2, "not 64-bit");
    assert_eq!(head[5], 1, "not little-endian");
    assert_eq!(u16::from_le_bytes([head[18], head[19]]), 183, "not aarch64");
    let out = Command::new("qemu-aarch64")
        .args(["-L", "/usr/aarch64-linux-gnu"])
        .arg(&agent)
        .arg("--version")
        .output()
        .expect("qemu-aarch64");
    let v = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "agent --version under qemu failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(v.starts_with("agent "), "{v}");
    assert!(v.contains(env!("CARGO_PKG_VERSION")), "{v}");
}

#[test]
fn aarch64_agent_drives_a_loopback_gateway_under_qemu() {
    if !requirements() || !tools::require(&[tools::netns_usable()]) {
        return;
    }
    let agent = aarch64_agent();
    let gateway = bins::robot_bin("gateway");
    let root = workspace();
    let dir = tmp_scratch("aarch64-loopback");
    let scenario = root.join("deploy/scenarios/paper-sim.toml");
    // One host: agent (aarch64, under qemu) and gateway (native) over loopback TCP.
    let lan = Lan::new(1).expect("namespace");
    let ns = lan.hosts[0].ns.clone();
    let gcfg = dir.join("gateway.toml");
    let text =
        std::fs::read_to_string(root.join("deploy/config/gateway.toml")).expect("gateway.toml");
    std::fs::write(
        &gcfg,
        text.replace(
            "start = [0.0, 0.0, 0.0]",
            "start = [0.2, 0.2, 0.7853981634]",
        ),
    )
    .expect("write");
    let _gw = Proc::start(Spec {
        name: "gateway".into(),
        ns: ns.clone(),
        program: gateway,
        args: vec![
            "--config".into(),
            gcfg.display().to_string(),
            "--robot".into(),
            "1".into(),
            "--loopback".into(),
            "--listen".into(),
            "tcp/127.0.0.1:7447".into(),
            "--no-multicast-scouting".into(),
        ],
        env: vec![],
        log: dir.join("gateway.log"),
    })
    .expect("gateway");
    std::thread::sleep(Duration::from_millis(500));
    let now_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64);
    let epoch = (now_ms + 4000).to_string();
    let zargs = |listen: bool| {
        let mut v: Vec<String> = vec!["--connect".into(), "tcp/127.0.0.1:7447".into()];
        if listen {
            v.extend(["--listen".into(), "tcp/127.0.0.1:0".into()]);
        }
        v.push("--no-multicast-scouting".into());
        v
    };
    let report = dir.join("report.json");
    let mut rec_args: Vec<String> = vec![
        "record".into(),
        "--scenario".into(),
        scenario.display().to_string(),
        "--epoch-unix-ms".into(),
        epoch.clone(),
        "--max-s".into(),
        "8".into(),
        "--out".into(),
        report.display().to_string(),
    ];
    rec_args.extend(zargs(false));
    let mut rec = Proc::start(Spec {
        name: "recorder".into(),
        ns: ns.clone(),
        program: env!("CARGO_BIN_EXE_tf-probe").into(),
        args: rec_args,
        env: vec![],
        log: dir.join("recorder.log"),
    })
    .expect("recorder");
    let mut args: Vec<String> = vec![
        "-L".into(),
        "/usr/aarch64-linux-gnu".into(),
        agent.display().to_string(),
        "--scenario".into(),
        scenario.display().to_string(),
        "--id".into(),
        "1".into(),
        "--ticks".into(),
        "20".into(),
        "--epoch-unix-ms".into(),
        epoch,
    ];
    args.extend(zargs(true));
    let mut a = Proc::start(Spec {
        name: "agent".into(),
        ns,
        program: "qemu-aarch64".into(),
        args,
        env: vec![],
        log: dir.join("agent.log"),
    })
    .expect("agent");
    let st = a.wait_timeout(Duration::from_secs(90));
    let log = std::fs::read_to_string(dir.join("agent.log")).unwrap_or_default();
    assert!(
        st.is_some_and(|s| s.success()),
        "aarch64 agent did not finish 20 ticks:\n{log}"
    );
    assert!(
        log.contains("agent up") && log.contains("agent stopped"),
        "{log}"
    );
    assert!(
        rec.wait_timeout(Duration::from_secs(20))
            .is_some_and(|s| s.success()),
        "recorder failed"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).expect("report")).expect("json");
    eprintln!("aarch64 loopback run: {r}");
    let r1 = &r["robots"]["1"];
    // The agent ticked and published status, with the gateway's odometry (not its own
    // prediction), and the simulated robot moved towards its goal.
    let missing = r1["counters"]["missing_odom"]
        .as_u64()
        .expect("status from the aarch64 agent");
    assert!(
        missing <= 5,
        "the agent lacked odometry on {missing} ticks: {r1}"
    );
    // What the agent sent, and that the gateway drove it, rather than how far the robot
    // got: under qemu a solve takes several times what it takes natively, so on a slow or
    // busy machine many ticks run late (a loaded run here: 7 of 20 fell back and the robot
    // moved 4.9 cm), and the distance depends on the machine. Whatever was commanded must
    // have been driven: a command holds until the next one or the gateway's timeout, and
    // the gateway's acceleration limit (2 m/s²) costs part of every start from rest,
    // hence 30 %.
    let cmds = r1["cmds"].as_u64().unwrap_or(0);
    assert!(
        cmds >= 5,
        "the agent sent {cmds} commands in 20 ticks: {r1}"
    );
    let commanded = r1["commanded_distance"].as_f64().unwrap_or(0.0);
    assert!(
        commanded > 0.01,
        "the agent's commands ask for {commanded} m: {r1}"
    );
    let fin = r1["final"].as_array().expect("truth from the gateway");
    let (x, y) = (
        fin[0].as_f64().unwrap_or(0.2),
        fin[1].as_f64().unwrap_or(0.2),
    );
    let moved = (x - 0.2).hypot(y - 0.2);
    eprintln!(
        "aarch64 agent: {cmds} commands asking for {commanded:.3} m; the robot moved {moved:.3} m"
    );
    assert!(
        moved >= 0.3 * commanded && moved > 0.01,
        "the robot moved {moved} m of the {commanded} m commanded: {r1}"
    );
    // Towards its goal (1.8, 1.8).
    assert!(
        (x - 1.8).hypot(y - 1.8) < (0.2f64 - 1.8).hypot(0.2 - 1.8),
        "the robot did not move towards its goal: {r1}"
    );
}
