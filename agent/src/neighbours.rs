//! What a networked agent knows of the other robots: their latest plans as received over
//! Zenoh, their presence (liveliness tokens), and which role each takes in this tick's
//! Stage 2. Pure: payloads and tick indices in, neighbour list and counters out, so the
//! rules below are tested without a network.
//!
//! Rules (all per neighbour, at tick `k` of the shared clock):
//! - **Punctual**: it published a plan made at tick `k − 1` → [`NeighbourRole::Cooperative`];
//!   this is the pair of plans both robots hold, so the shared-separation rows hold
//!   when both solve at once (DESIGN.md, "Safety when everyone solves at once").
//!   A plan from tick `k` (the neighbour ticked a little earlier) is kept beside it: the
//!   last three plans are held and the one from `k − 1` is chosen.
//! - **Late**: its newest plan is from `k − 1 − m`, m ≥ 1 → [`NeighbourRole::Late`] with
//!   `m·v_max·dt + v_max·dt` (how far the neighbour may have strayed from that plan
//!   since), and the tick counts one late plan. The controller keeps clear of wherever
//!   the neighbour's missing plans can be, against that neighbour only (`tubefleet_mpc`
//!   `coupling`, "Late neighbours"): the neighbour is alive and solving, either against
//!   this robot's previous plan (which it got), keeping to its half of the gap, or under
//!   the same rows (it did not get it either). Keeping clear of its older plan as an
//!   obstacle is not enough: it is not following that plan, and both robots could move
//!   into the same gap. A robot whose token is there but none of whose plans has arrived
//!   yet (its first tick's announcement was lost) is `Late` with an infinite margin: it
//!   may be anywhere, and the tick holds its course.
//! - **Stale**: no plan for more than `stale_after` ticks, or its token is **gone** →
//!   an obstacle held where it stands when its gateway's command timeout stops it (a
//!   stale robot whose token is still there is also `Late`: it may be alive and
//!   driving, its plans late, so this robot keeps clear of where it can be as well;
//!   treated as stopped only, over 20 % loss with a starved CPU, a robot that drove
//!   came to 0.15 m): the
//!   last command it can have received is the first input of its last plan, which its
//!   gateway keeps applying, so the hold point is that input (recovered from the plan's
//!   first two states) applied from the plan's first state for `stop_after` seconds —
//!   not the plan's own point at that time, which assumes inputs that were never sent
//!   (up to 0.2 m off when the robot was speeding up or braking). Inflated by
//!   `v_max·dt` for the timing and the feedback term. When plans it can have made
//!   before its token went never arrived (m ≥ 1 of them, lost on the way), only the
//!   first input of its last plan is known: it is held at that plan's second state,
//!   inflated as well by how far it can drive from there, v_max·((m − 1)·dt +
//!   stop_after) — a lost plan may have turned it anywhere (0.3 m at 5 Hz with the
//!   default timeout). A gone robot
//!   stays an obstacle for `gone_hold` ticks (default 300 = 60 s at 5 Hz), then is
//!   forgotten; it comes back as soon as its token and fresh plans reappear.
//! - Payloads that fail to decode, come from a protocol version this agent cannot read
//!   (newer than its own, or older than N − 1) or from another fleet, claim another
//!   robot's id than their key's, or have the wrong length are dropped and counted;
//!   they never reach the controller. Plans of version N − 1 are taken, and their
//!   senders listed ([`NeighbourTable::older_senders`]; the agent warns once per robot)
//!   so that a rolling upgrade shows which robots are still to be flashed.

use std::collections::BTreeMap;

use tubefleet_proto::{decode_versioned, Counters, DecodeError, PlanMsg};

use tubefleet_mpc::model::{wrap_angle, State};
use tubefleet_mpc::{NeighbourRole, Plan};

