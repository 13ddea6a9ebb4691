//! The bridge: for each robot, one ROS 2 node `tubefleet_bridge` in the namespace
//! `/<fleet>/robot<N>` that publishes `cmd_vel`, `odom` and `plan` and subscribes to
//! `goal_pose`, beside tubefleet's own keys, which it only reads (`cmd`, `odom`,
//! `plan`) or writes to as any operator would (`goal`).
//!
//! [`RobotLink`] is the pure core: it turns a tubefleet payload into a CDR payload and
//! its attachment, or a CDR goal pose into a tubefleet `Goal`, and counts what it drops.
//! [`Bridge`] is the zenoh adapter around it: it declares the liveliness tokens (node,
//! publishers, subscription), the publishers and the subscribers on a session, and
//! converts in the subscribers' callbacks.
//!
//! Dropped and counted (never a panic): tubefleet payloads that do not decode, that
//! claim another robot than their key's (`spoofed`) or another fleet's tag
//! (`foreign_fleet`); goal poses that are not CDR `PoseStamped` (`goal_malformed`) or
//! that [`crate::convert::goal_from_pose`] refuses (`goal_refused`, logged with the
//! reason). Each goal forwarded gets the next sequence number, starting from the clock
//! in ms when the bridge starts (so a restarted bridge's goals are new to the agent,
//! which takes a goal once per sequence number).

use std::sync::atomic::{AtomicI64, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;

use tubefleet_agent::scenario::Scenario;
use tubefleet_proto::{self as proto, keys, Odom, OmniCmd, PlanMsg};
use zenoh::Wait;

use crate::cdr::{self, PoseStamped};
use crate::convert::{self, Frames};
use crate::rmw::{self, Attachment, EntityKind, Node, TypeInfo};

/// The ROS 2 node name of each robot's bridge.
pub const NODE_NAME: &str = "tubefleet_bridge";
/// History depth announced for every endpoint (rclcpp's usual `QoS(10)`).
pub const QOS_DEPTH: u32 = 10;

/// What the bridge needs of a scenario, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    /// Fleet name (the tubefleet keys' `<fleet>`).
    pub fleet: String,
    /// Robots to bridge.
    pub robots: Vec<u32>,
    /// Sampling period [µs] (stamps of the plan's poses).
    pub dt_us: u64,
    /// Workspace `[[x_min, y_min], [x_max, y_max]]` (goals outside are refused).
    pub workspace: [[f64; 2]; 2],
    /// `ROS_DOMAIN_ID`.
    pub domain: u32,
    /// Namespace prefix: `/<prefix>/robot<N>`.
    pub ns_prefix: String,
    /// World frame id (plans, goals).
    pub world_frame: String,
}

/// A bad bridge configuration.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// `--robot` names a robot that is not in the scenario.
    #[error("--robot {0}: no such robot in the scenario")]
    UnknownRobot(u32),
    /// The fleet name has nothing to make a ROS 2 namespace of.
    #[error("scenario name: {0}")]
    Namespace(#[from] rmw::NameError),
    /// The world frame id is empty or has spaces or NULs.
    #[error("--world-frame `{0}`: a frame id must be non-empty, without spaces or NULs")]
    WorldFrame(String),
}

impl BridgeConfig {
    /// The configuration for `robots` of `scenario` (all of them when empty).
    ///
    /// # Errors
    /// [`ConfigError`] naming the option at fault.
    pub fn from_scenario(
        scenario: &Scenario,
        robots: &[u32],
        domain: u32,
        world_frame: &str,
    ) -> Result<Self, ConfigError> {
        let robots = if robots.is_empty() {
            scenario.robots.iter().map(|r| r.id).collect()
        } else {
            if let Some(&r) = robots.iter().find(|&&r| scenario.robot(r).is_none()) {
                return Err(ConfigError::UnknownRobot(r));
            }
            robots.to_vec()
        };
        if world_frame.is_empty() || world_frame.contains(|c: char| c.is_whitespace() || c == '\0')
        {
            return Err(ConfigError::WorldFrame(world_frame.to_owned()));
        }
        Ok(Self {
            fleet: scenario.name.clone(),
            robots,
            dt_us: (scenario.dt * 1e6).round() as u64,
            workspace: scenario.workspace,
            domain,
            ns_prefix: rmw::ros_token(&scenario.name)?,
            world_frame: world_frame.to_owned(),
        })
    }

    /// The ROS 2 namespace of `robot`, e.g. `/paper_sim/robot3`.
    pub fn namespace(&self, robot: u32) -> String {
        format!("/{}/robot{robot}", self.ns_prefix)
    }
}

