//! Pieces shared by the `gateway` and `loopback` binaries.

use std::time::Duration;

use tokio::sync::mpsc;

use crate::can::{CanTransport, MemBus, SocketCanBus};
use crate::config::{CanProtocol, Config, TransportConfig};
use crate::loopback::{self, Loopback};
use crate::serial::SerialTransport;
use crate::zenoh_io;

/// Any error a binary reports before exiting non-zero.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Logs to stderr, filtered by `RUST_LOG` (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// Runs the gateway for `cfg` on Zenoh until Ctrl-C. With `loopback`, first starts the
/// simulator (on a pseudo-terminal for a serial transport, on the in-memory CAN bus for a
/// CAN transport) and publishes its true pose on `truth` (`[loopback] truth_rate`, default
/// 50 Hz).
///
/// # Errors
/// A transport that cannot be created (SocketCAN interface missing), a simulator that cannot
/// start, or a Zenoh failure. Bad frames and a lost serial port are not errors.
pub async fn serve(
    cfg: Config,
    zenoh: &zenoh_io::ZenohArgs,
    with_loopback: bool,
) -> Result<(), BoxError> {
    let session = zenoh_io::open(zenoh).await?;
    let (cmd_tx, cmd_rx) = mpsc::channel(64);
    let (odom_tx, odom_rx) = mpsc::channel(256);
    let (estop_tx, estop_rx) = mpsc::channel(16);
    let (fault_tx, fault_rx) = mpsc::channel(64);
    let links = crate::run::Links {
        cmds: cmd_rx,
        odom: odom_tx,
        estop: estop_rx,
        faults: fault_tx,
    };
    let mut sim: Option<Loopback> = None;
    let gateway = {
        let cfg = cfg.clone();
        match (&cfg.transport, with_loopback) {
            (TransportConfig::Serial { path, baud }, lb) => {
                let path = if lb {
                    let l = loopback::spawn_pty(&cfg)?;
                    let p = l.path.clone().ok_or("loopback has no pseudo-terminal")?;
                    tracing::info!(path = %p.display(), "loopback simulator on pseudo-terminal");
                    sim = Some(l);
                    p.display().to_string()
                } else {
                    path.clone()
                };
                let t = SerialTransport::new(path, *baud, cfg.wheels.encoder_resolution());
                tokio::spawn(async move {
                    crate::run::run_with(&cfg, t, links)
                        .await
                        .map_err(|e| e.to_string())
                })
            }
            (TransportConfig::Can { protocol, .. }, true) => {
                let bus = MemBus::new();
                sim = Some(match *protocol {
                    CanProtocol::Tubefleet { node } => {
                        tracing::info!(node, "loopback simulator on the in-memory CAN bus");
                        loopback::spawn_can(&cfg, bus.port(), node)
                    }
                    CanProtocol::Odrive {
                        left_node,
                        right_node,
                        left_direction,
                        right_direction,
                    } => {
                        tracing::info!(
                            left_node,
                            right_node,
                            "loopback ODrive axes on the in-memory CAN bus"
                        );
                        loopback::spawn_odrive(
                            &cfg,
                            bus.port(),
                            (left_node, left_direction),
                            (right_node, right_direction),
                        )
                    }
                    CanProtocol::Odrive3 { nodes } => {
                        tracing::info!(?nodes, "loopback ODrive axes on the in-memory CAN bus");
                        loopback::spawn_odrive_axes(&cfg, bus.port(), &nodes.map(|n| (n, 1)))
                    }
                });
                let t = CanTransport::with_wheels(
                    bus.port(),
                    *protocol,
                    cfg.wheels.encoder_resolution(),
                    cfg.wheels.count(),
                );
                tokio::spawn(async move {
                    crate::run::run_with(&cfg, t, links)
                        .await
                        .map_err(|e| e.to_string())
                })
            }
            (
                TransportConfig::Can {
                    interface,
                    protocol,
                },
                false,
            ) => {
                let bus = SocketCanBus::open(interface)
                    .map_err(|e| format!("CAN interface {interface}: {e}"))?;
                let t = CanTransport::with_wheels(
                    bus,
                    *protocol,
                    cfg.wheels.encoder_resolution(),
                    cfg.wheels.count(),
                );
                tokio::spawn(async move {
                    crate::run::run_with(&cfg, t, links)
                        .await
                        .map_err(|e| e.to_string())
                })
            }
        }
    };
    if let Some(s) = &sim {
        let snap = s.snapshot.clone();
        let session = session.clone();
        let (fleet, robot) = (cfg.fleet.clone(), cfg.robot);
        let period = Duration::from_secs_f64(1.0 / cfg.loopback.truth_rate);
        tokio::spawn(async move {
            if let Err(e) = zenoh_io::publish_truth(&session, &fleet, robot, snap, period).await {
                tracing::error!("truth publisher: {e}");
            }
        });
    }
    tokio::select! {
        r = zenoh_io::bridge(&session, &cfg.fleet, cfg.robot, cmd_tx, odom_rx) => r?,
        r = zenoh_io::bridge_safety(&session, &cfg.fleet, cfg.robot, estop_tx, fault_rx) => r?,
        r = gateway => r.map_err(|e| e.to_string())??,
        r = shutdown_signal() => { r?; tracing::info!("interrupted; stopping"); }
    }
    drop(sim);
    session.close().await.map_err(|e| e.to_string())?;
    Ok(())
}

