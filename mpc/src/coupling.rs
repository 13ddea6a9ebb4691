//! Neighbour coupling: which neighbours a robot is coupled to, and the separating
//! half-planes Stage 2 keeps against them (the safety argument for robot pairs).
//!
//! **Neighbours** (DESIGN.md, "Safety when everyone solves at once"): robot j is coupled
//! when the two previously exchanged plans bring the pair within
//! max(r_comm, 2 v_max N dt + g') at some step of the horizon (closest approach, not
//! only the current distance: two plans made while decoupled may already cross
//! further ahead, and the shifted plans are the fallback; with a smaller range, e.g.
//! r_comm alone, such a pair can collide, see `neighbour_rows`;
//! released 0.1 m beyond: hysteresis; both robots of a pair compute the same
//! distance from the same two plans, so they agree), at most `max_neighbours`, nearest
//! first (ties by id). For each coupled j and κ = 0..N, with p̄_i, p̄_j the two previous
//! plans at time k+κ (holding their last point) and n = (p̄_j − p̄_i)/‖·‖:
//! nᵀ(p_i − p̄_i) ≤ ‖p̄_j − p̄_i‖/2 − g'/2 − r_p, with g' = √(g_min² + (v_max dt)²) so the
//! chord between two samples also keeps g_min. Summing i's and j's rows gives
//! ‖p_i − p_j‖ ≥ g' + 2 r_p for the new nominal plans, hence ≥ g' ≥ g_min for the true
//! positions (each within r_p of its nominal by (18a)); the shifted plans satisfy the
//! rows of the next tick, which keeps them feasible. When the previous plans are
//! nearer than that (a fallback braked one of them, or real time put them there), the
//! pair is in conflict at that step: the right-hand side is floored at
//! `Controller::restore(κ)` = `LIN_BUFFER` − ½ v̂ dt (κ − κ_turn)⁺, so each robot moves
//! away from its previous plan by its half of the deficit where it can reach that far
//! after turning round, and before that neither moves towards the other (the rows stay
//! feasible there). A conflict far in the horizon is so undone before the pair gets
//! there; one near the present does not grow.
//! Obstacle-role neighbours (silent or gone, held where they stop): nᵀ(p_i − p̄_j) ≤
//! −(g' + r_p + extra), relaxed to the distance the robot already has when it is
//! nearer (`obstacle_clearance`: a neighbour becomes an obstacle suddenly, nearer
//! than that). A neighbour with non-finite data is not coupled (and is counted in
//! `TickOutput::coupled` only when used).
//!
//! **Late neighbours** (its plan of the previous tick did not arrive; the caller gives
//! it the `Late` role with the newest plan q it has, made at tick q_k < k − 1). It is
//! alive and solving, against this robot's previous plan (if it got that) keeping to its
//! half of the gap, or, if it did not, under these same rows. This robot does not know
//! the previous plan p̄_j it solves from, but it can bound it: every plan a robot
//! makes starts where its previous plan has it, within the tube (`anchor_jump`, J),
//! and moves at most v_max·dt a step, so at step κ of this tick each of the plans made
//! since q, p̄_j among them, is within R(κ) = v_max dt (κ + ℓ) + ℓ J of C = q at
//! tick q_k + 1, with ℓ = k − 1 − q_k the plans missed. So the distance D between
//! the two previous plans is at least d_lb = ‖C − p̄_i‖ − R, and the direction n from
//! p̄_i to p̄_j is within α = asin(R / ‖C − p̄_i‖) of the direction to C; the normal m
//! of a cooperative neighbour's plane is n turned by a tilt in [0, PLANE_TILT_MAX].
//! Its row leaves this robot G(D) − 2c along m, with c = ½ g' + r_p and
//! G(D) = D cos φ − max(½ D cos φ − c, buffer), nondecreasing in D, so
//! ρ = max(G(d_lb) − 2c, 0) is safe whatever D is. `late_rows` keeps, per step, three
//! half-planes nᵀ(p_i − p̄_i) ≤ ρ cos(W/4) whose normals are the ends and middle of the
//! arc W of possible m (W ≤ π + PLANE_TILT_MAX): any m in the arc is λ n_a + μ n_b of two
//! adjacent ones with λ, μ ≥ 0 and λ + μ ≤ 1 / cos(W/4), so mᵀ(p_i − p̄_i) ≤ ρ for all of
//! them. When it may be anywhere (R ≥ ‖C − p̄_i‖) the three normals are 120° apart with
//! ρ = 0: the robot keeps its previous plan's point at that step. Sums: cooperative j
//! plus late i gives mᵀ(p_j − p_i) ≥ D cos φ − h_j − (G(D) − 2c) = 2c; both late gives
//! nᵀ(p_j − p_i) ≥ D − 2(G(D) − 2c) ≥ 2c since G(D) ≤ ½ D + c. Floored rows (ρ = 0)
//! keep, as for cooperative pairs, the pair from getting nearer than its previous plans
//! (less the buffers, 2·`LIN_BUFFER` of room over cos 60° at most). So a late plan
//! constrains a robot only against that neighbour and only as near as it may be: the
//! held ticks of the earlier design (the whole tick followed the shifted plan whenever
//! any coupled neighbour was late, 1 − (1 − loss)^(n−1) of them) are gone. A neighbour of
//! which no plan has arrived at all (infinite `extra_margin`: it may be anywhere) still
//! makes the tick hold its course (`FallbackReason::NeighbourLate`). The argument
//! assumes the tube holds; a robot that lost its tracking re-anchors at its measured
//! state (`Controller::tracking_lost`), and its neighbours see that plan when it arrives.