/// What a robot's link has done, counted since it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// `cmd_vel` samples published.
    pub cmd_vel: u64,
    /// `odom` samples published.
    pub odom: u64,
    /// `plan` samples published.
    pub plan: u64,
    /// Goals forwarded to the robot's `goal` key.
    pub goals: u64,
    /// tubefleet payloads that did not decode.
    pub malformed: u64,
    /// tubefleet payloads naming another robot than their key's.
    pub spoofed: u64,
    /// Plans carrying another fleet's tag.
    pub foreign_fleet: u64,
    /// `goal_pose` samples that are not a CDR `PoseStamped`.
    pub goal_malformed: u64,
    /// Goal poses refused (not finite, not a rotation, wrong frame, outside the
    /// workspace).
    pub goal_refused: u64,
}

#[derive(Debug, Default)]
struct Counters {
    cmd_vel: AtomicU64,
    odom: AtomicU64,
    plan: AtomicU64,
    goals: AtomicU64,
    malformed: AtomicU64,
    spoofed: AtomicU64,
    foreign_fleet: AtomicU64,
    goal_malformed: AtomicU64,
    goal_refused: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

impl Counters {
    fn snapshot(&self) -> Counts {
        let l = |c: &AtomicU64| c.load(Ordering::Relaxed);
        Counts {
            cmd_vel: l(&self.cmd_vel),
            odom: l(&self.odom),
            plan: l(&self.plan),
            goals: l(&self.goals),
            malformed: l(&self.malformed),
            spoofed: l(&self.spoofed),
            foreign_fleet: l(&self.foreign_fleet),
            goal_malformed: l(&self.goal_malformed),
            goal_refused: l(&self.goal_refused),
        }
    }
}

/// One ROS 2 endpoint of a robot: its topic, key, token and GID, and for a publisher
/// its sequence numbers.
#[derive(Debug)]
pub struct Endpoint {
    /// Fully qualified topic name, e.g. `/paper_sim/robot3/odom`.
    pub topic: String,
    /// Topic key expression.
    pub key: String,
    /// Liveliness token.
    pub token: String,
    /// GID (of the token).
    pub gid: [u8; rmw::GID_LEN],
    /// Message type.
    pub ty: TypeInfo,
    seq: AtomicI64,
}

impl Endpoint {
    fn new(node: &Node, id: u64, kind: EntityKind, relative: &str, ty: TypeInfo) -> Self {
        let topic = node.topic(relative);
        let token = node.entity_token(id, kind, &topic, &ty, &rmw::qos_keep_last(QOS_DEPTH));
        Self {
            key: rmw::topic_key(node.domain, &topic, &ty),
            gid: rmw::gid(&token),
            topic,
            token,
            ty,
            seq: AtomicI64::new(1),
        }
    }

    /// The attachment of the next sample, published at `now_ns`.
    fn attachment(&self, now_ns: i64) -> [u8; rmw::ATTACHMENT_LEN] {
        Attachment {
            sequence_number: self.seq.fetch_add(1, Ordering::Relaxed),
            source_timestamp: now_ns,
            gid: self.gid,
        }
        .encode()
    }
}

/// A sample to publish on the ROS side.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    /// CDR payload.
    pub payload: Vec<u8>,
    /// rmw_zenoh attachment.
    pub attachment: [u8; rmw::ATTACHMENT_LEN],
}

/// One robot between tubefleet and ROS 2, without I/O.
#[derive(Debug)]
pub struct RobotLink {
    robot: u32,
    tag: u32,
    dt_us: u64,
    workspace: [[f64; 2]; 2],
    frames: Frames,
    /// The node.
    pub node: Node,
    /// `cmd_vel` (publisher).
    pub cmd_vel: Endpoint,
    /// `odom` (publisher).
    pub odom: Endpoint,
    /// `plan` (publisher).
    pub plan: Endpoint,
    /// `goal_pose` (subscription).
    pub goal_pose: Endpoint,
    goal_seq: AtomicU32,
    counters: Counters,
}

