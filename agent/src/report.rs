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
//!
//! For the omnidirectional files of case study 2 (`paper-omni-connectivity-xi1.5`,
//! `-xi2.0`: Table II; `paper-omni-collision`: Table III; recognised by name, model
//! omni3, DI-DTMPC and robot ids 1–3 / 1–4) the table adds the paper's rows beside
//! tubefleet's, each row labelled `paper` or `tubefleet`: this run's, and with `fleet sim`
//! the same file under the single-stage DMPC baseline ("on the same omni model"; the
//! paper's PDMPC [9] is quoted, not rebuilt: the paper does not describe it enough to).
//! Each row gives each robot's cost J_i (here Σ over the run's ticks of
//! ‖x − x_g‖²_Q + ‖u‖²_R on the true states and applied inputs, `summary.json`'s `cost`)
//! and the mean solve time of one input step (Stage 1 + Stage 2 of a robot-tick). The paper does not say over which
//! horizon or with which goals its J_i is summed, and its poses are those of its reference
//! [9], which it does not give (ours: `deploy/scenarios/README.md`), so the costs are not
//! comparable figure for figure; its times are MATLAB + IPOPT on a laptop.

use std::fmt::Write as _;

use crate::metrics::Metrics;
use crate::scenario::{ControllerKind, Scenario};
use crate::summary::Summary;

/// Table I, DI-DTMPC column: robots 1–4 then the mean \[s\].
pub const PAPER_DI_DTMPC: [f64; 5] = [6.40, 7.60, 5.40, 5.40, 6.20];
/// Table I, single-stage DMPC column: robots 1–4 then the mean \[s\].
pub const PAPER_DMPC: [f64; 5] = [11.00, 8.60, 5.80, 9.00, 8.60];

/// One row of the paper's Table II or III: label, J_i per robot, mean solve time [s].
pub type PaperCostRow = (&'static str, &'static [f64], Option<f64>);

/// Table II, ξ = 1.5 m: PDMPC [9] (0 inner iterations) and DI-DTMPC.
pub const PAPER_TABLE2_XI15: [PaperCostRow; 2] = [
    ("PDMPC [9], paper", &[104.0, 252.0, 187.0], Some(0.563)),
    ("DI-DTMPC, paper", &[264.0, 101.0, 157.0], Some(0.999)),
];
/// Table II, ξ = 2.0 m.
pub const PAPER_TABLE2_XI20: [PaperCostRow; 2] = [
    ("PDMPC [9], paper", &[156.0, 256.0, 190.0], Some(0.568)),
    ("DI-DTMPC, paper", &[397.0, 101.0, 160.0], Some(1.065)),
];
/// Table III (the paper gives no times for it).
pub const PAPER_TABLE3: [PaperCostRow; 3] = [
    (
        "PDMPC [9] 0 it., paper",
        &[562.0, 379.0, 342.0, 289.0],
        None,
    ),
    (
        "PDMPC [9] 1 it., paper",
        &[518.0, 369.0, 332.0, 280.0],
        None,
    ),
    ("DI-DTMPC, paper", &[398.0, 177.0, 123.0, 117.0], None),
];

/// The paper's Table II or III rows for this scenario, with a title, if it is one of the
/// case-study-2 files.
pub fn paper_cost_rows(s: &Scenario) -> Option<(&'static str, &'static [PaperCostRow])> {
    let ids: Vec<u32> = s.robots.iter().map(|r| r.id).collect();
    if s.model != crate::scenario::ModelName::Omni3 || s.controller != ControllerKind::DiDtmpc {
        return None;
    }
    match (s.name.as_str(), ids.as_slice()) {
        ("paper-omni-connectivity-xi1.5", [1, 2, 3]) => Some((
            "Table II (connectivity, xi = 1.5 m)",
            &PAPER_TABLE2_XI15[..],
        )),
        ("paper-omni-connectivity-xi2.0", [1, 2, 3]) => Some((
            "Table II (connectivity, xi = 2.0 m)",
            &PAPER_TABLE2_XI20[..],
        )),
        ("paper-omni-collision", [1, 2, 3, 4]) => {
            Some(("Table III (collision)", &PAPER_TABLE3[..]))
        }
        _ => None,
    }
}

/// A row of tubefleet's own beside the run in a Table II/III: the same file run with
/// another controller (`fleet sim` adds the single-stage DMPC baseline, see
/// [`crate::acceptance::dmpc_baseline`]).
#[derive(Debug, Clone, Copy)]
pub struct BaselineRow<'a> {
    /// Controller name in the table, e.g. `"DMPC"`.
    pub method: &'a str,
    /// Its figures on the same scenario and seed.
    pub metrics: &'a Metrics,
}