use crate::controller::Controller;
use crate::model::{RobotModel, State};
use crate::ocp::NbRow;
use crate::plan::Plan;

/// How a neighbour's plan is used in Stage 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NeighbourRole {
    /// A live, punctual neighbour: the separation is shared (each robot keeps to its
    /// half of the gap between the two previously exchanged plans; DESIGN.md, "Safety
    /// when everyone solves at once").
    Cooperative,
    /// A neighbour that will not move from the given plan's points but cannot be trusted
    /// to do its half (silent or gone, held where its gateway stops it): this robot
    /// keeps the whole `g_min` plus `extra_margin` [m] from the given plan.
    Obstacle {
        /// Additional clearance [m], e.g. how far the robot may have driven since.
        extra_margin: f64,
    },
    /// A live neighbour whose plan from the previous tick did not arrive (the given plan
    /// is its newest, older one). It may be solving right now from this robot's previous
    /// plan (it got that one) and keep to its half of the gap to it, or be doing the same
    /// as this robot: keeping clear of where its missing plan can be (the module docs,
    /// "Late neighbours"; rows from [`Controller::late_rows`]). `extra_margin` [m] is how
    /// far it may be from the given plan, used to decide whether it is in coupling range;
    /// infinite when no plan of it has arrived yet and the given one is a placeholder:
    /// it may be anywhere, and the tick holds its course
    /// (`FallbackReason::NeighbourLate`).
    Late {
        /// How far [m] the neighbour may be from the given plan.
        extra_margin: f64,
    },
}

/// A neighbour's latest plan as this robot holds it.
#[derive(Debug, Clone, Copy)]
pub struct Neighbour<'a> {
    /// Its robot id.
    pub id: u32,
    /// Its latest plan.
    pub plan: &'a Plan,
    /// How to treat it.
    pub role: NeighbourRole,
}

