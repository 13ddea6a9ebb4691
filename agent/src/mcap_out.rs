//! `run.mcap`: a run as an [MCAP](https://mcap.dev) file that opens in Foxglove, written
//! beside `trace.csv` by every `fleet sim`, `fleet run` and `fleet record`
//! ([`crate::output::write_all`]).
//!
//! # Encoding and time
//! Every channel has `message_encoding = "json"` and a schema with
//! `schema_encoding = "jsonschema"`; the well-known ones carry Foxglove's names
//! (`foxglove.PoseInFrame`, …) so that the stock 3D, Plot and Log panels show them without
//! set-up. Chunks are uncompressed. A message's log time (and publish time, and the
//! `timestamp` field inside it) is the trace's simulated time `t` after a fixed epoch,
//! [`EPOCH_UNIX_S`] = 2000-01-01T00:00:00Z: the sample at `t = 1.2` s is logged at
//! 946 684 801.2 s Unix time, in nanoseconds rounded to the nearest. (`fleet run` records
//! on the same tick grid, so its file has the same time base.) Positions are in metres
//! in the frame `world`, the scenario's plane at z = 0; a heading θ is the rotation
//! about z, the quaternion (0, 0, sin θ/2, cos θ/2).
//!
//! # Channels
//! | topic | schema | messages |
//! |---|---|---|
//! | `/world` | `foxglove.SceneUpdate` | one at the first sample: the workspace rectangle (entity `workspace`), each obstacle as a disc with its `d_safe` ring (`obstacle_<i>`, scenario order from 0) |
//! | `/goals` | `foxglove.SceneUpdate` | one at the first sample: per robot its goal (`goal_<id>`): a disc of radius `goal_tolerance`, an arrow along the goal heading, the robot id as text |
//! | `/robot_<id>/pose` | `foxglove.PoseInFrame` | one per `trace.csv` row of that robot (every tick and the final sample), the true pose x, y, θ |
//! | `/tf` | `foxglove.FrameTransform` | the same samples as `world` → `robot_<id>`, so a panel can follow a robot |
//! | `/robot_<id>/footprint` | `foxglove.SceneUpdate` | the same samples: entity `robot_<id>` at the pose, the footprint disc of radius g_min/2 (two footprints touch at g_min), an arrow along the heading and, under DI-DTMPC, the tube ring of radius g_min/2 + r_p (r_p the position tube radius of `Tube::design`) |
//! | `/robot_<id>/warm_start` | `foxglove.PosesInFrame` | each Stage-1 warm start the run kept (`fleet sim --warm-start-every`, ticks 0, n, 2n, …), at the tick it was made: its N + 1 nominal poses; none for `fleet run` |
//! | `/robot_<id>/plan` | `foxglove.PosesInFrame` | the Stage-2 plan of every tick of that robot (one per `/robot_<id>/tick` message in `fleet sim`; `fleet run` and `fleet record`: each plan the recorder received from the agent over Zenoh, at the tick it was made), its N + 1 nominal poses x*[k\|k], …, x*[k+N\|k]; the first is the nominal start, within r_p of the true pose (equal to it under DMPC) when the tick solved, the previous plan's second pose when it fell back |
//! | `/robot_<id>/tick` | `tubefleet.Tick` | one per tick of that robot (not the final sample): `stage1_ms`, `stage2_ms`, `v`, `omega`, `coupled`, `fallback`, `fallback_reason` (solve times and inputs as in `trace.csv`, `null` where a `fleet run` got no status) |
//! | `/distances` | `tubefleet.Distances` | in continuous time, `metrics::ARC_POINTS` a period (every tenth one at a tick): `min` and per pair (`a` < `b` in scenario order) the distance between the two positions |
//! | `/fallbacks` | `foxglove.Log` | one `WARNING` per fallback tick (the same list as `summary.json`'s `fallbacks`), `name` = `robot_<id>` |
//!
//! In the Plot panel, `/robot_1/tick.stage2_ms` is robot 1's Stage-2 solve time and
//! `/distances.pairs[:]{a==1}{b==2}.distance` the distance of robots 1 and 2.
//!
//! The Stage-1 warm starts are only the sampled ones (`--warm-start-every`); the Stage-2
//! plans are all of them (`sim::SimResult::plans`). The distances are the sample ones;
//! `summary.json` has the continuous-time minima.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use mcap::records::MessageHeader;
use mcap::write::{WriteOptions, Writer};
use serde_json::{json, Value};