/// Tunables of the neighbour rules; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourRules {
    /// Horizon N (a plan has N + 1 points).
    pub horizon: usize,
    /// Sampling period [s].
    pub dt: f64,
    /// Largest speed any robot can have [m/s].
    pub v_max: f64,
    /// Ticks without a plan after which a live neighbour is treated as stopped.
    pub stale_after: u64,
    /// Seconds after its last plan at which a stopped neighbour stands still (its
    /// gateway's command timeout plus the command's latency).
    pub stop_after: f64,
    /// Ticks a gone neighbour stays an obstacle.
    pub gone_hold: u64,
    /// Robots may move sideways (`model = "omni3"`): where a stopped neighbour stands is
    /// continued as a constant body twist (v_x, v_y, ω), not a unicycle's arc.
    pub lateral: bool,
}

impl NeighbourRules {
    /// The rules an agent uses for scenario `s`, whose gateways stop a robot
    /// `stop_after` seconds after its last command.
    pub fn for_scenario(s: &crate::scenario::Scenario, stop_after: f64) -> Self {
        Self {
            horizon: s.horizon,
            dt: s.dt,
            v_max: s.max_speed(),
            stale_after: 5,
            stop_after,
            gone_hold: (60.0 / s.dt).ceil() as u64,
            lateral: s.model != crate::scenario::ModelName::Unicycle,
        }
    }
}

#[derive(Debug, Clone)]
struct Entry {
    /// Newest last, at most three.
    plans: Vec<Plan>,
    alive: bool,
    gone_at: Option<u64>,
}

/// A neighbour for this tick, owned (the agent builds [`tubefleet_mpc::Neighbour`]s from these).
#[derive(Debug, Clone, PartialEq)]
pub struct TickNeighbour {
    /// Robot id.
    pub id: u32,
    /// The plan used.
    pub plan: Plan,
    /// Its role.
    pub role: NeighbourRole,
}

impl TickNeighbour {
    /// The controller's view of this neighbour, borrowing its plan.
    pub fn neighbour(&self) -> tubefleet_mpc::Neighbour<'_> {
        tubefleet_mpc::Neighbour {
            id: self.id,
            plan: &self.plan,
            role: self.role,
        }
    }
}

/// The neighbour table of one agent.
#[derive(Debug, Clone)]
pub struct NeighbourTable {
    fleet_tag: u32,
    own_id: u32,
    rules: NeighbourRules,
    entries: BTreeMap<u32, Entry>,
    counters: Counters,
    /// Robots whose plans came in an older protocol version (rolling upgrade), with the
    /// version last seen.
    older: BTreeMap<u32, u8>,
}

/// Why a payload was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dropped {
    /// Not a valid plan payload.
    Malformed(DecodeError),
    /// Another protocol version.
    WrongVersion,
    /// Another fleet's tag.
    ForeignFleet,
    /// The payload's robot id is not its key's, or is our own.
    Spoofed,
}

impl NeighbourTable {
    /// An empty table for robot `own_id` of the fleet tagged `fleet_tag`.
    pub fn new(fleet_tag: u32, own_id: u32, rules: NeighbourRules) -> Self {
        Self {
            fleet_tag,
            own_id,
            rules,
            entries: BTreeMap::new(),
            counters: Counters::default(),
            older: BTreeMap::new(),
        }
    }

    /// Robots whose latest plan came in an older protocol version than this agent's
    /// (still decoded: `proto` reads version N − 1), with that version: the robots of a
    /// rolling upgrade that are still to be flashed.
    pub fn older_senders(&self) -> &BTreeMap<u32, u8> {
        &self.older
    }