/// Row slots a coupled neighbour has at each horizon step: one half-plane for a
/// cooperative or obstacle-role neighbour, three for a late one
/// ([`Controller::late_rows`]).
pub(crate) const ROWS_PER_NEIGHBOUR: usize = 3;
/// Hysteresis of the neighbour selection [m] beyond r_comm.
pub const NEIGHBOUR_HYSTERESIS: f64 = 0.1;
/// Right-hand rule: range beyond the coupled separation [m] and weight [cost/m].
/// (Off by default: in our runs it slowed paper-sim down more than it helped the swaps;
/// the deadlock escape below does that job.)
const RH_RANGE: f64 = 0.3;
const RH_WEIGHT: f64 = 0.0;
/// Largest rotation of a cooperative separating plane [rad] (see `Controller::tilt`).
const PLANE_TILT_MAX: f64 = 0.7;
/// How fast [m per step] a relaxed obstacle-role clearance grows back to the full one
/// (see `Controller::obstacle_clearance`), and after how many steps: those of a relaxed
/// obstacle ([`crate::ocp::RECOVER_RATE`], [`crate::ocp::RECOVER_AFTER`]).
const ESCAPE_RATE: f64 = crate::ocp::RECOVER_RATE;
const ESCAPE_AFTER: usize = crate::ocp::RECOVER_AFTER;
/// How far [m] a fallback plan may cross a neighbour row before it brakes (rounding).
const BRAKE_TOL: f64 = 1e-3;

