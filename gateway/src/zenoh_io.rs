//! Zenoh side: subscribe to `cmd` and the fleet `estop`, publish `odom` and `fault` (and the
//! loopback's `truth`), plus the
//! command-line options that build the Zenoh configuration.

use std::path::PathBuf;
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tubefleet_proto as proto;

use crate::estop::EstopInput;
use crate::loopback::Snapshot;

/// Zenoh options shared by our binaries.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh mode: peer, client or router.
    #[arg(long, value_parser = ["peer", "client", "router"])]
    pub mode: Option<String>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Disable multicast scouting (use with --connect/--listen on networks that drop multicast).
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// Network interface for multicast scouting (e.g. wlan0, or lo for one machine).
    #[arg(long, value_name = "IFACE")]
    pub scout_interface: Option<String>,
    /// A zenoh JSON5 configuration file; the options above override it.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

/// Zenoh errors.
#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    /// Configuration rejected.
    #[error("zenoh configuration: {0}")]
    Config(String),
    /// Session or declaration failed.
    #[error("zenoh: {0}")]
    Session(String),
}

fn json_list(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}

impl TryFrom<&ZenohArgs> for zenoh::Config {
    type Error = ZenohError;

    fn try_from(a: &ZenohArgs) -> Result<Self, ZenohError> {
        let cfgerr = |e: zenoh::Error| ZenohError::Config(e.to_string());
        let mut c = match &a.zenoh_config {
            Some(p) => zenoh::Config::from_file(p).map_err(cfgerr)?,
            None => zenoh::Config::default(),
        };
        if let Some(m) = &a.mode {
            c.insert_json5("mode", &serde_json::Value::from(m.as_str()).to_string())
                .map_err(cfgerr)?;
        }
        if !a.connect.is_empty() {
            c.insert_json5("connect/endpoints", &json_list(&a.connect))
                .map_err(cfgerr)?;
        }
        if !a.listen.is_empty() {
            c.insert_json5("listen/endpoints", &json_list(&a.listen))
                .map_err(cfgerr)?;
        }
        if a.no_multicast_scouting {
            c.insert_json5("scouting/multicast/enabled", "false")
                .map_err(cfgerr)?;
        }
        if let Some(i) = &a.scout_interface {
            c.insert_json5(
                "scouting/multicast/interface",
                &serde_json::Value::from(i.as_str()).to_string(),
            )
            .map_err(cfgerr)?;
        }
        Ok(c)
    }
}

/// Opens a session.
///
/// # Errors
/// [`ZenohError`] if the configuration or the session fails.
pub async fn open(args: &ZenohArgs) -> Result<zenoh::Session, ZenohError> {
    let cfg = zenoh::Config::try_from(args)?;
    zenoh::open(cfg)
        .await
        .map_err(|e| ZenohError::Session(e.to_string()))
}

/// Forwards `cmd` samples into `tx` (decoding as [`proto::OmniCmd`], so a unicycle command
/// arrives with `vy = 0`; dropping and logging bad payloads) and `odom` from `rx` to
/// Zenoh, until the session closes or `rx` ends.
///
/// # Errors
/// [`ZenohError`] if a declaration fails.
pub async fn bridge(
    session: &zenoh::Session,
    fleet: &str,
    robot: u32,
    tx: mpsc::Sender<proto::OmniCmd>,
    mut rx: mpsc::Receiver<proto::Odom>,
) -> Result<(), ZenohError> {
    let serr = |e: zenoh::Error| ZenohError::Session(e.to_string());
    let cmd_key = proto::keys::cmd(fleet, robot);
    let sub = session.declare_subscriber(&cmd_key).await.map_err(serr)?;
    let publ = session
        .declare_publisher(proto::keys::odom(fleet, robot))
        .await
        .map_err(serr)?;
    tracing::info!(%cmd_key, "gateway on zenoh");
    let mut bad: u64 = 0;
    loop {
        tokio::select! {
            s = sub.recv_async() => {
                let Ok(s) = s else { return Ok(()) };
                match proto::decode::<proto::OmniCmd>(&s.payload().to_bytes()) {
                    Ok(c) => { if tx.send(c).await.is_err() { return Ok(()) } }
                    Err(e) => {
                        bad += 1;
                        tracing::warn!("dropped a bad cmd payload ({bad} so far): {e}");
                    }
                }
            }
            o = rx.recv() => {
                let Some(o) = o else { return Ok(()) };
                if let Err(e) = publ.put(proto::encode(&o)).await {
                    tracing::warn!("cannot publish odom: {e}");
                }
            }
        }
    }
}

