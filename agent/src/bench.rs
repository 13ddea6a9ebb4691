//! Solve-time benchmark behind `fleet bench`: per-robot per-tick solve time of Stage 1,
//! Stage 2 and both together, median / p99 / max, and the run's real-time factor.
//!
//! The benchmark runs the ordinary lock-step simulator ([`sim::run`]) — the same
//! `stage1`/`stage2` calls, timed the same way — on the scenario, optionally with its
//! fleet replaced by an antipodal swap of `robots` robots on a circle and its duration
//! set to `ticks` ticks. One sample is one robot in one tick, so a run of `T` ticks with
//! `N` robots gives `N·T` samples per stage. The robots of a tick are solved on the
//! given number of threads (see [`sim`]); each sample is still one robot's own solve
//! time, measured in the thread that solved it, so with more threads than free cores
//! the samples grow while the wall clock shrinks. The real-time factor is simulated
//! time over the wall-clock time of the whole simulation (solves, plant, exchange).
//!
//! Quantiles use the nearest-rank definition: the q-quantile of n sorted samples is the
//! sample at index ⌈q·n⌉ − 1, so p99 of fewer than 100 samples is the maximum.
//!
//! The scenario's `solve_budget` is not enforced here (the run stays the reproducible
//! lock step): the report counts the robot-ticks whose two stages took longer than it
//! ([`crate::realtime::over_budget_ticks`]), beside the quantiles.
//!
//! This module measures; it never judges speed. Tests check the shape of the report.

use std::num::NonZeroUsize;
use std::time::Instant;

use serde::Serialize;

use crate::metrics::SolveTimes;
use crate::scenario::{RobotSpec, Scenario, ScenarioError};
use crate::sim::{self, SimOptions};
use tubefleet_mpc::{ConfigError, Controller, ControllerKind, TickStatus, Tube};

/// What to benchmark.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BenchOptions {
    /// Number of ticks; `None`: the scenario's duration.
    pub ticks: Option<usize>,
    /// Replace the fleet by an antipodal swap of this many robots on a circle
    /// (see [`antipodal_fleet`]); `None`: the scenario's own fleet.
    pub robots: Option<usize>,
}

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The options produce an unusable scenario (the key names the option or key).
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A controller could not be built.
    #[error(transparent)]
    Controller(#[from] ConfigError),
}

/// Result of a benchmark run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    /// Scenario name.
    pub scenario: String,
    /// Controller (`di-dtmpc` or `dmpc`).
    #[serde(with = "crate::scenario::ControllerKindDef")]
    pub controller: crate::scenario::ControllerKind,
    /// QP solver (`clarabel` or `ipm`).
    #[serde(with = "crate::scenario::BackendDef")]
    pub solver: crate::scenario::Backend,
    /// Robots simulated.
    pub robots: usize,
    /// Horizon N.
    pub horizon: usize,
    /// Ticks simulated.
    pub ticks: usize,
    /// Samples per stage (robots × ticks).
    pub samples: usize,
    /// Threads that solved the robots of a tick.
    pub threads: usize,
    /// Simulated time, ticks × dt \[s\].
    pub simulated_s: f64,
    /// Wall-clock time of the simulation \[s\].
    pub wall_s: f64,
    /// Simulated time over wall-clock time.
    pub realtime_factor: f64,
    /// Robot-ticks that fell back.
    pub fallback_ticks: usize,
    /// Solve-time quantiles \[ms\].
    pub solve_ms: SolveTimes,
    /// The scenario's solve budget of a tick \[ms\] (`solve_budget`, default dt/2).
    pub solve_budget_ms: f64,
    /// Robot-ticks whose Stage 1 + Stage 2 took longer than the budget (counted, not
    /// enforced: the benchmark is lock step).
    pub over_budget_ticks: usize,
    /// The tube the controller designed (DI-DTMPC; `None` for DMPC): what a peer
    /// formulation of the same problem needs (`bench/casadi_peer.py` reads it).
    pub tube: Option<TubeFigures>,
}

/// The tube of Stage 2 and its ancillary controller (`tubefleet_mpc::Tube`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TubeFigures {
    /// Position radius r_p of (18a) \[m\].
    pub r_p: f64,
    /// Heading half-width h_θ of (18a) \[rad\].
    pub h_theta: f64,
    /// ΔU = (Δv, Δω): how much the inputs are tightened (Û = U ⊖ ΔU; v_min is kept).
    pub du: [f64; 2],
    /// Along-track gain k_x \[1/s\].
    pub k_x: f64,
    /// Lateral gain k_y (δω = −k_y v_d e_y).
    pub k_y: f64,
    /// Heading gain k_θ \[1/s\].
    pub k_theta: f64,
    /// Design speed v_d \[m/s\].
    pub v_design: f64,
}

impl From<&Tube> for TubeFigures {
    fn from(t: &Tube) -> Self {
        Self {
            r_p: t.r_p,
            h_theta: t.h_theta,
            du: t.du,
            k_x: t.k_x,
            k_y: t.k_y,
            k_theta: t.k_theta,
            v_design: t.v_design,
        }
    }
}