    /// Counters so far (the agent adds its own before publishing them).
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Takes a payload received on the plan key of robot `key_robot`; returns the
    /// sender's stamp [µs since the Unix epoch].
    ///
    /// # Errors
    /// [`Dropped`] when the payload is not used (and counted).
    pub fn on_plan(&mut self, key_robot: u32, bytes: &[u8]) -> Result<u64, Dropped> {
        let r = self.check_plan(key_robot, bytes);
        match r {
            Err(Dropped::Malformed(_)) => self.counters.malformed += 1,
            Err(Dropped::WrongVersion) => self.counters.wrong_version += 1,
            Err(Dropped::ForeignFleet) => self.counters.foreign_fleet += 1,
            Err(Dropped::Spoofed) => self.counters.spoofed += 1,
            Ok((plan, stamp, version)) => {
                if version < tubefleet_proto::PROTOCOL_VERSION {
                    self.older.insert(key_robot, version);
                } else {
                    self.older.remove(&key_robot);
                }
                let e = self.entries.entry(key_robot).or_insert_with(|| Entry {
                    plans: Vec::new(),
                    alive: false,
                    gone_at: None,
                });
                if e.plans.iter().all(|p| p.k != plan.k) {
                    e.plans.push(plan);
                    e.plans.sort_by_key(|p| p.k);
                    if e.plans.len() > 3 {
                        e.plans.remove(0);
                    }
                }
                return Ok(stamp);
            }
        }
        r.map(|(_, stamp, _)| stamp)
    }

    fn check_plan(&self, key_robot: u32, bytes: &[u8]) -> Result<(Plan, u64, u8), Dropped> {
        let decoded = decode_versioned::<PlanMsg>(bytes).map_err(|e| match e {
            DecodeError::Version(_) => Dropped::WrongVersion,
            e => Dropped::Malformed(e),
        })?;
        let (msg, version) = (decoded.msg, decoded.version);
        if msg.fleet != self.fleet_tag {
            return Err(Dropped::ForeignFleet);
        }
        if msg.robot != key_robot || msg.robot == self.own_id {
            return Err(Dropped::Spoofed);
        }
        if msg.deltas.len() != self.rules.horizon {
            return Err(Dropped::Malformed(DecodeError::Malformed));
        }
        let states = msg.states();
        let plan = Plan {
            k: msg.k,
            inputs: vec![[0.0; 3]; states.len().saturating_sub(1)],
            states,
            parked: msg.is_parked(),
        };
        Ok((plan, msg.stamp_us, version))
    }

    /// A liveliness token of robot `robot` appeared (`alive`) or went away, at tick `k`.
    pub fn on_presence(&mut self, robot: u32, alive: bool, k: u64) {
        if robot == self.own_id {
            return;
        }
        let e = self.entries.entry(robot).or_insert_with(|| Entry {
            plans: Vec::new(),
            alive,
            gone_at: None,
        });
        if alive {
            e.alive = true;
            e.gone_at = None;
        } else if e.alive || e.gone_at.is_none() {
            e.alive = false;
            e.gone_at = Some(k);
            self.counters.lost_neighbours += 1;
        }
    }

