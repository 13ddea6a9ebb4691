//! The truth stream of a `fleet run`: every true pose the loopback simulators publish on
//! `truth` (50 Hz by default, `[loopback] truth_rate`), kept between the ticks, and from
//! it each robot's true motion on the continuous-time grid of `fleet sim`
//! (t = j·dt/[`ARC_POINTS`], 20 ms at the paper's 0.2 s): the pose at a grid time is
//! interpolated between the two samples around it (position linearly, heading along the
//! shorter way), by the senders' stamps. The tick records take their poses from the same
//! grid, so the continuous minima are over a superset of the tick samples.
//!
//! A grid time without a sample on both sides within [`MAX_GAP_US`] has no pose (a
//! simulator that stopped publishing); a tick record there keeps the recorder's newest
//! pose, which then enters the grid too.

use std::collections::{BTreeMap, HashMap};

use tubefleet_mpc::model::{nearest_angle, wrap_angle, State};
use tubefleet_proto::Pose2;

use crate::metrics::ARC_POINTS;
use crate::sim::TruthStream;

/// Largest gap between two truth samples [µs] that a grid pose is interpolated across:
/// five periods of the default 50 Hz.
pub const MAX_GAP_US: u64 = 100_000;

/// Every truth sample received, per robot, in arrival order: (sender stamp [µs], pose).
#[derive(Debug, Default)]
pub struct TruthLog {
    samples: HashMap<u32, Vec<(u64, Pose2)>>,
}

impl TruthLog {
    /// Keeps one sample.
    pub fn push(&mut self, robot: u32, stamp_us: u64, pose: Pose2) {
        self.samples
            .entry(robot)
            .or_default()
            .push((stamp_us, pose));
    }

    /// The samples of `robot` sorted by stamp (arrival order is nearly that already).
    fn sorted(&self, robot: u32) -> Vec<(u64, Pose2)> {
        let mut v = self.samples.get(&robot).cloned().unwrap_or_default();
        v.sort_by_key(|s| s.0);
        v
    }

    /// The truth stream of ticks 0..=`ticks` of period `dt_us` from `t0_us` (tick 0), for
    /// `robots`: each robot's poses on the grid (`None` where it has none), and how many
    /// samples per second of that span it published.
    pub fn stream(&self, robots: &[u32], t0_us: u64, dt_us: u64, ticks: u64) -> TruthStream {
        let len = ticks as usize * ARC_POINTS + 1;
        let span_us = ticks * dt_us;
        let mut arcs = BTreeMap::new();
        let mut rate_hz = Vec::new();
        for &id in robots {
            let v = self.sorted(id);
            let mut pts = vec![None; len];
            let mut i = 0;
            for (j, p) in pts.iter_mut().enumerate() {
                let t = t0_us + (j as u64 * dt_us) / ARC_POINTS as u64;
                while i + 1 < v.len() && v[i + 1].0 <= t {
                    i += 1;
                }
                *p = interpolate(&v, i, t);
            }
            let within = v
                .iter()
                .filter(|s| (t0_us..=t0_us + span_us).contains(&s.0))
                .count();
            rate_hz.push((id, within as f64 / (span_us.max(1) as f64 / 1e6)));
            arcs.insert(id, pts);
        }
        TruthStream { arcs, rate_hz }
    }
}

/// The pose at `t` between `v[i]` (the last sample at or before `t`) and `v[i + 1]`.
fn interpolate(v: &[(u64, Pose2)], i: usize, t: u64) -> Option<State> {
    let (ta, a) = *v.get(i)?;
    if ta > t {
        return None;
    }
    let pose = |p: Pose2| [p.x, p.y, p.theta];
    if ta == t {
        return Some(pose(a));
    }
    let (tb, b) = *v.get(i + 1)?;
    if tb - ta > MAX_GAP_US {
        return None;
    }
    let f = (t - ta) as f64 / (tb - ta) as f64;
    let thb = nearest_angle(b.theta, a.theta);
    Some([
        a.x + f * (b.x - a.x),
        a.y + f * (b.y - a.y),
        wrap_angle(a.theta + f * (thb - a.theta)),
    ])
}

/// A received pose as a state.
pub fn pose(p: Pose2) -> State {
    [p.x, p.y, p.theta]
}

