//! `trace.csv`: one row per robot per tick, as fixed by `DESIGN.md` ("CLI and outputs").
//!
//! Header, exactly: `t,robot,x,y,theta,v,omega,stage1_ms,stage2_ms`.
//!
//! - `t` \[s\], `robot` (id), `x`, `y` \[m\], `theta` [rad, in (−π, π]]: the true (disturbed)
//!   state at time t;
//! - `v` [m/s], `omega` [rad/s]: the input applied on [t, t + dt) (eq. 19);
//! - `stage1_ms`, `stage2_ms`: wall-clock solve time of that robot's Stage 1 and Stage 2
//!   in that tick \[ms\] (Stage 1 is a no-op for DMPC, so ≈ 0).
//!
//! Rows are ordered by tick, then by robot in scenario order. After the last tick there
//! is **one final row per robot at t = ticks·dt** (the scenario's duration) with the true
//! state after the last input, and the four input/solve columns **empty**, since no
//! input is applied and nothing is solved there. A run of `T` ticks with `N` robots
//! therefore has `N·(T + 1)` data rows. The final row is what travel time is judged on
//! (`metrics::evaluate` uses it too), so a tool recomputing arrival from the trace sees
//! the same samples; CSV readers that want numbers everywhere can drop rows with an empty
//! `v` (pandas reads them as NaN).
//!
//! Numbers are written in Rust's shortest round-trip form (states and inputs are exact,
//! so two runs with the same seed give the same state columns byte for byte); `t` is
//! rounded to 1e-9 s so that 0.6 prints as `0.6`, and solve times to 1 µs.
//! Why a tick fell back is not a column (the header is fixed): it is listed in
//! `summary.json` under `fallbacks`.
//!
//! An omnidirectional run (`model = "omni3"`) has one more column at the end, `vy`
//! [m/s], the lateral body velocity applied ([`HEADER_OMNI`]; `v` is then v_x); a
//! unicycle's trace is unchanged.

use std::io::{self, Write};

use crate::sim::SimResult;

/// The header line of `trace.csv` (without the newline).
pub const HEADER: &str = "t,robot,x,y,theta,v,omega,stage1_ms,stage2_ms";
/// The header of an omni3 run's `trace.csv`: [`HEADER`] and a trailing `vy`.
pub const HEADER_OMNI: &str = "t,robot,x,y,theta,v,omega,stage1_ms,stage2_ms,vy";

/// `k·dt` rounded to 1e-9 s, so that sample times print without float noise.
pub fn tick_time(k: u64, dt: f64) -> f64 {
    (k as f64 * dt * 1e9).round() / 1e9
}

/// Writes the whole trace (header, tick rows, final rows) to `w`.
///
/// # Errors
/// Whatever `w` returns.
pub fn write_trace<W: Write>(res: &SimResult, mut w: W) -> io::Result<()> {
    let dt = res.scenario.dt;
    let omni = res.scenario.model != crate::scenario::ModelName::Unicycle;
    writeln!(w, "{}", if omni { HEADER_OMNI } else { HEADER })?;
    for r in &res.records {
        write!(
            w,
            "{},{},{},{},{},{},{},{:.3},{:.3}",
            tick_time(r.k, dt),
            r.robot,
            r.x[0],
            r.x[1],
            r.x[2],
            r.u[0],
            r.u[1],
            r.stage1_ms,
            r.stage2_ms
        )?;
        if omni {
            write!(w, ",{}", r.u[2])?;
        }
        writeln!(w)?;
    }
    let t_end = tick_time(res.scenario.ticks() as u64, dt);
    let tail = if omni { ",,,,," } else { ",,,," };
    for (id, x) in &res.final_states {
        writeln!(w, "{t_end},{id},{},{},{}{tail}", x[0], x[1], x[2])?;
    }
    w.flush()
}