use crate::scenario::{ControllerKind, Scenario};
use crate::sim::{SimResult, TickRecord};
use crate::summary::pair_distances;
use crate::trace::tick_time;
use tubefleet_mpc::{TickStatus, Tube};

/// The epoch of the file's log times: 2000-01-01T00:00:00Z as Unix time [s]. A sample at
/// simulated time `t` is logged at `EPOCH_UNIX_S + t`.
pub const EPOCH_UNIX_S: u64 = 946_684_800;

/// The fixed frame every position is in.
pub const WORLD_FRAME: &str = "world";

/// Why `run.mcap` could not be written.
#[derive(Debug, thiserror::Error)]
pub enum McapOutError {
    /// The MCAP writer failed (I/O included).
    #[error("{0}")]
    Mcap(#[from] mcap::McapError),
    /// A message could not be serialised.
    #[error("cannot serialise a message: {0}")]
    Json(#[from] serde_json::Error),
}

/// Log time [ns] of simulated time `t` [s]: [`EPOCH_UNIX_S`] + t, rounded to the
/// nanosecond (a negative or non-finite `t` counts as 0).
pub fn log_time_ns(t: f64) -> u64 {
    let t_ns = if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    };
    EPOCH_UNIX_S * 1_000_000_000 + t_ns
}

pub(crate) fn stamp(ns: u64) -> Value {
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

// ---------------------------------------------------------------------------------------
#[path = "mcap_schemas.rs"]
mod schemas;
pub(crate) use schemas::schema;

// ---------------------------------------------------------------------------------------
// Messages.

fn position(x: f64, y: f64) -> Value {
    json!({ "x": x, "y": y, "z": 0.0 })
}

fn yaw(theta: f64) -> Value {
    let h = 0.5 * theta;
    json!({ "x": 0.0, "y": 0.0, "z": h.sin(), "w": h.cos() })
}

fn pose(x: f64, y: f64, theta: f64) -> Value {
    json!({ "position": position(x, y), "orientation": yaw(theta) })
}

fn rgba(c: [f64; 4]) -> Value {
    json!({ "r": c[0], "g": c[1], "b": c[2], "a": c[3] })
}

/// A colour per robot (by its index in the scenario), the plots' palette in spirit.
fn robot_color(i: usize, alpha: f64) -> [f64; 4] {
    const PALETTE: [[f64; 3]; 8] = [
        [0.12, 0.47, 0.71],
        [1.00, 0.50, 0.05],
        [0.17, 0.63, 0.17],
        [0.84, 0.15, 0.16],
        [0.58, 0.40, 0.74],
        [0.55, 0.34, 0.29],
        [0.89, 0.47, 0.76],
        [0.50, 0.50, 0.50],
    ];
    let c = PALETTE[i % PALETTE.len()];
    [c[0], c[1], c[2], alpha]
}

fn entity(ns: u64, id: &str) -> serde_json::Map<String, Value> {
    let mut e = serde_json::Map::new();
    e.insert("timestamp".into(), stamp(ns));
    e.insert("frame_id".into(), json!(WORLD_FRAME));
    e.insert("id".into(), json!(id));
    e.insert("lifetime".into(), json!({ "sec": 0, "nsec": 0 }));
    e.insert("frame_locked".into(), json!(false));
    for k in [
        "metadata",
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ] {
        e.insert(k.into(), json!([]));
    }
    e
}

fn push(e: &mut serde_json::Map<String, Value>, key: &str, v: Value) {
    if let Some(Value::Array(a)) = e.get_mut(key) {
        a.push(v);
    }
}

/// A flat disc (a cylinder 1 cm high) of radius `r` at (x, y).
fn disc(x: f64, y: f64, r: f64, color: [f64; 4]) -> Value {
    json!({
        "pose": pose(x, y, 0.0),
        "size": { "x": 2.0 * r, "y": 2.0 * r, "z": 0.01 },
        "bottom_scale": 1.0, "top_scale": 1.0,
        "color": rgba(color),
    })
}

/// A closed line of `points` (z = 0).
fn line_loop(points: &[[f64; 2]], thickness: f64, color: [f64; 4]) -> Value {
    let pts: Vec<Value> = points.iter().map(|p| position(p[0], p[1])).collect();
    json!({
        "type": 1, "pose": pose(0.0, 0.0, 0.0), "thickness": thickness,
        "scale_invariant": false, "points": pts, "color": rgba(color),
        "colors": [], "indices": [],
    })
}

fn circle(x: f64, y: f64, r: f64) -> Vec<[f64; 2]> {
    const N: usize = 48;
    (0..N)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / N as f64;
            [x + r * a.cos(), y + r * a.sin()]
        })
        .collect()
}

