//! The table `fleet sim` prints at the end, after the paper's Table I: per-robot travel
//! time of this run, beside the paper's figure for the same controller when the scenario
//! is one of the paper's (`paper-sim` runs DI-DTMPC, `paper-sim-dmpc` the single-stage
//! DMPC baseline; recognised by name, controller and the robot ids 1–4), then the fleet's
//! safety figures and one verdict line.
//!
//! The paper's figures are those of its Table I (Section IV-A): DI-DTMPC 6.40 / 7.60 /
//! 5.40 / 5.40 s, mean 6.20 s; single-stage DMPC 11.00 / 8.60 / 5.80 / 9.00 s, mean 8.60 s.
//! The comparison is indicative: the paper solved with IPOPT in MATLAB and leaves several
//! choices open (travel-time tolerance among them).

use std::fmt::Write as _;

use crate::metrics::Metrics;
use crate::scenario::{ControllerKind, Scenario};
use crate::summary::Summary;

/// Table I, DI-DTMPC column: robots 1–4 then the mean \[s\].
pub const PAPER_DI_DTMPC: [f64; 5] = [6.40, 7.60, 5.40, 5.40, 6.20];
/// Table I, single-stage DMPC column: robots 1–4 then the mean \[s\].
pub const PAPER_DMPC: [f64; 5] = [11.00, 8.60, 5.80, 9.00, 8.60];

/// The name a controller has in scenario files.
pub fn controller_name(k: ControllerKind) -> &'static str {
    match k {
        ControllerKind::DiDtmpc => "di-dtmpc",
        ControllerKind::Dmpc => "dmpc",
    }
}

/// The paper's Table I column for this scenario, with its heading, if it is a paper
/// scenario.
pub fn paper_column(s: &Scenario) -> Option<(&'static str, [f64; 5])> {
    let ids: Vec<u32> = s.robots.iter().map(|r| r.id).collect();
    if ids != [1, 2, 3, 4] {
        return None;
    }
    match (s.name.as_str(), s.controller) {
        ("paper-sim", ControllerKind::DiDtmpc) => Some(("paper DI-DTMPC", PAPER_DI_DTMPC)),
        ("paper-sim-dmpc", ControllerKind::Dmpc) => Some(("paper DMPC", PAPER_DMPC)),
        _ => None,
    }
}

fn secs(t: Option<f64>) -> String {
    t.map_or_else(|| "not reached".into(), |t| format!("{t:.2}"))
}

fn metres(d: Option<f64>) -> String {
    d.map_or_else(|| "-".into(), |d| format!("{d:.3} m"))
}

/// The verdict line: `VERDICT: OK ...` when every robot arrived and no safety check
/// failed, `VERDICT: FAIL ...` naming what went wrong otherwise.
pub fn verdict(summary: &Summary) -> String {
    let late: Vec<String> = summary
        .robots
        .iter()
        .filter(|r| !r.reached)
        .map(|r| r.id.to_string())
        .collect();
    let n = summary.robots.len();
    if late.is_empty() && summary.violations.is_empty() {
        let fb = summary.fleet.fallback_ticks;
        let fb = if fb == 0 {
            String::new()
        } else {
            format!(" ({fb} fallback ticks)")
        };
        return format!("VERDICT: OK: all {n} robots arrived, no safety violation{fb}");
    }
    let mut why = Vec::new();
    if !late.is_empty() {
        why.push(format!(
            "{} of {n} robots did not arrive (robot {})",
            late.len(),
            late.join(", ")
        ));
    }
    why.extend(summary.violations.iter().cloned());
    format!("VERDICT: FAIL: {}", why.join("; "))
}

/// The whole end-of-run report (several lines, ends with the verdict line).
pub fn table(summary: &Summary, _metrics: &Metrics) -> String {
    let s = &summary.config;
    let paper = paper_column(s);
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{} ({}, seed {}): {} robots, {} ticks of {} s, horizon N = {}",
        summary.scenario,
        controller_name(summary.controller),
        summary.seed,
        summary.robots.len(),
        summary.ticks,
        summary.dt,
        summary.horizon
    );
    let _ = writeln!(
        o,
        "travel time: first time after which a robot stays within {} m of its goal",
        summary.goal_tolerance
    );
    let head = match paper {
        Some((h, _)) => format!("{:<10} {:>16} {:>16}", "robot", "this run [s]", h),
        None => format!("{:<10} {:>16}", "robot", "this run [s]"),
    };
    let _ = writeln!(o, "{head}");
    let _ = writeln!(o, "{}", "-".repeat(head.len()));
    for (i, r) in summary.robots.iter().enumerate() {
        let _ = write!(
            o,
            "{:<10} {:>16}",
            format!("robot {}", r.id),
            secs(r.travel_time)
        );
        if let Some((_, col)) = paper {
            let _ = write!(o, " {:>16.2}", col[i]);
        }
        let _ = writeln!(o);
    }
    let _ = write!(
        o,
        "{:<10} {:>16}",
        "mean",
        secs(summary.fleet.mean_travel_time)
    );
    if let Some((_, col)) = paper {
        let _ = write!(o, " {:>16.2}", col[4]);
    }
    let _ = writeln!(o);
    let _ = writeln!(o);
    let f = &summary.fleet;
    let ok = |good: bool| if good { "ok" } else { "VIOLATED" };
    let pair = f.closest_pair.as_ref().map_or(String::new(), |c| {
        format!(
            ", robots {} and {} at t = {:.2} s",
            c.robots[0], c.robots[1], c.t
        )
    });
    let _ = writeln!(
        o,
        "min pairwise distance   {:>9}  (g_min {} m) {}{pair}; at the samples {}",
        metres(f.min_pairwise_distance),
        s.g_min,
        ok(f.min_pairwise_distance.is_none_or(|d| d >= s.g_min - 1e-9)),
        metres(f.min_pairwise_distance_samples).trim()
    );
    let _ = writeln!(
        o,
        "min obstacle clearance  {:>9}  (d_safe {} m) {}; at the samples {}",
        metres(f.min_obstacle_clearance),
        s.d_safe,
        ok(f.min_obstacle_clearance
            .is_none_or(|d| d >= s.d_safe - 1e-9)),
        metres(f.min_obstacle_clearance_samples).trim()
    );
    let _ = writeln!(
        o,
        "input bounds            {:>9}  {}",
        format!("{:.1e}", f.max_input_violation),
        ok(f.max_input_violation <= 1e-9)
    );
    let _ = writeln!(
        o,
        "workspace               {:>9}  {}",
        format!("{:.1e} m", f.max_workspace_violation),
        ok(f.max_workspace_violation <= 1e-9)
    );
    if let (Some(c), Some(d)) = (&s.connectivity, f.max_connectivity_distance) {
        let _ = writeln!(
            o,
            "max connected distance  {:>9}  (max_distance {} m) {}",
            format!("{d:.4} m"),
            c.max_distance,
            ok(d <= c.max_distance + 1e-9)
        );
    }
    let _ = writeln!(o, "fallback ticks          {:>9}", f.fallback_ticks);
    for (name, q) in [
        ("stage 1", f.solve_time_ms.stage1),
        ("stage 2", f.solve_time_ms.stage2),
        ("stage 1 + 2", f.solve_time_ms.total),
    ] {
        if let Some(q) = q {
            let _ = writeln!(
                o,
                "solve time {name:<12} median {:.3} ms, p99 {:.3} ms, max {:.3} ms",
                q.median, q.p99, q.max
            );
        }
    }
    let _ = write!(o, "{}", verdict(summary));
    o
}