/// Each robot's pose (`robots` order) at each recorded tick k = 0..`held.len()`, from
/// `stream` ([`tick_pose`]), with `held[k]` the newest poses the recorder held at tick k;
/// a robot with neither is left out of that tick.
pub fn tick_poses(
    stream: &mut TruthStream,
    robots: &[u32],
    held: &[HashMap<u32, Pose2>],
) -> Vec<Vec<(u32, State)>> {
    held.iter()
        .enumerate()
        .map(|(k, snap)| {
            robots
                .iter()
                .filter_map(|&id| {
                    let h = snap.get(&id).copied().map(pose);
                    tick_pose(stream, id, k, h).map(|x| (id, x))
                })
                .collect()
        })
        .collect()
}

/// Robot `robot`'s pose at tick `k` of `stream`: the stream's grid pose at the tick time,
/// else `held` (the newest pose the recorder held at the tick), which then becomes the
/// grid's pose there, so that the grid holds every tick sample.
pub fn tick_pose(
    stream: &mut TruthStream,
    robot: u32,
    k: usize,
    held: Option<State>,
) -> Option<State> {
    let slot = stream
        .arcs
        .get_mut(&robot)
        .and_then(|pts| pts.get_mut(k * ARC_POINTS))?;
    if slot.is_none() {
        *slot = held;
    }
    *slot
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, theta: f64) -> Pose2 {
        Pose2 { x, y, theta }
    }

    /// 50 Hz samples at odd milliseconds around a 20 ms grid: each grid pose lies between
    /// its two neighbours, the heading the short way across ±π; no pose before the first
    /// sample, after the last or across a gap; the rate counts samples per second.
    #[test]
    fn the_grid_interpolates_between_the_samples_around_it() {
        let mut log = TruthLog::default();
        for i in 0..=11u64 {
            if i == 7 {
                continue; // a gap of 40 ms: still interpolated
            }
            let t = 1_000 + i * 20_000 + 5_000;
            let th = if i % 2 == 0 { 3.1 } else { -3.1 };
            log.push(1, t, pose(i as f64 * 0.01, 0.0, th));
        }
        // Ticks of 200 ms from t0 = 1 ms: grid every 20 ms, samples 5 ms after each.
        let s = log.stream(&[1], 1_000, 200_000, 1);
        let pts = &s.arcs[&1];
        assert_eq!(pts.len(), ARC_POINTS + 1);
        assert!(pts[0].is_none(), "before the first sample");
        for (j, p) in pts.iter().enumerate().skip(1) {
            let p = p.unwrap_or_else(|| panic!("no pose at {j}"));
            // 15 ms after sample j − 1 and 5 ms before sample j (the gap: 25 ms after 6).
            assert!(
                (p[0] - (j as f64 - 0.25) * 0.01).abs() < 1e-12,
                "{j}: {p:?}"
            );
            assert!(p[2].abs() > 3.1 - 1e-9, "{j}: heading {} went round", p[2]);
        }
        // Nine samples within the 200 ms (the tenth is missing, the eleventh after it).
        assert!((s.rate_hz[0].1 - 45.0).abs() < 1e-9, "{:?}", s.rate_hz);

        let mut gap = TruthLog::default();
        gap.push(2, 0, pose(0.0, 0.0, 0.0));
        gap.push(2, MAX_GAP_US + 1, pose(1.0, 0.0, 0.0));
        let s = gap.stream(&[2], 0, 200_000, 1);
        assert_eq!(s.arcs[&2][0], Some([0.0, 0.0, 0.0]));
        assert!(s.arcs[&2][1..].iter().all(Option::is_none));
    }

    /// A tick without a grid pose takes the recorder's newest and keeps it in the grid.
    #[test]
    fn a_tick_without_a_grid_pose_puts_the_held_one_into_the_grid() {
        let mut s = TruthLog::default().stream(&[3], 0, 200_000, 2);
        assert_eq!(
            tick_pose(&mut s, 3, 1, Some([1.0, 2.0, 0.5])),
            Some([1.0, 2.0, 0.5])
        );
        assert_eq!(s.arcs[&3][ARC_POINTS], Some([1.0, 2.0, 0.5]));
        assert_eq!(tick_pose(&mut s, 3, 0, None), None);
        assert_eq!(tick_pose(&mut s, 4, 0, Some([0.0; 3])), None);
    }
}