/// The cost table of a case-study-2 file: the paper's rows, then tubefleet's (this run,
/// then `baselines`), then for each baseline one line with its outcome (arrival,
/// connectivity, violations), since only the run's own outcome has the lines below.
fn cost_table(o: &mut String, summary: &Summary, metrics: &Metrics, baselines: &[BaselineRow<'_>]) {
    let Some((title, rows)) = paper_cost_rows(&summary.config) else {
        return;
    };
    let _ = writeln!(
        o,
        "{title}: cost J_i per robot and mean solve time per input step [s]"
    );
    let _ = writeln!(
        o,
        "rows \"paper\": the paper's figures (MATLAB + IPOPT, its own poses); rows \"tubefleet\": this implementation on this file, seed {}",
        summary.seed
    );
    let mut head = format!("{:<24}", "method");
    for r in &summary.robots {
        let _ = write!(head, " {:>9}", format!("robot {}", r.id));
    }
    let _ = write!(head, " {:>9}", "time [s]");
    let _ = writeln!(o, "{head}");
    let _ = writeln!(o, "{}", "-".repeat(head.len()));
    for (label, costs, time) in rows {
        let _ = write!(o, "{label:<24}");
        for c in costs.iter() {
            let _ = write!(o, " {c:>9.0}");
        }
        let t = time.map_or_else(|| "-".into(), |t| format!("{t:.3}"));
        let _ = writeln!(o, " {t:>9}");
    }
    let ours = std::iter::once((controller_label(summary.controller), metrics))
        .chain(baselines.iter().map(|b| (b.method, b.metrics)));
    for (method, m) in ours {
        let _ = write!(o, "{:<24}", format!("{method}, tubefleet"));
        for r in &m.robots {
            let _ = write!(o, " {:>9.1}", r.cost);
        }
        let t = m
            .mean_solve_ms
            .map_or_else(|| "-".into(), |t| format!("{:.4}", t / 1e3));
        let _ = writeln!(o, " {t:>9}");
    }
    let s = &summary.config;
    for b in baselines {
        let m = b.metrics;
        let n = m.robots.len();
        let arrived = m.robots.iter().filter(|r| r.reached).count();
        let mean = m
            .mean_travel_time
            .map_or_else(String::new, |t| format!(", mean travel {t:.2} s"));
        let _ = write!(
            o,
            "{}, tubefleet: {arrived} of {n} robots arrived{mean}",
            b.method
        );
        if let (Some(c), Some(d)) = (&s.connectivity, m.max_connectivity_distance) {
            let ok = if d <= c.max_distance + 1e-9 {
                "ok"
            } else {
                "VIOLATED"
            };
            let _ = write!(
                o,
                "; max connected distance {d:.4} m (max_distance {} m) {ok}",
                c.max_distance
            );
        }
        let v = m.violations(s);
        let v = if v.is_empty() {
            "no violation".to_string()
        } else {
            v.join("; ")
        };
        let _ = writeln!(o, "; {v}");
    }
    let _ = writeln!(o);
}

/// The name of a controller in the tables.
fn controller_label(k: ControllerKind) -> &'static str {
    match k {
        ControllerKind::DiDtmpc => "DI-DTMPC",
        ControllerKind::Dmpc => "DMPC",
    }
}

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
pub fn table(summary: &Summary, metrics: &Metrics) -> String {
    table_with_baselines(summary, metrics, &[])
}

/// [`table`] with tubefleet's rows of other controllers on the same scenario in the
/// Table II/III of a case-study-2 file (nothing else changes; the verdict is the run's).
pub fn table_with_baselines(
    summary: &Summary,
    metrics: &Metrics,
    baselines: &[BaselineRow<'_>],
) -> String {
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
    cost_table(&mut o, summary, metrics, baselines);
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
    if let Some(hz) = f.truth_rate_hz {
        let _ = writeln!(
            o,
            "continuous time         the truth stream, {hz:.1} Hz (slowest robot), on a {:.0} ms grid",
            1e3 * s.dt / crate::metrics::ARC_POINTS as f64
        );
    }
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
    let _ = writeln!(
        o,
        "over solve budget       {:>9}  (solve_budget {} ms, Stage 1 + 2 of a robot-tick)",
        f.over_budget_ticks, f.solve_budget_ms
    );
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

#[cfg(test)]
mod tests {
    use super::*;

    fn file(name: &str) -> Scenario {
        let p = format!(
            "{}/../deploy/scenarios/{name}.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        Scenario::from_file(&p).unwrap_or_else(|e| panic!("{p}: {e}"))
    }

    #[test]
    fn the_case_study_2_files_get_their_tables_and_only_they() {
        let t = |n: &str| paper_cost_rows(&file(n)).map(|(title, rows)| (title, rows.len()));
        assert_eq!(
            t("paper-omni-connectivity-xi1.5"),
            Some(("Table II (connectivity, xi = 1.5 m)", 2))
        );
        assert_eq!(
            t("paper-omni-connectivity-xi2.0"),
            Some(("Table II (connectivity, xi = 2.0 m)", 2))
        );
        assert_eq!(
            t("paper-omni-collision"),
            Some(("Table III (collision)", 3))
        );
        assert_eq!(t("paper-sim"), None);
        let mut dmpc = file("paper-omni-collision");
        dmpc.controller = ControllerKind::Dmpc;
        assert!(paper_cost_rows(&dmpc).is_none());
    }
}