impl RobotLink {
    /// The link of `robot`, its node being `node_id` of session `zid`; its endpoints
    /// take the four entity ids after it. Goal sequence numbers start at `goal_seq`.
    pub fn new(cfg: &BridgeConfig, robot: u32, zid: &str, node_id: u64, goal_seq: u32) -> Self {
        let node = Node {
            domain: cfg.domain,
            zid: zid.to_owned(),
            id: node_id,
            namespace: cfg.namespace(robot),
            name: NODE_NAME.to_owned(),
        };
        let ep = |i: u64, kind, rel, ty| Endpoint::new(&node, node_id + i, kind, rel, ty);
        Self {
            robot,
            tag: proto::fleet_tag(&cfg.fleet),
            dt_us: cfg.dt_us,
            workspace: cfg.workspace,
            frames: Frames::for_robot(&cfg.world_frame, robot),
            cmd_vel: ep(1, EntityKind::Publisher, "cmd_vel", rmw::TWIST),
            odom: ep(2, EntityKind::Publisher, "odom", rmw::ODOMETRY),
            plan: ep(3, EntityKind::Publisher, "plan", rmw::PATH),
            goal_pose: ep(4, EntityKind::Subscription, "goal_pose", rmw::POSE_STAMPED),
            node,
            goal_seq: AtomicU32::new(goal_seq),
            counters: Counters::default(),
        }
    }

    /// Entity ids a link takes (its node and four endpoints).
    pub const IDS: u64 = 5;

    /// The robot.
    pub fn robot(&self) -> u32 {
        self.robot
    }

    /// What was published and dropped so far.
    pub fn counts(&self) -> Counts {
        self.counters.snapshot()
    }

    fn decoded<T: proto::Message>(&self, bytes: &[u8]) -> Option<T> {
        match proto::decode::<T>(bytes) {
            Ok(m) => Some(m),
            Err(e) => {
                bump(&self.counters.malformed);
                tracing::debug!(robot = self.robot, error = %e, "tubefleet payload dropped");
                None
            }
        }
    }

    fn own(&self, claimed: u32) -> bool {
        let ok = claimed == self.robot;
        if !ok {
            bump(&self.counters.spoofed);
        }
        ok
    }

    /// A tubefleet `cmd` payload as a `cmd_vel` sample; `None` when dropped. The payload
    /// is read as [`OmniCmd`]: a unicycle command (no lateral tail) has `linear.y = 0`,
    /// an omni robot's has its `vy`.
    pub fn on_cmd(&self, bytes: &[u8], now_ns: i64) -> Option<Outgoing> {
        let c: OmniCmd = self.decoded(bytes)?;
        if !self.own(c.cmd.robot) {
            return None;
        }
        bump(&self.counters.cmd_vel);
        Some(Outgoing {
            payload: cdr::encode(&convert::twist_from_omni_cmd(&c)),
            attachment: self.cmd_vel.attachment(now_ns),
        })
    }

    /// A tubefleet `odom` payload as an `odom` sample; `None` when dropped.
    pub fn on_odom(&self, bytes: &[u8], now_ns: i64) -> Option<Outgoing> {
        let o: Odom = self.decoded(bytes)?;
        if !self.own(o.robot) {
            return None;
        }
        bump(&self.counters.odom);
        Some(Outgoing {
            payload: cdr::encode(&convert::odometry_from_odom(&o, &self.frames)),
            attachment: self.odom.attachment(now_ns),
        })
    }

    /// A tubefleet `plan` payload as a `plan` sample; `None` when dropped.
    pub fn on_plan(&self, bytes: &[u8], now_ns: i64) -> Option<Outgoing> {
        let p: PlanMsg = self.decoded(bytes)?;
        if p.fleet != self.tag {
            bump(&self.counters.foreign_fleet);
            return None;
        }
        if !self.own(p.robot) {
            return None;
        }
        bump(&self.counters.plan);
        Some(Outgoing {
            payload: cdr::encode(&convert::path_from_plan(&p, self.dt_us, &self.frames.world)),
            attachment: self.plan.attachment(now_ns),
        })
    }

    /// A CDR `goal_pose` payload as a tubefleet `goal` payload; `None` when dropped.
    pub fn on_goal_pose(&self, bytes: &[u8]) -> Option<Vec<u8>> {
        let ps: PoseStamped = match cdr::decode(bytes) {
            Ok(ps) => ps,
            Err(e) => {
                bump(&self.counters.goal_malformed);
                tracing::warn!(robot = self.robot, error = %e, "goal_pose dropped");
                return None;
            }
        };
        // A refused goal uses up its number too; the agent only needs them distinct.
        let seq = self.goal_seq.fetch_add(1, Ordering::Relaxed);
        match convert::goal_from_pose(
            &ps,
            &self.frames.world,
            self.workspace,
            self.tag,
            self.robot,
            seq,
        ) {
            Ok(g) => {
                bump(&self.counters.goals);
                tracing::info!(
                    robot = self.robot,
                    x = g.pose.x,
                    y = g.pose.y,
                    theta = g.pose.theta,
                    "goal from ROS 2"
                );
                Some(proto::encode(&g))
            }
            Err(e) => {
                bump(&self.counters.goal_refused);
                tracing::warn!(robot = self.robot, error = %e, "goal_pose refused");
                None
            }
        }
    }
}