fn arrow(x: f64, y: f64, theta: f64, length: f64, color: [f64; 4]) -> Value {
    json!({
        "pose": pose(x, y, theta),
        "shaft_length": 0.7 * length, "shaft_diameter": 0.1 * length,
        "head_length": 0.3 * length, "head_diameter": 0.25 * length,
        "color": rgba(color),
    })
}

fn text(x: f64, y: f64, s: &str) -> Value {
    json!({
        "pose": pose(x, y, 0.0), "billboard": true, "font_size": 14.0,
        "scale_invariant": true, "color": rgba([1.0, 1.0, 1.0, 1.0]), "text": s,
    })
}

fn scene(entities: Vec<serde_json::Map<String, Value>>) -> Value {
    json!({ "deletions": [], "entities": entities })
}

/// `/world`: the workspace rectangle and the obstacles with their `d_safe` rings.
pub(crate) fn world(s: &Scenario, ns: u64) -> Value {
    let [[x0, y0], [x1, y1]] = s.workspace;
    let mut ws = entity(ns, "workspace");
    push(
        &mut ws,
        "lines",
        line_loop(
            &[[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
            0.01,
            [0.8, 0.8, 0.8, 1.0],
        ),
    );
    let mut entities = vec![ws];
    for (i, o) in s.obstacles.iter().enumerate() {
        let [cx, cy] = o.center;
        let mut e = entity(ns, &format!("obstacle_{i}"));
        push(
            &mut e,
            "cylinders",
            disc(cx, cy, o.radius, [0.4, 0.4, 0.4, 1.0]),
        );
        push(
            &mut e,
            "lines",
            line_loop(
                &circle(cx, cy, o.radius + s.d_safe),
                0.004,
                [0.9, 0.3, 0.3, 0.8],
            ),
        );
        entities.push(e);
    }
    scene(entities)
}

/// `/goals`: each robot's goal disc, heading arrow and id.
pub(crate) fn goals(s: &Scenario, ns: u64) -> Value {
    let entities = s
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let [gx, gy, gth] = r.goal;
            let mut e = entity(ns, &format!("goal_{}", r.id));
            push(
                &mut e,
                "cylinders",
                disc(gx, gy, s.goal_tolerance, robot_color(i, 0.4)),
            );
            push(
                &mut e,
                "arrows",
                arrow(gx, gy, gth, 0.5 * s.g_min, robot_color(i, 0.6)),
            );
            push(&mut e, "texts", text(gx, gy, &r.id.to_string()));
            e
        })
        .collect();
    scene(entities)
}

/// The position tube radius r_p of the scenario's controller (0 for DMPC), None when no
/// tube exists for it (the controller would not have run).
pub(crate) fn tube_radius(s: &Scenario) -> Option<f64> {
    match s.controller {
        ControllerKind::DiDtmpc => s
            .controller_config()
            .build()
            .ok()
            .and_then(|c| Tube::for_config(&c).ok())
            .map(|t| t.r_p),
        ControllerKind::Dmpc => Some(0.0),
    }
}

