//! The gateway loop: a thin async adapter around [`GatewayCore`] and a [`Transport`].
//! Commands come in and odometry goes out on channels, so the same loop runs under Zenoh
//! (`crate::zenoh_io`) and in tests.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};
use tubefleet_proto as proto;

use crate::config::Config;
use crate::control::{GatewayCore, TimeoutEvent};
use crate::estop::{EstopInput, EstopOutcome};
use crate::kinematics::WheelVec;
use crate::transport::{Feedback, Transport};

/// Errors that end the gateway loop (none come from frames or a lost port: those are
/// logged and survived).
#[derive(Debug, thiserror::Error)]
pub enum GatewayError<E: std::error::Error + 'static> {
    /// The transport failed in a way it cannot recover from.
    #[error("transport: {0}")]
    Transport(#[source] E),
}

/// µs since the UNIX epoch.
pub fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// The gateway loop's channels: commands and e-stop inputs in, odometry and motor faults
/// out. Every output is best effort (`try_send`): a slow consumer never stalls the loop.
/// Commands are [`proto::OmniCmd`] (Zenoh's `cmd`), or anything that converts into one,
/// such as a unicycle [`proto::Cmd`].
#[derive(Debug)]
pub struct Links<C = proto::OmniCmd> {
    /// Velocity commands (`cmd`). The loop ends when this closes.
    pub cmds: mpsc::Receiver<C>,
    /// Odometry (`odom`).
    pub odom: mpsc::Sender<proto::Odom>,
    /// Inputs on the fleet e-stop key. When it closes the latch keeps its state.
    pub estop: mpsc::Receiver<EstopInput>,
    /// Motor faults (`fault`).
    pub faults: mpsc::Sender<proto::MotorFault>,
}

/// [`run_with`] without e-stop input or fault output (tests, tools).
///
/// # Errors
/// As [`run_with`].
pub async fn run<T: Transport, C: Into<proto::OmniCmd> + Send>(
    cfg: &Config,
    transport: T,
    cmds: mpsc::Receiver<C>,
    odom: mpsc::Sender<proto::Odom>,
) -> Result<(), GatewayError<T::Error>> {
    let (_estop_tx, estop) = mpsc::channel(1);
    let (faults, _) = mpsc::channel(1);
    run_with(
        cfg,
        transport,
        Links {
            cmds,
            odom,
            estop,
            faults,
        },
    )
    .await
}