/// Why the bridge could not start.
#[derive(Debug, thiserror::Error)]
#[error("zenoh: {0}")]
pub struct ZenohError(String);

fn zerr(e: zenoh::Error) -> ZenohError {
    ZenohError(e.to_string())
}

/// Nanoseconds since the UNIX epoch.
pub fn now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// The running bridge: every declaration it made on the session. Dropping it (or
/// closing the session) withdraws its tokens.
pub struct Bridge {
    links: Vec<Arc<RobotLink>>,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl core::fmt::Debug for Bridge {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Bridge")
            .field("links", &self.links)
            .finish()
    }
}

type Convert = fn(&RobotLink, &[u8], i64) -> Option<Outgoing>;

impl Bridge {
    /// Declares the bridge of every robot of `cfg` on `session`.
    ///
    /// # Errors
    /// [`ZenohError`] when a declaration fails.
    pub async fn start(session: &zenoh::Session, cfg: &BridgeConfig) -> Result<Self, ZenohError> {
        let zid = session.zid().to_string();
        let first_goal_seq = (now_ns() / 1_000_000) as u32;
        let mut links = Vec::new();
        let mut tokens = Vec::new();
        let mut subscribers = Vec::new();
        for (i, &robot) in cfg.robots.iter().enumerate() {
            let link = Arc::new(RobotLink::new(
                cfg,
                robot,
                &zid,
                i as u64 * RobotLink::IDS,
                first_goal_seq,
            ));
            // tubefleet → ROS 2.
            let forwards: [(String, &Endpoint, Convert); 3] = [
                (
                    keys::cmd(&cfg.fleet, robot),
                    &link.cmd_vel,
                    RobotLink::on_cmd,
                ),
                (
                    keys::odom(&cfg.fleet, robot),
                    &link.odom,
                    RobotLink::on_odom,
                ),
                (
                    keys::plan(&cfg.fleet, robot),
                    &link.plan,
                    RobotLink::on_plan,
                ),
            ];
            for (tf_key, ep, convert) in forwards {
                let publisher = session
                    .declare_publisher(ep.key.clone())
                    .congestion_control(zenoh::qos::CongestionControl::Drop)
                    .await
                    .map_err(zerr)?;
                let l = link.clone();
                let sub = session
                    .declare_subscriber(tf_key)
                    .callback(move |s| {
                        let bytes = s.payload().to_bytes();
                        if let Some(out) = convert(&l, &bytes, now_ns()) {
                            let put = publisher
                                .put(out.payload)
                                .attachment(out.attachment.to_vec())
                                .wait();
                            if let Err(e) = put {
                                tracing::warn!(robot = l.robot, error = %e, "ROS 2 publish failed");
                            }
                        }
                    })
                    .await
                    .map_err(zerr)?;
                subscribers.push(sub);
            }
            // ROS 2 → tubefleet.
            let goal_pub = session
                .declare_publisher(keys::goal(&cfg.fleet, robot))
                .await
                .map_err(zerr)?;
            let l = link.clone();
            let sub = session
                .declare_subscriber(link.goal_pose.key.clone())
                .callback(move |s| {
                    if let Some(goal) = l.on_goal_pose(&s.payload().to_bytes()) {
                        if let Err(e) = goal_pub.put(goal).wait() {
                            tracing::warn!(robot = l.robot, error = %e, "goal publish failed");
                        }
                    }
                })
                .await
                .map_err(zerr)?;
            subscribers.push(sub);
            // The graph: the node first, then its endpoints.
            for token in [
                link.node.token(),
                link.cmd_vel.token.clone(),
                link.odom.token.clone(),
                link.plan.token.clone(),
                link.goal_pose.token.clone(),
            ] {
                tokens.push(
                    session
                        .liveliness()
                        .declare_token(token)
                        .await
                        .map_err(zerr)?,
                );
            }
            tracing::info!(robot, namespace = %link.node.namespace, "bridged");
            links.push(link);
        }
        Ok(Self {
            links,
            _tokens: tokens,
            _subscribers: subscribers,
        })
    }

    /// The links, one per robot.
    pub fn links(&self) -> &[Arc<RobotLink>] {
        &self.links
    }

    /// The counts of `robot`'s link.
    pub fn counts(&self, robot: u32) -> Option<Counts> {
        self.links
            .iter()
            .find(|l| l.robot == robot)
            .map(|l| l.counts())
    }
}