/// `/robot_<id>/pose`: a `foxglove.PoseInFrame` of the pose `x`.
pub(crate) fn pose_in_frame(ns: u64, x: [f64; 3]) -> Value {
    json!({ "timestamp": stamp(ns), "frame_id": WORLD_FRAME, "pose": pose(x[0], x[1], x[2]) })
}

/// `/tf`: the `foxglove.FrameTransform` `world` → `robot_<id>` of the pose `x`.
pub(crate) fn frame_transform(ns: u64, id: u32, x: [f64; 3]) -> Value {
    json!({
        "timestamp": stamp(ns), "parent_frame_id": WORLD_FRAME,
        "child_frame_id": format!("robot_{id}"),
        "translation": position(x[0], x[1]), "rotation": yaw(x[2]),
    })
}

/// `/robot_<id>/footprint`: robot `id` (index `i` in the scenario, for its colour) at `x`,
/// its footprint disc of radius `half`, its heading and, when `tube` is a radius r_p, the
/// tube ring of radius `half + r_p`.
pub(crate) fn footprint(
    ns: u64,
    i: usize,
    id: u32,
    x: [f64; 3],
    half: f64,
    tube: Option<f64>,
) -> Value {
    let [px, py, th] = x;
    let mut e = entity(ns, &format!("robot_{id}"));
    push(&mut e, "cylinders", disc(px, py, half, robot_color(i, 0.7)));
    push(
        &mut e,
        "arrows",
        arrow(px, py, th, half, robot_color(i, 1.0)),
    );
    if let Some(r_p) = tube {
        push(
            &mut e,
            "lines",
            line_loop(&circle(px, py, half + r_p), 0.004, robot_color(i, 0.9)),
        );
    }
    scene(vec![e])
}

/// A `foxglove.PosesInFrame` of a plan's states (a warm start or a Stage-2 plan).
pub(crate) fn poses_in_frame(ns: u64, states: &[[f64; 3]]) -> Value {
    let poses: Vec<Value> = states.iter().map(|x| pose(x[0], x[1], x[2])).collect();
    json!({ "timestamp": stamp(ns), "frame_id": WORLD_FRAME, "poses": poses })
}

/// Why a tick fell back, as the file spells it (None when it solved).
pub(crate) fn fallback_reason(status: TickStatus) -> Option<String> {
    match status {
        TickStatus::Solved => None,
        TickStatus::Fallback(reason) => Some(format!("{reason:?}")),
    }
}

/// `/robot_<id>/tick`: the `tubefleet.Tick` of record `r`.
pub(crate) fn tick(ns: u64, r: &TickRecord) -> Value {
    let reason = fallback_reason(r.status);
    json!({
        "timestamp": stamp(ns), "robot": r.robot,
        "stage1_ms": r.stage1_ms, "stage2_ms": r.stage2_ms,
        "v": r.u[0], "omega": r.u[1], "coupled": r.coupled,
        "fallback": reason.is_some(),
        "fallback_reason": reason.unwrap_or_default(),
    })
}

/// `/fallbacks`: the `foxglove.Log` (level `WARNING`) of robot `robot` falling back at
/// simulated time `t` for `reason`.
pub(crate) fn fallback_log(ns: u64, robot: u32, t: f64, reason: &str) -> Value {
    json!({
        "timestamp": stamp(ns), "level": 3,
        "message": format!("robot {robot} fell back at t = {t} s: {reason}"),
        "name": format!("robot_{robot}"), "file": "", "line": 0,
    })
}

/// `/distances`: the `tubefleet.Distances` of the pairs `(a, b, distance)`.
pub(crate) fn distances(ns: u64, ds: &[(u32, u32, f64)]) -> Value {
    let min = ds.iter().map(|d| d.2).fold(f64::INFINITY, f64::min);
    json!({
        "timestamp": stamp(ns), "min": min,
        "pairs": ds.iter().map(|&(a, b, d)| json!({ "a": a, "b": b, "distance": d }))
            .collect::<Vec<_>>(),
    })
}