/// The scenario `s` with its fleet replaced by `n` robots on a circle around the
/// workspace centre, each heading for the antipodal point (facing the centre at the
/// start and away from it at the goal, i.e. the same heading throughout).
///
/// The circle's radius is 40 % of the smaller workspace side, or larger if the robots
/// would otherwise start closer than 1.2·g_min to each other; the workspace grows when
/// the circle (plus a 0.5 m border) does not fit. Obstacles closer than
/// `radius + d_safe + g_min` to a start or goal are dropped so that the scenario stays
/// valid; the others are kept.
///
/// # Errors
/// [`ScenarioError::Invalid`] naming `robots` when `n` is 0, or whatever key
/// [`Scenario::validate`] rejects in the result.
pub fn antipodal_fleet(s: &Scenario, n: usize) -> Result<Scenario, ScenarioError> {
    if n == 0 {
        return Err(ScenarioError::Invalid {
            key: "robots".into(),
            message: "must be ≥ 1".into(),
        });
    }
    let mut out = s.clone();
    let [[x0, y0], [x1, y1]] = s.workspace;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let side = (x1 - x0).min(y1 - y0);
    let spacing = 1.2 * s.g_min;
    // Chord between neighbours on the circle: 2 R sin(π/n) ≥ spacing.
    let r_min = if n > 1 {
        spacing / (2.0 * (std::f64::consts::PI / n as f64).sin())
    } else {
        0.0
    };
    let radius = (0.4 * side).max(r_min);
    let half = radius + 0.5;
    out.workspace = [
        [x0.min(cx - half), y0.min(cy - half)],
        [x1.max(cx + half), y1.max(cy + half)],
    ];
    out.robots = (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            let (c, sn) = (a.cos(), a.sin());
            let heading = tubefleet_mpc::model::wrap_angle(a + std::f64::consts::PI);
            RobotSpec {
                id: i as u32 + 1,
                start: [cx + radius * c, cy + radius * sn, heading],
                goal: [cx - radius * c, cy - radius * sn, heading],
            }
        })
        .collect();
    let keep = |o: &crate::scenario::Obstacle| {
        out.robots.iter().all(|r| {
            [r.start, r.goal].iter().all(|p| {
                (p[0] - o.center[0]).hypot(p[1] - o.center[1]) >= o.radius + s.d_safe + s.g_min
            })
        })
    };
    out.obstacles = s.obstacles.iter().copied().filter(keep).collect();
    out.name = format!("{}-antipodal-{n}", s.name);
    out.validate()?;
    Ok(out)
}

/// The scenario a benchmark runs: `s` with the options applied.
///
/// # Errors
/// [`ScenarioError::Invalid`] naming `ticks` or `robots` when an option is 0, or the key
/// the modified scenario fails on.
pub fn bench_scenario(s: &Scenario, opts: BenchOptions) -> Result<Scenario, ScenarioError> {
    let mut out = match opts.robots {
        Some(n) => antipodal_fleet(s, n)?,
        None => s.clone(),
    };
    if let Some(t) = opts.ticks {
        if t == 0 {
            return Err(ScenarioError::Invalid {
                key: "ticks".into(),
                message: "must be ≥ 1".into(),
            });
        }
        out.duration = t as f64 * out.dt;
    }
    Ok(out)
}

/// Runs the benchmark, the robots of a tick on `threads` threads (`None`: all cores).
///
/// # Errors
/// [`BenchError`] when the options give an invalid scenario or a controller cannot be
/// built.
pub fn run(
    s: &Scenario,
    opts: BenchOptions,
    threads: Option<NonZeroUsize>,
) -> Result<BenchReport, BenchError> {
    let sc = bench_scenario(s, opts)?;
    let tube = match sc.controller {
        ControllerKind::DiDtmpc => {
            let cfg = sc.controller_config().build()?;
            let r = &sc.robots[0];
            Some(TubeFigures::from(
                Controller::new(&cfg, r.id, r.goal)?.tube(),
            ))
        }
        ControllerKind::Dmpc => None,
    };
    let started = Instant::now();
    let res = sim::run(
        &sc,
        SimOptions {
            warm_start_every: 0,
            threads,
            ..SimOptions::default()
        },
    )?;
    let wall_s = started.elapsed().as_secs_f64();
    let simulated = sc.ticks() as f64 * sc.dt;
    Ok(BenchReport {
        scenario: sc.name.clone(),
        controller: sc.controller,
        solver: sc.solver,
        robots: sc.robots.len(),
        horizon: sc.horizon,
        ticks: sc.ticks(),
        samples: res.records.len(),
        threads: sim::thread_count(threads),
        simulated_s: simulated,
        wall_s,
        realtime_factor: simulated / wall_s.max(1e-9),
        fallback_ticks: res
            .records
            .iter()
            .filter(|r| matches!(r.status, TickStatus::Fallback(_)))
            .count(),
        solve_ms: SolveTimes::of(&res.records),
        solve_budget_ms: sc.solve_budget() * 1e3,
        over_budget_ticks: crate::realtime::over_budget_ticks(&sc, &res.records),
        tube,
    })
}