/// Forwards every payload on the fleet e-stop key into `estop` (undecodable ones as
/// [`EstopInput::Undecodable`]: the latch engages on them, see [`crate::estop`]) and
/// publishes `faults` on this robot's `fault` key, until the session closes or `faults`
/// ends.
///
/// # Errors
/// [`ZenohError`] if a declaration fails.
pub async fn bridge_safety(
    session: &zenoh::Session,
    fleet: &str,
    robot: u32,
    estop: mpsc::Sender<EstopInput>,
    mut faults: mpsc::Receiver<proto::MotorFault>,
) -> Result<(), ZenohError> {
    let serr = |e: zenoh::Error| ZenohError::Session(e.to_string());
    let estop_key = proto::keys::estop(fleet);
    let sub = session.declare_subscriber(&estop_key).await.map_err(serr)?;
    let fault_key = proto::keys::fault(fleet, robot);
    let publ = session.declare_publisher(&fault_key).await.map_err(serr)?;
    tracing::info!(%estop_key, %fault_key, "gateway listens for the fleet e-stop");
    let mut estop = Some(estop);
    loop {
        tokio::select! {
            s = sub.recv_async() => {
                let Ok(s) = s else { return Ok(()) };
                let input = match proto::decode::<proto::Estop>(&s.payload().to_bytes()) {
                    Ok(m) => EstopInput::Msg(m),
                    Err(e) => EstopInput::Undecodable(e),
                };
                // The loop gone means the gateway is stopping; faults may still drain.
                if let Some(tx) = &estop {
                    if tx.send(input).await.is_err() {
                        estop = None;
                    }
                }
            }
            f = faults.recv() => {
                let Some(f) = f else { return Ok(()) };
                if let Err(e) = publ.put(proto::encode(&f)).await {
                    tracing::warn!("cannot publish a motor fault: {e}");
                }
            }
        }
    }
}

/// Publishes the loopback simulator's true pose on `truth` about every `period`: the first
/// new snapshot at least ¾ of `period` after the last one published (the simulator makes
/// one per firmware period, so 20 ms at the default 10 ms firmware period gives every
/// other one, and a period shorter than the firmware's gives each). Each message is
/// stamped when its snapshot is taken, within the scheduling latency: the recorder of
/// `fleet run` interpolates between these stamps.
///
/// # Errors
/// [`ZenohError`] if the declaration fails.
pub async fn publish_truth(
    session: &zenoh::Session,
    fleet: &str,
    robot: u32,
    mut snap: watch::Receiver<Snapshot>,
    period: Duration,
) -> Result<(), ZenohError> {
    let publ = session
        .declare_publisher(proto::keys::truth(fleet, robot))
        .await
        .map_err(|e| ZenohError::Session(e.to_string()))?;
    let spacing = period.mul_f64(0.75);
    let mut last: Option<tokio::time::Instant> = None;
    loop {
        if snap.changed().await.is_err() {
            return Ok(());
        }
        let now = tokio::time::Instant::now();
        if last.is_some_and(|l| now.duration_since(l) < spacing) {
            continue;
        }
        last = Some(now);
        let s = *snap.borrow_and_update();
        let t = proto::Truth {
            robot,
            stamp_us: crate::run::unix_us(),
            pose: proto::Pose2 {
                x: s.pose[0],
                y: s.pose[1],
                theta: s.pose[2],
            },
        };
        if let Err(e) = publ.put(proto::encode(&t)).await {
            tracing::warn!("cannot publish truth: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_override_the_configuration() {
        let a = ZenohArgs {
            mode: Some("client".into()),
            connect: vec!["tcp/10.0.0.1:7447".into()],
            no_multicast_scouting: true,
            scout_interface: Some("wlan0".into()),
            ..ZenohArgs::default()
        };
        let c = zenoh::Config::try_from(&a).unwrap_or_else(|e| panic!("{e}"));
        let get = |k: &str| c.get_json(k).unwrap_or_else(|e| panic!("{k}: {e}"));
        assert_eq!(get("mode"), "\"client\"");
        assert_eq!(get("connect/endpoints"), "[\"tcp/10.0.0.1:7447\"]");
        assert_eq!(get("scouting/multicast/enabled"), "false");
        assert_eq!(get("scouting/multicast/interface"), "\"wlan0\"");
    }
}