/// The fleet's channels, topic and schema name, in the order [`Topics`] holds them.
pub(crate) const FLEET_CHANNELS: [(&str, &str); 5] = [
    ("/world", "foxglove.SceneUpdate"),
    ("/goals", "foxglove.SceneUpdate"),
    ("/tf", "foxglove.FrameTransform"),
    ("/distances", "tubefleet.Distances"),
    ("/fallbacks", "foxglove.Log"),
];

/// Each robot's channels, topic `/robot_<id>/<name>` and schema name, in the order
/// [`Topics::robot`] holds them.
pub(crate) const ROBOT_CHANNELS: [(&str, &str); 5] = [
    ("pose", "foxglove.PoseInFrame"),
    ("footprint", "foxglove.SceneUpdate"),
    ("warm_start", "foxglove.PosesInFrame"),
    ("tick", "tubefleet.Tick"),
    ("plan", "foxglove.PosesInFrame"),
];

/// The topics of a fleet, in the order their channels are added.
struct Topics {
    world: u16,
    goals: u16,
    tf: u16,
    distances: u16,
    fallbacks: u16,
    /// Per robot (scenario order): pose, footprint, warm_start, tick, plan.
    robot: Vec<[u16; 5]>,
}

/// One message, before it is written in log-time order.
struct Msg {
    ns: u64,
    channel: u16,
    body: Value,
}

fn add_topics<W: Write + Seek>(w: &mut Writer<W>, s: &Scenario) -> Result<Topics, McapOutError> {
    let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
    let mut chan = |w: &mut Writer<W>, topic: &str, name: &'static str| {
        let id = match schemas.get(name) {
            Some(&id) => id,
            None => {
                let data = serde_json::to_vec(&schema(name))?;
                let id = w.add_schema(name, "jsonschema", &data)?;
                schemas.insert(name, id);
                id
            }
        };
        Ok::<u16, McapOutError>(w.add_channel(id, topic, "json", &BTreeMap::new())?)
    };
    let mut fleet = [0u16; 5];
    for (id, (topic, name)) in fleet.iter_mut().zip(FLEET_CHANNELS) {
        *id = chan(w, topic, name)?;
    }
    let [world, goals, tf, distances, fallbacks] = fleet;
    let mut robot = Vec::with_capacity(s.robots.len());
    for r in &s.robots {
        let mut ids = [0u16; 5];
        for (id, (what, name)) in ids.iter_mut().zip(ROBOT_CHANNELS) {
            *id = chan(w, &format!("/robot_{}/{what}", r.id), name)?;
        }
        robot.push(ids);
    }
    Ok(Topics {
        world,
        goals,
        tf,
        distances,
        fallbacks,
        robot,
    })
}

