//! The safety constraints of [`super::Ocp`] as geometry: the relaxed radius of an obstacle
//! and side of the workspace in one solve, the first period's arc row, and the exact check
//! of an iterate (samples and the arcs between them, [`crate::arc`]) that decides whether
//! an SQP step is accepted. The transcription into QP rows is in [`super`].

use super::{
    Kind, LocalRow, Ocp, OcpData, OcpSpec, ARC_NEAR, RECOVER_AFTER, RECOVER_RATE, RELAX_GAP,
    ROLLOUT_TOL,
};
use crate::arc;
use crate::model::{Input, State};

impl Ocp {
    /// The radius an obstacle disc of tightened radius `r` has at step `k` of this
    /// solve: `r`, or, when even the best start (the anchor moved outwards by
    /// [`Ocp::start_freedom`]) is inside it, that start's distance less [`RELAX_GAP`]. A
    /// real robot lands inside its tightened sets now and then (a late command, a loaded
    /// CPU); with the full radius every solve would need slack, every tick would fall
    /// back, and a braked robot would stay stuck there. Relaxed, the plan may not come
    /// nearer than the robot's tube already is, and moves out as the cost wants.
    ///
    /// Within [`OcpSpec::relaxable`] of `r` (the agent's real-time margin; the tube
    /// radius in lock step) the relaxed radius holds for the whole horizon. A robot
    /// deeper than that (real time put it there) gets the relaxed radius only for the
    /// first [`RECOVER_AFTER`] steps (time to turn away), after which the radius grows
    /// back by [`RECOVER_RATE`] a step to r − `relaxable`: the plan has to leave, so
    /// that tracking errors cannot ratchet it in tick after tick. Capping the
    /// relaxation there instead left every solve of such a robot infeasible: it fell
    /// back tick after tick, held beside the obstacle while the loopback's wheel noise
    /// carried it deeper (a netns run at 20 % loss: 293 of 300 ticks, clearance 0.028 m).
    pub(super) fn obstacle_radius(
        sp: &OcpSpec,
        d: &OcpData<'_>,
        k: usize,
        c: [f64; 2],
        r: f64,
    ) -> f64 {
        let now =
            (d.anchor[0] - c[0]).hypot(d.anchor[1] - c[1]) + Self::start_freedom(sp) - RELAX_GAP;
        if !now.is_finite() {
            return r;
        }
        let cap = r - sp.relaxable.max(0.0);
        if now >= cap {
            r.min(now)
        } else {
            cap.min(now + Self::recovery(k))
        }
    }

    /// How far [m] a relaxation beyond `relaxable` has grown back by step `k`
    /// ([`Ocp::obstacle_radius`]).
    fn recovery(k: usize) -> f64 {
        RECOVER_RATE * k.saturating_sub(RECOVER_AFTER) as f64
    }

    /// The arc of period `j` (from `xs[j]` under `us[j]`) against an obstacle disc
    /// (centre `c`, radius `r`) where it comes nearer than both its samples, at the
    /// fraction f of the period: the row n̂ᵀ(p(f) − c) ≥ r with p(f) linearised in
    /// (x_j, u_j) through the model's Jacobians over f·dt, n̂ the direction from c to
    /// the iterate's nearest point (f held: at the nearest point the distance's
    /// derivative in f is 0). A row of step j + 1; None where the samples are the
    /// nearest points (their own rows hold them) or the arc is far from the disc.
    pub(super) fn arc_row(
        sp: &OcpSpec,
        xs: &[State],
        us: &[Input],
        j: usize,
        c: [f64; 2],
        r: f64,
    ) -> Option<(f64, LocalRow)> {
        let (pa, pb) = (xs[j], xs[j + 1]);
        let da = (pa[0] - c[0]).hypot(pa[1] - c[1]);
        let db = (pb[0] - c[0]).hypot(pb[1] - c[1]);
        let len = us[j][0].hypot(us[j][2]) * sp.dt;
        if arc::lower_bound(da, db, len) > r + ARC_NEAR {
            return None;
        }
        let near = arc::closest(&pa, &us[j], sp.dt, c);
        let f = near.fraction;
        if !(1e-3..=1.0 - 1e-3).contains(&f) || near.distance >= da.min(db) - 1e-9 {
            return None;
        }
        let (x_f, am, bm) = sp.model.discretise(&pa, &us[j], f * sp.dt, sp.integrator);
        let (nx, ny) = (x_f[0] - c[0], x_f[1] - c[1]);
        let nd = nx.hypot(ny);
        if nd < 1e-9 {
            return None;
        }
        let n = [nx / nd, ny / nd];
        // −n̂ᵀ(A δx + B δu) ≤ n̂ᵀ(p̄(f) − c) − r.
        let mut row = LocalRow::on_point([0.0; 2], nd - r);
        for col in 0..3 {
            row.cx[col] = -(n[0] * am[0][col] + n[1] * am[1][col]);
            row.cu[col] = -(n[0] * bm[0][col] + n[1] * bm[1][col]);
            row.rhs += row.cx[col] * pa[col] + row.cu[col] * us[j][col];
        }
        Some((nd - r, row))
    }