impl std::fmt::Display for BenchReport {
    /// The table `fleet bench` prints.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} ({}, {} QP solver): {} robots, horizon N = {}, {} ticks, {} samples per stage, {} thread{}",
            self.scenario,
            crate::report::controller_name(self.controller),
            self.solver.name(),
            self.robots,
            self.horizon,
            self.ticks,
            self.samples,
            self.threads,
            if self.threads == 1 { "" } else { "s" }
        )?;
        writeln!(f, "per-robot per-tick solve time [ms]")?;
        writeln!(
            f,
            "{:<18} {:>10} {:>10} {:>10}",
            "stage", "median", "p99", "max"
        )?;
        for (name, q) in [
            ("stage 1", self.solve_ms.stage1),
            ("stage 2", self.solve_ms.stage2),
            ("stage 1 + stage 2", self.solve_ms.total),
        ] {
            match q {
                Some(q) => writeln!(
                    f,
                    "{name:<18} {:>10.3} {:>10.3} {:>10.3}",
                    q.median, q.p99, q.max
                )?,
                None => writeln!(f, "{name:<18} {:>10} {:>10} {:>10}", "-", "-", "-")?,
            }
        }
        writeln!(
            f,
            "over the solve budget of {} ms: {} of {} robot-ticks (counted, not enforced)",
            self.solve_budget_ms, self.over_budget_ticks, self.samples
        )?;
        writeln!(f, "fallback ticks: {}", self.fallback_ticks)?;
        write!(
            f,
            "wall clock {:.2} s for {:.1} s simulated: {:.2}x real time",
            self.wall_s, self.simulated_s, self.realtime_factor
        )
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic
mod tests {
    use super::*;

    fn paper() -> Scenario {
        let p = format!(
            "{}/../deploy/scenarios/paper-sim.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        Scenario::from_file(&p).unwrap_or_else(|e| panic!("{p}: {e}"))
    }

    #[test]
    fn quantiles_use_nearest_rank() {
        use crate::metrics::Quantiles;
        let q = Quantiles::of((1..=100).map(f64::from)).unwrap();
        assert_eq!((q.median, q.p99, q.max), (50.0, 99.0, 100.0));
        let q = Quantiles::of([3.0, 1.0, 2.0]).unwrap();
        assert_eq!((q.median, q.p99, q.max), (2.0, 3.0, 3.0));
        let q = Quantiles::of([7.0]).unwrap();
        assert_eq!((q.median, q.p99, q.max), (7.0, 7.0, 7.0));
        assert!(Quantiles::of([]).is_none());
        assert!(Quantiles::of([f64::NAN]).is_none());
    }

    #[test]
    fn antipodal_fleet_is_valid_and_swaps_sides() {
        let s = paper();
        for n in [1, 4, 8, 30] {
            let a = antipodal_fleet(&s, n).unwrap_or_else(|e| panic!("n = {n}: {e}"));
            assert_eq!(a.robots.len(), n);
            let [[x0, y0], [x1, y1]] = a.workspace;
            let c = [(x0 + x1) / 2.0, (y0 + y1) / 2.0];
            for r in &a.robots {
                // Goal is the start mirrored through the centre.
                assert!((r.start[0] + r.goal[0] - 2.0 * c[0]).abs() < 1e-12);
                assert!((r.start[1] + r.goal[1] - 2.0 * c[1]).abs() < 1e-12);
            }
        }
        assert!(matches!(
            antipodal_fleet(&s, 0),
            Err(ScenarioError::Invalid { key, .. }) if key == "robots"
        ));
    }

    #[test]
    fn bench_reports_every_robot_tick_of_both_stages() {
        let r = run(
            &paper(),
            BenchOptions {
                ticks: Some(3),
                robots: Some(5),
            },
            NonZeroUsize::new(2),
        )
        .unwrap();
        assert_eq!(r.threads, 2);
        assert!(r.wall_s > 0.0 && r.realtime_factor > 0.0);
        let tube = r.tube.unwrap();
        assert!(tube.r_p > 0.0 && tube.h_theta > 0.0 && tube.k_y > 0.0);
        assert_eq!((r.robots, r.ticks, r.samples, r.horizon), (5, 3, 15, 30));
        assert_eq!(r.solve_budget_ms, 100.0);
        assert!(r.over_budget_ticks <= r.samples);
        for q in [r.solve_ms.stage1, r.solve_ms.stage2, r.solve_ms.total] {
            let q = q.unwrap();
            assert!(0.0 <= q.median && q.median <= q.p99 && q.p99 <= q.max);
        }
        let text = r.to_string();
        for word in [
            "stage 1 ",
            "stage 2 ",
            "stage 1 + stage 2",
            "median",
            "p99",
            "max",
            "2 threads",
            "real time",
            "over the solve budget of 100 ms",
        ] {
            assert!(text.contains(word), "{word} missing in\n{text}");
        }
        assert!(matches!(
            run(&paper(), BenchOptions { ticks: Some(0), robots: None }, None),
            Err(BenchError::Scenario(ScenarioError::Invalid { key, .. })) if key == "ticks"
        ));
    }
}