    /// Robots currently holding a liveliness token.
    pub fn alive(&self) -> impl Iterator<Item = u32> + '_ {
        self.entries
            .iter()
            .filter(|(_, e)| e.alive)
            .map(|(id, _)| *id)
    }

    /// How many robots would be late at tick `k` although they were punctual at tick
    /// `k − 1`: alive, not gone, holding a plan from `k − 2` but none from `k − 1`.
    /// Their plan is most likely on its way (a retransmission over a lossy link, a
    /// sender that ticked a little late), and worth a short wait before solving:
    /// every robot that is late holds this robot's course. Robots silent for longer
    /// are not waited for. Counts nothing.
    pub fn awaited(&self, k: u64) -> usize {
        if k < 2 {
            return 0;
        }
        self.entries
            .values()
            .filter(|e| e.alive && e.gone_at.is_none())
            .filter(|e| {
                let has = |kk: u64| e.plans.iter().any(|p| p.k == kk);
                has(k - 2) && !has(k - 1)
            })
            .count()
    }

    /// The neighbours for tick `k`, per the module rules; counts late plans.
    pub fn for_tick(&mut self, k: u64) -> Vec<TickNeighbour> {
        let r = self.rules;
        let step = r.v_max * r.dt;
        let mut out = Vec::new();
        let mut late = 0;
        self.entries.retain(|_, e| match e.gone_at {
            Some(g) => k.saturating_sub(g) <= r.gone_hold,
            None => true,
        });
        for (&id, e) in &self.entries {
            let Some(newest) = e.plans.iter().rev().find(|p| p.k < k).or(e.plans.first()) else {
                if e.alive {
                    // Alive but no plan yet (its announcement was lost): it may be
                    // anywhere, and it may hold a plan of ours.
                    late += 1;
                    out.push(TickNeighbour {
                        id,
                        plan: Plan::stationary(k, [0.0; 3], r.horizon),
                        role: NeighbourRole::Late {
                            extra_margin: f64::INFINITY,
                        },
                    });
                }
                continue;
            };
            let punctual = e.plans.iter().find(|p| p.k + 1 == k);
            let gone = e.gone_at.is_some();
            let stale = k.saturating_sub(newest.k) > r.stale_after;
            if let (Some(p), false) = (punctual, gone) {
                out.push(TickNeighbour {
                    id,
                    plan: p.clone(),
                    role: NeighbourRole::Cooperative,
                });
                continue;
            }
            if gone || stale {
                // Stopped where its gateway's timeout leaves it. Its plans from after
                // `newest` up to the tick before its token went may have been sent and
                // lost; then only `newest`'s first input is known.
                let lost = e
                    .gone_at
                    .map_or(0, |g| g.saturating_sub(1).saturating_sub(newest.k))
                    .min(r.stale_after);
                let (hold, extra) = if lost == 0 {
                    let stop = if r.lateral {
                        stop_point_lateral(newest, r.dt, r.stop_after)
                    } else {
                        stop_point(newest, r.dt, r.stop_after)
                    };
                    (stop, step)
                } else {
                    let s1 = newest.states.get(1).or(newest.states.last());
                    let reach = r.v_max * ((lost - 1) as f64 * r.dt + r.stop_after);
                    (s1.copied().unwrap_or_default(), step + reach)
                };
                let mut plan = newest.clone();
                let n = plan.states.len();
                plan.k = k;
                plan.states = vec![hold; n];
                out.push(TickNeighbour {
                    id,
                    plan,
                    role: NeighbourRole::Obstacle {
                        extra_margin: extra,
                    },
                });
            }
            if !gone {
                // Late, or silent while its token is there: it may be driving, its plans
                // late (a starved CPU, a lossy link), and solving against ours. So this
                // robot keeps clear of where its missing plans can be (a silent one also
                // as an obstacle where it would have stopped, so that a fallback brakes
                // before it).
                late += 1;
                let m = k.saturating_sub(1).saturating_sub(newest.k) as f64;
                out.push(TickNeighbour {
                    id,
                    plan: newest.clone(),
                    role: NeighbourRole::Late {
                        extra_margin: (m + 1.0) * step,
                    },
                });
            }
        }
        self.counters.late_plans += late;
        out
    }
}

/// Where a robot stops that keeps the first input of `plan` for `after` seconds from the
/// plan's first state: the input is recovered from the first two states (an arc of a
/// unicycle over `dt`), then the arc is continued. A plan of one state stays put.
fn stop_point(plan: &Plan, dt: f64, after: f64) -> State {
    let (Some(s0), Some(s1)) = (plan.states.first(), plan.states.get(1)) else {
        return plan.state_at(plan.k);
    };
    let dth = wrap_angle(s1[2] - s0[2]);
    let omega = dth / dt;
    let chord = (s1[0] - s0[0]).hypot(s1[1] - s0[1]);
    let half = 0.5 * dth;
    let arc = if half.abs() < 1e-9 {
        chord
    } else {
        chord * half / half.sin()
    };
    let dir = s0[2] + half;
    let forward = (s1[0] - s0[0]) * dir.cos() + (s1[1] - s0[1]) * dir.sin() >= 0.0;
    let v = if forward { arc / dt } else { -arc / dt };
    let th = s0[2] + omega * after;
    let (x, y) = if (omega * after).abs() < 1e-9 {
        (
            s0[0] + v * after * s0[2].cos(),
            s0[1] + v * after * s0[2].sin(),
        )
    } else {
        (
            s0[0] + v / omega * (th.sin() - s0[2].sin()),
            s0[1] - v / omega * (th.cos() - s0[2].cos()),
        )
    };
    [x, y, wrap_angle(th)]
}