    /// The tightened workspace interval of coordinate `c` at step `k` of this solve,
    /// widened to the anchor (plus [`RELAX_GAP`]) when the anchor is outside it, and
    /// beyond `relaxable` only for a while, as [`Ocp::obstacle_radius`].
    pub(super) fn workspace_bounds(sp: &OcpSpec, d: &OcpData<'_>, k: usize, c: usize) -> [f64; 2] {
        let (lo, hi) = (sp.workspace[0][c], sp.workspace[1][c]);
        let (a, m) = (d.anchor[c], sp.relaxable.max(0.0));
        let gap = RELAX_GAP - Self::start_freedom(sp);
        if !a.is_finite() {
            return [lo, hi];
        }
        let back = Self::recovery(k);
        let low = if a - gap >= lo - m {
            lo.min(a - gap)
        } else {
            (lo - m).min(a - gap + back)
        };
        let high = if a + gap <= hi + m {
            hi.max(a + gap)
        } else {
            (hi + m).max(a + gap - back)
        };
        [low, high]
    }

    /// How far the nominal start may be from the anchor: the tube radius r_p in Stage 2
    /// ((18a)), 0 where x₀ is the anchor. A relaxation only needs to make up what the
    /// start cannot: in lock step the true state is never more than r_p inside a
    /// tightened set, so Stage 2 relaxes nothing there beyond the buffer, and the true
    /// states keep d_safe.
    pub(super) fn start_freedom(sp: &OcpSpec) -> f64 {
        if sp.kind == Kind::Stage2 {
            sp.tube.0.max(0.0)
        } else {
            0.0
        }
    }

    /// Largest violation of the exact safety constraints (obstacle discs, workspace,
    /// neighbour half-planes) on the current iterate, κ ≥ 1 (κ = 0 too for Stage 2).
    /// Obstacle discs are checked on the whole arc of each period, not only at the
    /// samples ([`crate::arc::closest`]): the QP's rows hold at the samples, and a plan
    /// whose path between two of them cuts into a disc (by up to the chord's depth when
    /// it drives past, the sagitta when it turns away) fails the check like any other
    /// violation (another SQP iteration, the line search, or the fallback).
    pub fn rollout_violation(&self, d: &OcpData<'_>) -> f64 {
        self.violation_and_step(d).0
    }

    pub(super) fn violation_and_step(&self, d: &OcpData<'_>) -> (f64, u32) {
        let sp = &self.spec;
        let mut worst = (0.0, 0);
        let first = if sp.kind == Kind::Stage2 { 0 } else { 1 };
        for k in first..=sp.n {
            let mut v: f64 = 0.0;
            let p = self.xs[k];
            if !p.iter().all(|c| c.is_finite()) {
                return (f64::INFINITY, k as u32);
            }
            for &(c, r) in sp.obstacles.iter().chain(d.discs) {
                let r = Self::obstacle_radius(sp, d, k, c, r);
                let db = (p[0] - c[0]).hypot(p[1] - c[1]);
                v = v.max(r - db);
                if k >= 1 {
                    // The arc driven from the previous sample: it may come nearer than
                    // either sample (crate::arc).
                    let (pa, u) = (self.xs[k - 1], self.us[k - 1]);
                    let da = (pa[0] - c[0]).hypot(pa[1] - c[1]);
                    let len = u[0].hypot(u[2]) * sp.dt;
                    if arc::lower_bound(da, db, len) < r {
                        v = v.max(r - arc::closest(&pa, &u, sp.dt, c).distance);
                    }
                }
            }
            for c in 0..2 {
                let [lo, hi] = Self::workspace_bounds(sp, d, k, c);
                v = v.max(p[c] - hi).max(lo - p[c]);
            }
            // Obstacles and the workspace get no tolerance: the true state is within H
            // of the nominal, and H is all the tightening they have. A violation of
            // theirs counts as ROLLOUT_TOL more, so any at all is beyond the tolerance.
            if v > 0.0 {
                v += ROLLOUT_TOL;
            }
            for nb in d.neighbour_rows_at(sp.neighbour_rows, k) {
                v = v.max(nb.n[0] * p[0] + nb.n[1] * p[1] - nb.rhs);
            }
            for slot in 0..sp.conn_slots {
                if let Some(c) = d.conn.get(k * sp.conn_slots + slot).copied().flatten() {
                    v = v.max((p[0] - c.centre[0]).hypot(p[1] - c.centre[1]) - c.radius);
                }
            }
            if v > worst.0 {
                worst = (v, k as u32);
            }
        }
        worst
    }
}