impl Controller {
    /// Selects the coupled neighbours and fills the per-step rows; returns their ids.
    pub(crate) fn neighbour_rows(
        &mut self,
        k: u64,
        x: &State,
        neighbours: &[Neighbour<'_>],
    ) -> Vec<u32> {
        let c = &self.cfg;
        let n = c.horizon;
        let m = c.max_neighbours;
        self.nb_rows.iter_mut().for_each(|r| *r = None);
        self.nb_paths.clear();
        self.rh_terms.iter_mut().for_each(|r| *r = [0.0; 2]);
        self.late.clear();
        self.hold_for.clear();
        let own = match self.prev.as_ref() {
            Some(p) if p.is_finite() => p.clone(),
            _ => Plan::stationary(k, *x, n),
        };
        let p_own0 = own.state_at(k);
        let mut cands: Vec<(f64, u32, usize)> = Vec::new();
        for (idx, nb) in neighbours.iter().enumerate() {
            if nb.id == self.id || !nb.plan.is_finite() {
                continue;
            }
            // Closest approach of the two exchanged plans over the horizon.
            let d = (0..=n as u64)
                .map(|i| {
                    let (a, b) = (own.state_at(k + i), nb.plan.state_at(k + i));
                    (a[0] - b[0]).hypot(a[1] - b[1])
                })
                .fold(f64::INFINITY, f64::min);
            let was = self.coupled.get(&nb.id).copied().unwrap_or(false);
            let unsure = match nb.role {
                NeighbourRole::Late { extra_margin } => extra_margin.max(0.0),
                _ => 0.0,
            };
            // Coupling range: every robot that can be reached within the horizon. Two
            // robots that plan decoupled may each move their plan anywhere within
            // v_max·κ·dt of the old one at step κ, so a pair decoupled at r_comm < reach
            // can exchange plans that already conflict, and then neither the rows nor the
            // fallback (the shifted conflicting plans) can separate them (seen in tests
            // after a tick-0 fallback). The rows of far robots never bind and, through
            // the nearest-row slots of the QP, cost no QP size.
            let reach = c
                .r_comm
                .max(2.0 * self.reach_speed() * c.dt * n as f64 + self.g_prime);
            let d_any = d - unsure;
            let within = d_any <= reach || (was && d_any <= reach + NEIGHBOUR_HYSTERESIS);
            self.coupled.insert(nb.id, within);
            if !within {
                continue;
            }
            if let NeighbourRole::Late { extra_margin } = nb.role {
                self.late.push(nb.id);
                if !extra_margin.is_finite() {
                    // No plan of it has arrived: it may be anywhere, so no rows can
                    // bound it; this tick holds its course.
                    self.hold_for.push(nb.id);
                    continue;
                }
            }
            // Nearest first, a late one by how near it may be.
            cands.push((d_any, nb.id, idx));
        }
        cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        cands.truncate(m);
        let half_g = 0.5 * self.g_prime;
        let r_p = self.tube.r_p;
        let mut ids = Vec::with_capacity(cands.len());
        let stride = ROWS_PER_NEIGHBOUR * m;
        for (slot, &(_, id, idx)) in cands.iter().enumerate() {
            let nb = &neighbours[idx];
            ids.push(id);
            if let NeighbourRole::Late { .. } = nb.role {
                for kk in 0..=n {
                    let rows = self.late_rows(k, kk, own.state_at(k + kk as u64), nb.plan);
                    for (r, row) in rows.into_iter().enumerate() {
                        self.nb_rows[kk * stride + ROWS_PER_NEIGHBOUR * slot + r] = Some(row);
                    }
                }
                continue;
            }
            self.nb_paths.push(
                (0..=n as u64)
                    .map(|i| {
                        let p = nb.plan.state_at(k + i);
                        [p[0], p[1]]
                    })
                    .collect(),
            );
            let d0 = {
                let pj = nb.plan.state_at(k);
                [pj[0] - p_own0[0], pj[1] - p_own0[1]]
            };
            for kk in 0..=n {
                let t = k + kk as u64;
                let pi = own.state_at(t);
                let pj = nb.plan.state_at(t);
                let mut dv = [pj[0] - pi[0], pj[1] - pi[1]];
                let mut dist = dv[0].hypot(dv[1]);
                if dist < 1e-9 {
                    // Degenerate: the direction between the current positions, else by id.
                    dv = d0;
                    let d0n = dv[0].hypot(dv[1]);
                    dv = if d0n > 1e-9 {
                        [dv[0] / d0n, dv[1] / d0n]
                    } else if self.id < id {
                        [1.0, 0.0]
                    } else {
                        [-1.0, 0.0]
                    };
                    dist = 0.0;
                } else {
                    dv = [dv[0] / dist, dv[1] / dist];
                }
                let (nrm, rhs) = match nb.role {
                    NeighbourRole::Cooperative => {
                        // Right-hand rule on the plane itself: rotate the normal
                        // counter-clockwise by φ(d), the same φ on both sides (both
                        // robots compute it from the same two plans), see `tilt`;
                        // not against a parked plan (`crate::liveness`, "Parked
                        // neighbours"), which both see flagged as well.
                        let phi = if own.parked || nb.plan.parked {
                            0.0
                        } else {
                            self.tilt(dist)
                        };
                        let (sp, cp) = phi.sin_cos();
                        let m = [cp * dv[0] - sp * dv[1], sp * dv[0] + cp * dv[1]];
                        let base = m[0] * pi[0] + m[1] * pi[1];
                        // Two previous plans nearer than the rows need (one robot
                        // braked out of a fallback, a late tick): the pair is in conflict
                        // at this step. Each robot moves away from the other by its half
                        // of the deficit, but by no more than `restore(kk)`: nothing at
                        // the present (κ = 0 may not move: the row then only keeps the
                        // pair from getting nearer, instead of both rows being
                        // infeasible and both robots falling back for good), a growing
                        // share of what it can reach further out. So a conflict far in
                        // the horizon is undone before the pair gets there, where
                        // keeping it (the rule before) let it arrive with the shifted
                        // plans: two robots at 0.07 m in a lossy netns run.
                        let half_gap = 0.5 * dist * cp - half_g - r_p;
                        (m, base + half_gap.max(self.restore(kk)))
                    }
                    NeighbourRole::Obstacle { extra_margin }
                    | NeighbourRole::Late { extra_margin } => (
                        dv,
                        dv[0] * pj[0] + dv[1] * pj[1]
                            - self.obstacle_clearance(x, nb.plan.state_at(k), extra_margin, kk),
                    ),
                };
                self.nb_rows[kk * stride + ROWS_PER_NEIGHBOUR * slot] = Some(NbRow { n: nrm, rhs });
                // Right-hand rule: a linear cost pulling p_i to its right of the line
                // towards j when the two plans come close (cost only: safety untouched).
                let near = self.g_prime + 2.0 * r_p;
                let (rh_range, rh_weight) = (RH_RANGE, RH_WEIGHT);
                if kk >= 1
                    && matches!(nb.role, NeighbourRole::Cooperative)
                    && dist < near + rh_range
                {
                    let w = rh_weight * (1.0 - (dist - near) / rh_range).clamp(0.0, 1.0);
                    self.rh_terms[kk][0] -= w * dv[1];
                    self.rh_terms[kk][1] += w * dv[0];
                }
            }
        }
        ids
    }

    /// The rows at horizon step `kk` against a late neighbour whose newest plan `q` is
    /// older than the previous tick's, with `pi` this robot's previous plan there (see
    /// the module docs, "Late neighbours"): three half-planes nᵀp ≤ nᵀp̄_i + ρ cos(W/4)
    /// whose normals span the arc W of directions the neighbour's missing plan, and the
    /// tilt of its separating plane, may take, so that for every normal in that arc
    /// this robot moves no more than ρ towards it from its previous plan.
    pub(crate) fn late_rows(&self, k: u64, kk: usize, pi: State, q: &Plan) -> [NbRow; 3] {
        let c = &self.cfg;
        let step = self.v_max * c.dt;
        // Plans of it made since `q`, the newest of which this robot misses (≥ 1).
        let lag = k.saturating_sub(1).saturating_sub(q.k).max(1) as f64;
        // Each of them starts where the one before has it (within the tube: a jump of at
        // most `anchor_jump`), so all of them lie, at step kk, within `reach` of where
        // `q` has it one step after it was made.
        let centre = q.state_at(q.k + 1);
        let reach = step * (kk as f64 + lag) + lag * self.anchor_jump();
        let (dx, dy) = (centre[0] - pi[0], centre[1] - pi[1]);
        let dist = dx.hypot(dy);
        let (angles, rho) = if dist.is_nan() || dist <= reach {
            // It may be anywhere around: no closer in any direction (a point).
            let third = std::f64::consts::TAU / 3.0;
            ([0.0, third, 2.0 * third], 0.0)
        } else {
            let alpha = (reach / dist).asin();
            // The previous plans are at least `d_lb` apart; with the plane tilt the
            // neighbour applies at that distance, its row leaves this robot
            // G(d) − 2c, nondecreasing in d, so G(d_lb) − 2c holds for the true d.
            let d_lb = dist - reach;
            let half = 0.5 * self.g_prime + self.tube.r_p;
            let g = d_lb * self.tilt(d_lb).cos();
            let big_g = g - (0.5 * g - half).max(crate::ocp::LIN_BUFFER);
            let rho = (big_g - 2.0 * half).max(0.0);
            let theta = dy.atan2(dx);
            let (lo, hi) = (theta - alpha, theta + alpha + PLANE_TILT_MAX);
            ([lo, 0.5 * (lo + hi), hi], rho * (0.25 * (hi - lo)).cos())
        };
        let room = rho.max(2.0 * crate::ocp::LIN_BUFFER);
        angles.map(|a| {
            let n = [a.cos(), a.sin()];
            NbRow {
                n,
                rhs: n[0] * pi[0] + n[1] * pi[1] + room,
            }
        })
    }

    /// The room [m] a cooperative row leaves at horizon step `kk` when the two previous
    /// plans are in conflict there (nearer than g' + 2 r_p): `LIN_BUFFER` − ½ v̂ dt
    /// (κ − κ_turn)⁺, i.e. the robot must move away from its previous plan by up to half
    /// of what it can reach in the κ steps left once it has turned round (κ_turn: the
    /// steps a unicycle needs to turn by π; 0 for an omni robot), and until then it may
    /// come `LIN_BUFFER` nearer (the rows' buffer). A budget that started at κ = 1 asked
    /// unicycles facing each other to back off at once: the lossless 16-swap fell back on
    /// 31 % of its ticks and 6 of 16 arrived, against 19 % and 16 of 16 with the turn.
    /// Both robots of the pair do the same, so the gap at a step κ of a conflict grows by
    /// up to v̂ dt κ a tick (or the deficit, whichever is less); it shrinks by no more
    /// than the two buffers.
    pub(crate) fn restore(&self, kk: usize) -> f64 {
        // A unicycle may face the neighbour (v ≥ 0): it turns round before it can move
        // away, at most π at its turn rate.
        let turn = match self.cfg.model {
            RobotModel::Unicycle => {
                let w = self.cfg.omega_bounds[0]
                    .abs()
                    .min(self.cfg.omega_bounds[1].abs());
                (std::f64::consts::PI / (w * self.cfg.dt).max(1e-9)).ceil()
            }
            RobotModel::Omni3(_) => 0.0,
        };
        let away = (kk as f64 - turn).max(0.0);
        crate::ocp::LIN_BUFFER - 0.5 * self.reach_speed() * self.cfg.dt * away
    }

    /// The rotation φ [rad] of a cooperative pair's separating plane when the two
    /// previous plans are `d` apart at that step: PLANE_TILT_MAX, reduced so that
    /// d·cos φ ≥ g' + 2 r_p + 2·buffer (the previous plans stay feasible), 0 when tight.
    ///
    /// Why it is safe: with m = R(φ) n, robot i keeps mᵀ(p_i − p̄_i) ≤ ½ d cos φ − ½ g'
    /// − r_p and robot j, whose normal −n rotates by the same φ to −m, keeps
    /// −mᵀ(p_j − p̄_j) ≤ the same; since mᵀ(p̄_j − p̄_i) = d cos φ the sum is
    /// mᵀ(p_j − p_i) ≥ g' + 2 r_p, so ‖p_j − p_i‖ ≥ g' + 2 r_p as with φ = 0. At
    /// p_i = p̄_i the row reads 0 ≤ ½ d cos φ − ½ g' − r_p, which the bound on φ keeps.
    /// Why it helps: a counter-clockwise rotation frees the half-plane towards the
    /// robot's right (relative to the direction to j) and narrows it to the left, on both
    /// sides at once, so a head-on or wedged pair slides past each other keeping right
    /// (the right-hand rule of buffered Voronoi cells, applied to the planes rather than
    /// to the goal) instead of stopping face to face.
    pub(crate) fn tilt(&self, d: f64) -> f64 {
        let need = self.g_prime + 2.0 * self.tube.r_p + 2.0 * crate::ocp::LIN_BUFFER;
        if d <= need {
            0.0
        } else {
            (need / d).acos().min(PLANE_TILT_MAX)
        }
    }

    /// The clearance [m] the nominal plan keeps at horizon step `kk` from an
    /// `Obstacle`-role neighbour whose plan is at `pj` now: g' + r_p + extra, or, when
    /// the robot at `x` is already nearer than that, the distance it has (less
    /// [`crate::ocp::RELAX_GAP`]) growing by [`ESCAPE_RATE`] a step after the first
    /// [`ESCAPE_AFTER`], up to the full clearance.
    ///
    /// A neighbour turns into an obstacle suddenly (it died, or went silent), and a
    /// cooperative pair is only g' + 2 r_p apart, less than the full clearance: the
    /// rows would be infeasible at once, every tick would fall back, and the fallback
    /// (the shifted plan, made when the neighbour was expected elsewhere) is what drove
    /// robots into a dead neighbour. Relaxed, the robot may not come nearer than it is
    /// (its true position stays within r_p of the nominal, so it can only creep by its
    /// tracking error), and its plan has to leave the extra margin — the disc where the
    /// neighbour may be — at a walking pace. Without that growth a plan could circle
    /// the hold point at the distance it had, inside the disc, and so pass the stopped
    /// robot at 0.21 m (g_min 0.25; a robot that died while driving with its last plan
    /// lost, `agent/tests/dead_neighbour.rs`). Never below g' for the nominal, so that
    /// creeping stops there (true distance ≥ g' − r_p); nearer than that the tick
    /// needs slack and falls back.
    pub(crate) fn obstacle_clearance(
        &self,
        x: &State,
        pj: State,
        extra_margin: f64,
        kk: usize,
    ) -> f64 {
        let full = self.g_prime + self.tube.r_p + extra_margin.max(0.0);
        let now = (x[0] - pj[0]).hypot(x[1] - pj[1]) - crate::ocp::RELAX_GAP
            + ESCAPE_RATE * kk.saturating_sub(ESCAPE_AFTER) as f64;
        if now.is_finite() {
            full.min(now).max(self.g_prime)
        } else {
            full
        }
    }

    /// The obstacle-role neighbours whose plan stands still (held where they stop) as
    /// Stage-1 discs: centre, and the clearance Stage 2 keeps from them with δ in place
    /// of the tube radius, g' + δ + extra margin (relaxed like any Stage-1 obstacle
    /// when the anchor is nearer).
    pub(crate) fn standing(&self, neighbours: &[Neighbour<'_>]) -> Vec<([f64; 2], f64)> {
        neighbours
            .iter()
            .filter_map(|nb| match nb.role {
                NeighbourRole::Obstacle { extra_margin } => {
                    let p0 = nb.plan.states.first()?;
                    let still = nb
                        .plan
                        .states
                        .iter()
                        .all(|s| (s[0] - p0[0]).abs() < 1e-9 && (s[1] - p0[1]).abs() < 1e-9);
                    let ok = still && p0[0].is_finite() && p0[1].is_finite();
                    ok.then(|| {
                        let r = self.g_prime + self.cfg.delta + extra_margin.max(0.0);
                        ([p0[0], p0[1]], r)
                    })
                }
                NeighbourRole::Cooperative | NeighbourRole::Late { .. } => None,
            })
            .collect()
    }

    /// The fallback plan: `shifted` up to its last step that keeps this tick's neighbour
    /// rows and does not drive into a neighbour's newest plan, then stopped there (u = 0;
    /// a unicycle can stop at once). The shifted plan keeps the rows of cooperative
    /// neighbours by construction, but not those of a neighbour that has just become an
    /// obstacle somewhere its old plan did not go — following it would drive into that
    /// robot. Nor does it keep clear of a cooperative neighbour that broke its own plan
    /// (it stopped when its tracking was lost, or braked out of a fallback): the two
    /// previous plans then conflict, the rows only undo that from κ_turn on
    /// (`Controller::restore`), and a robot that falls back tick after tick would follow
    /// its old plan into the stopped one (two robots at 0.22 m, g_min 0.25, in a lossy
    /// 8-swap). So the plan also stops before its first step that comes nearer to a
    /// neighbour's plan than the separation two plans keep (g' + 2 r_p) and nearer than
    /// the step before: it may leave a conflict, not drive deeper into one.
    pub(crate) fn brake_before_conflict(&self, mut plan: Plan) -> Plan {
        let m = ROWS_PER_NEIGHBOUR * self.cfg.max_neighbours;
        let n = plan.inputs.len();
        let sep = self.g_prime + 2.0 * self.tube.r_p;
        let gap = |kk: usize, path: &[[f64; 2]], p: &State| {
            let q = path
                .get(kk)
                .or(path.last())
                .copied()
                .unwrap_or([f64::INFINITY; 2]);
            (p[0] - q[0]).hypot(p[1] - q[1])
        };
        let breaks = |kk: usize, p: &State| {
            let nearer = kk >= 1
                && self.nb_paths.iter().any(|path| {
                    let d = gap(kk, path, p);
                    d < sep && d < gap(kk - 1, path, &plan.states[kk - 1]) - BRAKE_TOL
                });
            nearer
                || self.nb_rows[kk * m..(kk + 1) * m]
                    .iter()
                    .flatten()
                    .any(|r| r.n[0] * p[0] + r.n[1] * p[1] > r.rhs + BRAKE_TOL)
        };
        let Some(first) = (0..=n).find(|&kk| breaks(kk, &plan.states[kk])) else {
            return plan;
        };
        let stop = first.saturating_sub(1);
        let hold = plan.states[stop];
        for kk in stop..=n {
            plan.states[kk] = hold;
        }
        for u in plan.inputs.iter_mut().skip(stop) {
            *u = [0.0; 3];
        }
        plan
    }
}

#[cfg(test)]
#[path = "coupling_tests.rs"]
mod tests;