/// Runs until `links.cmds` is closed. Every `timing.control_period` it sends the limited
/// wheel speeds (zero while commands are stale, the fleet e-stop holds or a motor is
/// faulted); each wheel feedback becomes an `Odom`, each motor fault change a
/// `MotorFault`. An e-stop engage or a new motor fault also sends zero at once.
///
/// # Errors
/// None today: transport errors are logged and retried. The type leaves room for
/// transports with fatal errors.
pub async fn run_with<T: Transport, C: Into<proto::OmniCmd> + Send>(
    cfg: &Config,
    mut transport: T,
    links: Links<C>,
) -> Result<(), GatewayError<T::Error>> {
    let Links {
        mut cmds,
        odom,
        mut estop,
        faults,
    } = links;
    let fleet = proto::fleet_tag(&cfg.fleet);
    let t0 = Instant::now();
    let now = || t0.elapsed().as_secs_f64();
    let mut core = GatewayCore::new(cfg, now());
    let zero = WheelVec::zeros(cfg.wheels.count());
    let mut lateral_refused: u64 = 0;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(cfg.timing.control_period));
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut send_errors: u64 = 0;
    let mut estop_open = true;
    loop {
        tokio::select! {
            _ = tick.tick() => {
                let t = core.tick(now());
                match t.event {
                    Some(TimeoutEvent::Stopped { after }) => tracing::warn!(
                        robot = cfg.robot,
                        "no fresh cmd for {after:.3} s (timeout {} s): commanding zero",
                        cfg.timing.command_timeout
                    ),
                    Some(TimeoutEvent::Resumed) => tracing::info!(robot = cfg.robot, "commands resumed"),
                    Some(TimeoutEvent::NeverCommanded { after }) => tracing::warn!(
                        robot = cfg.robot,
                        key = %proto::keys::cmd(&cfg.fleet, cfg.robot),
                        "no cmd from this robot's agent in {after:.0} s since start: is the agent \
                         running, and in this fleet's Zenoh mesh (fleet name, certificates, \
                         endpoints)? The wheels stay at zero"
                    ),
                    None => {}
                }
                if let Err(e) = transport.send(t.wheels).await {
                    send_errors += 1;
                    if send_errors.is_power_of_two() {
                        tracing::warn!("cannot send wheel command ({send_errors} so far): {e}");
                    }
                }
            }
            c = cmds.recv() => {
                let Some(c) = c else { return Ok(()) };
                let c: proto::OmniCmd = c.into();
                if !core.on_omni_cmd(now(), &c) {
                    if c.vy != 0.0 && !core.kinematics().holonomic() && c.cmd.robot == cfg.robot {
                        lateral_refused += 1;
                        if lateral_refused.is_power_of_two() {
                            tracing::warn!(
                                robot = cfg.robot, vy = c.vy,
                                "ignored cmd with a lateral velocity ({lateral_refused} so far): \
                                 this robot is a differential drive (wheels.kind = \"diff\")"
                            );
                        }
                    } else {
                        tracing::debug!(seq = c.cmd.seq, "ignored cmd (other robot, stale or non-finite)");
                    }
                }
            }
            e = estop.recv(), if estop_open => {
                let Some(e) = e else {
                    estop_open = false;
                    continue;
                };
                let outcome = core.on_estop(&e);
                if outcome == EstopOutcome::Engaged {
                    // Zero now, not at the next period.
                    let sent = transport.send(zero).await;
                    log_estop(cfg.robot, &e, outcome, sent.is_ok());
                } else {
                    log_estop(cfg.robot, &e, outcome, true);
                }
            }
            fb = transport.recv() => match fb {
                Ok(Feedback::Wheels { angles, time }) => {
                    let o = core.on_wheels(&angles, time, unix_us());
                    if odom.try_send(o).is_err() {
                        tracing::trace!("odometry consumer is behind; dropped one");
                    }
                }
                Ok(Feedback::MotorFault(f)) => {
                    core.on_motor_fault(f.axis, f.active);
                    if f.active {
                        tracing::error!(
                            robot = cfg.robot, axis = f.axis, node = f.node,
                            "motor fault {:#010x} ({:?}): every wheel held at zero{}",
                            f.code, f.class,
                            if f.class == proto::FaultClass::Latched {
                                " until an operator clears it on the motor controller and restarts the gateway"
                            } else {
                                " until the axis is back"
                            }
                        );
                        if let Err(e) = transport.send(zero).await {
                            tracing::warn!("cannot send the zero for a motor fault: {e}");
                        }
                    } else {
                        tracing::info!(robot = cfg.robot, axis = f.axis, node = f.node,
                            "motor fault {:#010x} cleared; the axis is back", f.code);
                    }
                    let msg = proto::MotorFault {
                        fleet,
                        robot: cfg.robot,
                        axis: f.axis,
                        code: f.code,
                        class: f.class,
                        active: f.active,
                        stamp_us: unix_us(),
                    };
                    if faults.try_send(msg).is_err() {
                        tracing::debug!("fault consumer is behind or absent; logged only");
                    }
                }
                Ok(Feedback::Status(s)) => tracing::debug!(?s, "firmware status"),
                Ok(Feedback::Odrive { node, heartbeat }) => tracing::trace!(node, ?heartbeat, "ODrive heartbeat"),
                Ok(Feedback::Heartbeat) => {}
                Err(e) => {
                    tracing::warn!("transport: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
        }
    }
}

fn log_estop(robot: u32, input: &EstopInput, outcome: EstopOutcome, sent: bool) {
    let (seq, age_ms) = match input {
        EstopInput::Msg(m) => (
            Some(m.seq),
            Some(unix_us().saturating_sub(m.stamp_us) as f64 / 1e3),
        ),
        EstopInput::Undecodable(_) => (None, None),
    };
    match (outcome, input) {
        (EstopOutcome::Engaged, EstopInput::Undecodable(e)) => tracing::error!(
            robot,
            "undecodable payload on the e-stop key ({e}): engaged (fail safe), wheels commanded to zero{}",
            if sent { "" } else { " (send failed; the next period retries)" }
        ),
        (EstopOutcome::Engaged, _) => tracing::warn!(
            robot, ?seq,
            "fleet e-stop engaged: wheels commanded to zero {} ms after the sender's stamp{}; latched until a newer release",
            age_ms.map_or_else(|| "?".into(), |a| format!("{a:.1}")),
            if sent { "" } else { " (send failed; the next period retries)" }
        ),
        (EstopOutcome::Released, _) => tracing::warn!(robot, ?seq, "fleet e-stop released: following commands again"),
        (EstopOutcome::StaleRelease { newest_engage }, _) => tracing::warn!(
            robot, ?seq, ?newest_engage, "ignored an e-stop release not newer than the engage: still stopped"
        ),
        (EstopOutcome::ForeignFleet(tag), _) => tracing::warn!(robot, tag, "ignored another fleet's e-stop"),
        (EstopOutcome::StillEngaged, _) => tracing::debug!(robot, ?seq, "e-stop still engaged"),
        (EstopOutcome::NotEngaged, _) => tracing::debug!(robot, ?seq, "e-stop release while not engaged"),
    }
}