/// [`stop_point`] of a robot that can move sideways: the first two states give the
/// constant body twist (v_x, v_y, ω) that joins them in `dt` (exactly: the displacement of
/// a constant twist over t is R(θ₀) t·sinc(ωt/2) R(ωt/2) v), which is continued for
/// `after` seconds. A unicycle's arc is the case v_y = 0.
fn stop_point_lateral(plan: &Plan, dt: f64, after: f64) -> State {
    let (Some(s0), Some(s1)) = (plan.states.first(), plan.states.get(1)) else {
        return plan.state_at(plan.k);
    };
    let omega = wrap_angle(s1[2] - s0[2]) / dt;
    // t·sinc(ωt/2) and the rotation by ωt/2 of the displacement over t.
    let gain = |t: f64| {
        let a = 0.5 * omega * t;
        if a.abs() < 1e-9 {
            t
        } else {
            t * a.sin() / a
        }
    };
    let (s, c) = s0[2].sin_cos();
    let (dx, dy) = (s1[0] - s0[0], s1[1] - s0[1]);
    // Body frame at s0, then undo R(ω dt / 2) and the gain: the body velocity.
    let (bx, by) = (c * dx + s * dy, -s * dx + c * dy);
    let (sh, ch) = (0.5 * omega * dt).sin_cos();
    let g = gain(dt);
    let (vx, vy) = ((ch * bx + sh * by) / g, (-sh * bx + ch * by) / g);
    // Displacement over `after`, rotated back to the world frame.
    let (sa, ca) = (0.5 * omega * after).sin_cos();
    let ga = gain(after);
    let (px, py) = (ga * (ca * vx - sa * vy), ga * (sa * vx + ca * vy));
    [
        s0[0] + c * px - s * py,
        s0[1] + s * px + c * py,
        wrap_angle(s0[2] + omega * after),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use tubefleet_proto::{encode, fleet_tag};

    const N: usize = 4;

    fn rules() -> NeighbourRules {
        NeighbourRules {
            horizon: N,
            dt: 0.2,
            v_max: 0.5,
            stale_after: 5,
            stop_after: 0.4,
            gone_hold: 10,
            lateral: false,
        }
    }

    fn payload(fleet: &str, robot: u32, k: u64, x0: f64) -> Vec<u8> {
        let states: Vec<[f64; 3]> = (0..=N).map(|i| [x0 + 0.1 * i as f64, 0.0, 0.0]).collect();
        encode(&PlanMsg::new(fleet_tag(fleet), robot, k, 0, 0, &states).expect("plan"))
    }

    fn table() -> NeighbourTable {
        NeighbourTable::new(fleet_tag("f"), 1, rules())
    }

    #[test]
    fn punctual_plans_are_cooperative_and_the_k_minus_1_plan_is_chosen() {
        let mut t = table();
        t.on_presence(2, true, 0);
        t.on_plan(2, &payload("f", 2, 9, 0.0)).expect("ok");
        t.on_plan(2, &payload("f", 2, 10, 0.5)).expect("ok");
        let n = t.for_tick(10);
        assert_eq!(n.len(), 1);
        assert_eq!(n[0].role, NeighbourRole::Cooperative);
        assert_eq!(n[0].plan.k, 9);
        assert_eq!(t.counters().late_plans, 0);
    }

    #[test]
    fn late_plans_are_late_with_how_far_the_robot_may_have_strayed_and_are_counted() {
        let mut t = table();
        t.on_presence(2, true, 0);
        t.on_plan(2, &payload("f", 2, 7, 0.0)).expect("ok");
        let n = t.for_tick(10);
        match n[0].role {
            NeighbourRole::Late { extra_margin } => {
                assert!((extra_margin - 3.0 * 0.1).abs() < 1e-12)
            }
            r => panic!("{r:?}"),
        }
        assert_eq!(t.counters().late_plans, 1);
    }

    #[test]
    fn only_a_plan_that_just_went_missing_is_awaited() {
        let mut t = table();
        for id in [2, 3, 4, 5] {
            t.on_presence(id, true, 0);
        }
        // 2: punctual. 3: its k − 1 plan is missing, k − 2 is there. 4: silent for
        // three ticks. 5: the same as 3 but its token is gone.
        for k in [7, 8, 9] {
            t.on_plan(2, &payload("f", 2, k, 0.0)).expect("ok");
        }
        for k in [7, 8] {
            t.on_plan(3, &payload("f", 3, k, 0.0)).expect("ok");
            t.on_plan(5, &payload("f", 5, k, 0.0)).expect("ok");
        }
        t.on_plan(4, &payload("f", 4, 6, 0.0)).expect("ok");
        t.on_presence(5, false, 9);
        assert_eq!(t.awaited(10), 1);
        let before = t.counters();
        t.on_plan(3, &payload("f", 3, 9, 0.0)).expect("ok");
        assert_eq!(t.awaited(10), 0);
        assert_eq!(
            t.counters().late_plans,
            before.late_plans,
            "awaiting counts nothing"
        );
        // At tick 0 and 1 nothing can be awaited.
        assert_eq!(table().awaited(0), 0);
        assert_eq!(table().awaited(1), 0);
    }

    #[test]
    fn a_live_robot_none_of_whose_plans_arrived_may_be_anywhere() {
        let mut t = table();
        t.on_presence(2, true, 0);
        t.on_presence(3, false, 0);
        let n = t.for_tick(1);
        assert_eq!(n.len(), 1, "{n:?}");
        assert_eq!(n[0].id, 2);
        assert_eq!(
            n[0].role,
            NeighbourRole::Late {
                extra_margin: f64::INFINITY
            }
        );
        assert_eq!(t.counters().late_plans, 1);
    }

    #[test]
    fn a_silent_robot_whose_token_is_there_is_an_obstacle_and_late_too() {
        let mut t = table();
        t.on_presence(2, true, 0);
        t.on_plan(2, &payload("f", 2, 3, 0.0)).expect("ok");
        let n = t.for_tick(10);
        assert_eq!(n.len(), 2, "{n:?}");
        assert!(matches!(n[0].role, NeighbourRole::Obstacle { .. }));
        assert!(matches!(n[1].role, NeighbourRole::Late { .. }));
        assert_eq!(n[1].plan.k, 3);
        // Once its token has gone it is an obstacle only.
        t.on_presence(2, false, 10);
        let n = t.for_tick(11);
        assert_eq!(n.len(), 1, "{n:?}");
        assert!(matches!(n[0].role, NeighbourRole::Obstacle { .. }));
    }

    #[test]
    fn a_gone_robot_stays_an_obstacle_where_it_stops_then_is_forgotten() {
        let mut t = table();
        t.on_presence(2, true, 0);
        t.on_plan(2, &payload("f", 2, 3, 0.0)).expect("ok");
        t.on_presence(2, false, 4);
        assert_eq!(t.counters().lost_neighbours, 1);
        let n = t.for_tick(4);
        assert!(matches!(n[0].role, NeighbourRole::Obstacle { .. }));
        // Held where its first input (0.5 m/s) for stop_after = 0.4 s leaves it: x 0.2.
        assert!(n[0].plan.states.iter().all(|s| (s[0] - 0.2).abs() < 0.003));
        assert_eq!(t.for_tick(14).len(), 1);
        assert!(t.for_tick(15).is_empty());
    }

    #[test]
    fn the_stop_point_continues_the_last_command_not_the_plan() {
        use crate::scenario::Integrator;
        use tubefleet_mpc::model::step;
        // A robot turning at (0.4 m/s, 1.5 rad/s) whose plan brakes after the first step.
        let u = [0.4, 1.5, 0.0];
        let s0 = [1.0, 2.0, 0.3];
        let s1 = step(&s0, &u, 0.2, Integrator::Rk4);
        let plan = Plan {
            k: 7,
            states: vec![s0, s1, s1, s1],
            inputs: vec![u, [0.0; 3], [0.0; 3]],
            parked: false,
        };
        let mut want = s0;
        for _ in 0..60 {
            want = step(&want, &u, 0.01, Integrator::Rk4);
        }
        let got = stop_point(&plan, 0.2, 0.6);
        assert!(
            (got[0] - want[0]).hypot(got[1] - want[1]) < 1e-6,
            "{got:?} vs {want:?}"
        );
        assert!(wrap_angle(got[2] - want[2]).abs() < 1e-9);
        // The plan's own point would be 0.16 m short of where the robot is.
        assert!((s1[0] - want[0]).hypot(s1[1] - want[1]) > 0.15);
        // Standing still stays still; reversing is continued backwards.
        let still = Plan::stationary(3, s0, 3);
        assert_eq!(stop_point(&still, 0.2, 0.6), s0);
        let back = step(&s0, &[-0.2, 0.0], 0.2, Integrator::Rk4);
        let rev = Plan {
            k: 0,
            states: vec![s0, back],
            inputs: vec![[-0.2, 0.0, 0.0]],
            parked: false,
        };
        let got = stop_point(&rev, 0.2, 0.6);
        assert!((got[0] - (s0[0] - 0.12 * s0[2].cos())).abs() < 1e-9);
    }

    #[test]
    fn an_omni_robot_is_continued_sideways_as_well() {
        use tubefleet_mpc::{Integrator, Omni3, RobotModel};
        let m = RobotModel::Omni3(Omni3 {
            wheel_radius: 0.03,
            base_radius: 0.15,
            wheel_speed_max: 20.0,
        });
        // Mostly sideways while turning.
        let u = [0.1, 1.0, 0.3];
        let s0 = [1.0, 2.0, 0.3];
        let s1 = m.step(&s0, &u, 0.2, Integrator::Rk4);
        let plan = Plan {
            k: 7,
            states: vec![s0, s1, s1, s1],
            inputs: vec![u, [0.0; 3], [0.0; 3]],
            parked: false,
        };
        let mut want = s0;
        for _ in 0..60 {
            want = m.step(&want, &u, 0.01, Integrator::Rk4);
        }
        let got = stop_point_lateral(&plan, 0.2, 0.6);
        assert!(
            (got[0] - want[0]).hypot(got[1] - want[1]) < 1e-5,
            "{got:?} vs {want:?}"
        );
        assert!(wrap_angle(got[2] - want[2]).abs() < 1e-9);
        // The unicycle rule would have continued it along its heading instead.
        let uni = stop_point(&plan, 0.2, 0.6);
        assert!((uni[0] - want[0]).hypot(uni[1] - want[1]) > 0.05);
        // A unicycle's own arc is the case v_y = 0.
        let a = [0.4, 1.5];
        let t1 = tubefleet_mpc::model::step(&s0, &a, 0.2, Integrator::Rk4);
        let arc = Plan {
            k: 0,
            states: vec![s0, t1],
            inputs: vec![[0.4, 1.5, 0.0]],
            parked: false,
        };
        let (p, q) = (
            stop_point(&arc, 0.2, 0.6),
            stop_point_lateral(&arc, 0.2, 0.6),
        );
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-6, "{p:?} vs {q:?}");
    }

    #[test]
    fn a_robot_whose_last_plan_may_be_lost_is_held_where_it_can_have_driven() {
        // Plan of tick 3 at 0.5 m/s along x; the token goes at tick 5, so a plan of tick
        // 4 may have been sent and lost: known up to its second state (x 0.1), then it
        // may have driven anywhere within v_max·stop_after = 0.2 m.
        let mut t = table();
        t.on_presence(2, true, 0);
        t.on_plan(2, &payload("f", 2, 3, 0.0)).expect("ok");
        t.on_presence(2, false, 5);
        let n = t.for_tick(5);
        let NeighbourRole::Obstacle { extra_margin } = n[0].role else {
            panic!("{:?}", n[0].role)
        };
        assert!(n[0].plan.states.iter().all(|s| (s[0] - 0.1).abs() < 0.003));
        assert!((extra_margin - (0.1 + 0.2)).abs() < 1e-9, "{extra_margin}");
        // Two plans unaccounted for: one more step of driving.
        t.on_presence(2, true, 6);
        t.on_presence(2, false, 6);
        let NeighbourRole::Obstacle { extra_margin } = t.for_tick(6)[0].role else {
            panic!()
        };
        assert!((extra_margin - (0.1 + 0.3)).abs() < 1e-9, "{extra_margin}");
    }

    #[test]
    fn bad_payloads_are_dropped_and_counted() {
        let mut t = table();
        assert!(matches!(
            t.on_plan(2, &[tubefleet_proto::PROTOCOL_VERSION, 6, 0xff]),
            Err(Dropped::Malformed(_))
        ));
        let good = payload("f", 2, 1, 0.0);
        assert!(matches!(
            t.on_plan(2, &good[..good.len() - 2]),
            Err(Dropped::Malformed(_))
        ));
        let mut v = good.clone();
        v[0] = tubefleet_proto::PROTOCOL_VERSION + 1;
        assert_eq!(t.on_plan(2, &v), Err(Dropped::WrongVersion));
        assert_eq!(
            t.on_plan(2, &payload("other", 2, 1, 0.0)),
            Err(Dropped::ForeignFleet)
        );
        assert_eq!(t.on_plan(3, &good), Err(Dropped::Spoofed));
        assert_eq!(
            t.on_plan(1, &payload("f", 1, 1, 0.0)),
            Err(Dropped::Spoofed)
        );
        let c = t.counters();
        assert_eq!(
            (c.malformed, c.wrong_version, c.foreign_fleet, c.spoofed),
            (2, 1, 1, 2)
        );
        assert!(t.for_tick(2).is_empty(), "nothing bad reached the table");
    }

    /// A rolling upgrade: a neighbour still on protocol version N − 1 is read (its plan
    /// layout is the same) and listed as an older sender until it speaks ours.
    #[test]
    fn plans_of_the_previous_protocol_version_are_taken_and_their_senders_listed() {
        let mut t = table();
        t.on_presence(2, true, 0);
        let mut old = payload("f", 2, 9, 0.0);
        old[0] = tubefleet_proto::PROTOCOL_VERSION - 1;
        assert!(t.on_plan(2, &old).is_ok());
        let n = t.for_tick(10);
        assert_eq!((n.len(), n[0].plan.k), (1, 9));
        assert_eq!(
            t.older_senders().get(&2),
            Some(&(tubefleet_proto::PROTOCOL_VERSION - 1))
        );
        assert_eq!(t.counters().wrong_version, 0);
        t.on_plan(2, &payload("f", 2, 10, 0.0)).expect("ok");
        assert!(t.older_senders().is_empty(), "upgraded");
    }
}