/// Takes the loopback's disturbance (`disturbance`, `seed`, `dt`) and the robot's true start
/// pose (`[[robot]]` with `id` = the configured robot) from a scenario file, and starts
/// odometry at that pose so odometry and truth share the scenario's world frame. Only these
/// keys are read; validating the rest of the scenario is the agent's job.
///
/// # Errors
/// An unreadable file, or one of these keys with the wrong type or out of range (named).
pub fn apply_scenario(cfg: &mut Config, path: &std::path::Path) -> Result<(), BoxError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let table: toml::Table = toml::from_str(&text)?;
    let num = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    let triple = |key: &str, v: &toml::Value| -> Result<[f64; 3], BoxError> {
        let a = v
            .as_array()
            .ok_or_else(|| format!("scenario `{key}`: expected an array of 3 numbers"))?;
        match a.iter().map(num).collect::<Option<Vec<f64>>>() {
            Some(x) if x.len() == 3 && x.iter().all(|v| v.is_finite()) => Ok([x[0], x[1], x[2]]),
            _ => Err(format!("scenario `{key}`: expected an array of 3 finite numbers").into()),
        }
    };
    if let Some(v) = table.get("disturbance") {
        let w = triple("disturbance", v)?;
        if w.iter().any(|x| *x < 0.0) {
            return Err("scenario `disturbance`: bounds must be ≥ 0".into());
        }
        cfg.loopback.disturbance = w;
    }
    if let Some(v) = table.get("seed") {
        cfg.loopback.seed = v
            .as_integer()
            .and_then(|i| u64::try_from(i).ok())
            .ok_or("scenario `seed`: expected a non-negative integer")?;
    }
    if let Some(v) = table.get("dt") {
        match num(v) {
            Some(dt) if dt.is_finite() && dt > 0.0 => cfg.loopback.dt = dt,
            _ => return Err("scenario `dt`: expected a number > 0".into()),
        }
    }
    let robots = table
        .get("robot")
        .and_then(|r| r.as_array())
        .ok_or("scenario: no `[[robot]]` entries")?;
    let me = robots
        .iter()
        .find(|r| r.get("id").and_then(|i| i.as_integer()) == Some(i64::from(cfg.robot)))
        .ok_or_else(|| format!("scenario: no `[[robot]]` with id = {}", cfg.robot))?;
    let start = me.get("start").ok_or("scenario `robot.start`: missing")?;
    cfg.loopback.start = triple("robot.start", start)?;
    cfg.initial_pose = Some(cfg.loopback.start);
    Ok(())
}

/// Resolves on Ctrl-C (SIGINT) or SIGTERM, so `kill` and service managers stop us cleanly.
///
/// # Errors
/// If the signal handlers cannot be installed.
pub async fn shutdown_signal() -> std::io::Result<()> {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r,
        _ = term.recv() => Ok(()),
    }
}