/// Everything the file holds, unordered.
fn messages(res: &SimResult, topics: &Topics) -> Vec<Msg> {
    let s = &res.scenario;
    let dt = s.dt;
    let index = |id: u32| s.robots.iter().position(|r| r.id == id);
    let half = 0.5 * s.g_min;
    let tube = tube_radius(s).filter(|r| *r > 0.0);
    let mut out = Vec::new();

    // The samples of trace.csv: every record, then the final states.
    let t_end = tick_time(s.ticks() as u64, dt);
    let samples = res
        .records
        .iter()
        .map(|r| (tick_time(r.k, dt), r.robot, r.x))
        .chain(res.final_states.iter().map(|(id, x)| (t_end, *id, *x)));
    let t0 = samples
        .clone()
        .map(|(t, _, _)| t)
        .fold(f64::INFINITY, f64::min);
    let t0 = if t0.is_finite() { t0 } else { 0.0 };
    out.push(Msg {
        ns: log_time_ns(t0),
        channel: topics.world,
        body: world(s, log_time_ns(t0)),
    });
    out.push(Msg {
        ns: log_time_ns(t0),
        channel: topics.goals,
        body: goals(s, log_time_ns(t0)),
    });

    for (t, id, x) in samples {
        let Some(i) = index(id) else { continue };
        let ns = log_time_ns(t);
        out.push(Msg {
            ns,
            channel: topics.robot[i][0],
            body: pose_in_frame(ns, x),
        });
        out.push(Msg {
            ns,
            channel: topics.tf,
            body: frame_transform(ns, id, x),
        });
        out.push(Msg {
            ns,
            channel: topics.robot[i][1],
            body: footprint(ns, i, id, x, half, tube),
        });
    }

    for r in &res.records {
        let Some(i) = index(r.robot) else { continue };
        let ns = log_time_ns(tick_time(r.k, dt));
        out.push(Msg {
            ns,
            channel: topics.robot[i][3],
            body: tick(ns, r),
        });
        if let Some(reason) = fallback_reason(r.status) {
            out.push(Msg {
                ns,
                channel: topics.fallbacks,
                body: fallback_log(ns, r.robot, tick_time(r.k, dt), &reason),
            });
        }
    }

    // Plans: the Stage-1 warm starts kept (channel 2) and every Stage-2 plan (channel 4).
    let warm = res
        .warm_starts
        .iter()
        .map(|w| (w.robot, w.plan.k, &w.plan.states, 2));
    let stage2 = res.plans.iter().map(|p| (p.robot, p.k, &p.states, 4));
    for (robot, k, states, chan) in warm.chain(stage2) {
        let Some(i) = index(robot) else { continue };
        let ns = log_time_ns(tick_time(k, dt));
        out.push(Msg {
            ns,
            channel: topics.robot[i][chan],
            body: poses_in_frame(ns, states),
        });
    }

    // Pair distances on the continuous-time grid (pair_distances' rule).
    let pairs = pair_distances(res);
    if let Some(first) = pairs.first() {
        for (j, &(t, _)) in first.samples.iter().enumerate() {
            let ds: Vec<(u32, u32, f64)> = pairs
                .iter()
                .filter_map(|p| {
                    p.samples
                        .get(j)
                        .map(|&(_, d)| (p.robots[0], p.robots[1], d))
                })
                .collect();
            let ns = log_time_ns(t);
            out.push(Msg {
                ns,
                channel: topics.distances,
                body: distances(ns, &ds),
            });
        }
    }
    out
}

/// Writes `res` as an MCAP file to `w` (channels as in the module docs) and returns `w`.
///
/// # Errors
/// [`McapOutError`] when writing to `w` fails.
pub fn write_mcap<W: Write + Seek>(res: &SimResult, w: W) -> Result<W, McapOutError> {
    let opts = WriteOptions::new()
        .compression(None)
        .profile("")
        .library(concat!("tubefleet ", env!("CARGO_PKG_VERSION")));
    let mut writer = Writer::with_options(w, opts)?;
    let topics = add_topics(&mut writer, &res.scenario)?;
    let mut msgs = messages(res, &topics);
    // Log-time order; a stable sort keeps the per-tick order of robots.
    msgs.sort_by_key(|m| m.ns);
    let mut sequence: BTreeMap<u16, u32> = BTreeMap::new();
    for m in msgs {
        let seq = sequence.entry(m.channel).or_insert(0);
        *seq += 1;
        let data = serde_json::to_vec(&m.body)?;
        writer.write_to_known_channel(
            &MessageHeader {
                channel_id: m.channel,
                sequence: *seq,
                log_time: m.ns,
                publish_time: m.ns,
            },
            &data,
        )?;
    }
    writer.finish()?;
    Ok(writer.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_time_is_the_epoch_plus_t_in_nanoseconds() {
        assert_eq!(log_time_ns(0.0), 946_684_800_000_000_000);
        assert_eq!(log_time_ns(1.2), 946_684_801_200_000_000);
        assert_eq!(log_time_ns(f64::NAN), log_time_ns(0.0));
    }

    #[test]
    fn a_heading_is_a_rotation_about_z() {
        let q = yaw(std::f64::consts::FRAC_PI_2);
        let (z, w) = (
            q["z"].as_f64().unwrap_or(0.0),
            q["w"].as_f64().unwrap_or(0.0),
        );
        assert!((2.0 * z.atan2(w) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    }
}
