//! Lock-step fleet simulator: every robot ticks together on one simulated clock, solves
//! from the plans all robots published at the previous tick, and its input is applied
//! to the true plant with the scenario's bounded disturbance.
//!
//! Deterministic for a seed: the same scenario gives the same states and inputs (solve
//! times, measured here with the wall clock around each stage, naturally differ).
//!
//! With [`SimOptions::plan_loss`] > 0 the plans go the way a networked agent's do: each
//! robot encodes its plan as the `PlanMsg` it would publish, every other robot receives
//! it with probability 1 − loss (independently, from the scenario seed), and each robot
//! builds its neighbours with the agent's [`NeighbourTable`] rules (late plans, stale
//! neighbours). As in the agent, tick 0 announces a stationary plan and commands zero.
//! This is the packet-loss test of the deployment, in lock step and reproducible.
//!
//! # Threads
//! Within a tick every robot's Stage 1 and Stage 2 read only what the previous tick
//! exchanged (the published plans, or each robot's own neighbour table) and write only
//! that robot's controller, so the robots of a tick are solved on
//! [`SimOptions::threads`] threads (default: all cores). Each thread takes the next
//! unsolved robot of the tick; the outcomes are gathered by robot index and everything
//! after them — records, disturbance, plant, plan exchange — runs in robot order on the
//! calling thread. The states, inputs and plans are therefore bit-identical for a seed
//! whatever the thread count; only the solve times, measured around each robot's own
//! stages inside the thread that solves it, differ. One thread is the sequential loop.

use std::num::NonZeroUsize;
use std::sync::{Mutex, PoisonError};
use std::time::Instant;

use crate::disturbance::Disturbance;
use crate::neighbours::{NeighbourRules, NeighbourTable, TickNeighbour};
use crate::scenario::Scenario;
use tubefleet_mpc::model::{self, Input, State};
use tubefleet_mpc::TickOutput;
use tubefleet_mpc::{ConfigError, Controller, Neighbour, NeighbourRole, Plan, TickStatus};
use tubefleet_proto::{encode, fleet_tag, PlanMsg};

/// One robot at one tick.
#[derive(Debug, Clone, PartialEq)]
pub struct TickRecord {
    /// Tick index k.
    pub k: u64,
    /// Time t = k·dt [s].
    pub t: f64,
    /// Robot id.
    pub robot: u32,
    /// True state at t.
    pub x: State,
    /// Input applied on [t, t + dt).
    pub u: Input,
    /// Stage-1 solve time of this tick [ms].
    pub stage1_ms: f64,
    /// Stage-2 solve time of this tick [ms].
    pub stage2_ms: f64,
    /// Solved or fell back.
    pub status: TickStatus,
    /// Neighbours coupled in Stage 2.
    pub coupled: usize,
}

/// A Stage-1 warm start kept for plotting.
#[derive(Debug, Clone, PartialEq)]
pub struct WarmStartSample {
    /// Robot id.
    pub robot: u32,
    /// The warm start (its `k` is the tick it was made at).
    pub plan: Plan,
}

/// A robot's Stage-2 plan of one tick, its N + 1 nominal states (the inputs are not
/// kept: 32 robots over 100 s at N = 30 hold about 12 MB of states).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanSample {
    /// Robot id.
    pub robot: u32,
    /// Tick the plan was made at (the record's `k`).
    pub k: u64,
    /// x*[k|k], …, x*[k+N|k]: the plan the robot published at that tick.
    pub states: Vec<State>,
}

/// Everything a simulation produced.
#[derive(Debug, Clone)]
pub struct SimResult {
    /// The scenario that ran.
    pub scenario: Scenario,
    /// Records ordered by tick, then by robot in scenario order; ticks 0..ticks.
    pub records: Vec<TickRecord>,
    /// True state of each robot (scenario order) at t = duration, after the last input.
    pub final_states: Vec<(u32, State)>,
    /// A few Stage-1 warm starts per robot (ticks 0, and every `warm_start_every`).
    pub warm_starts: Vec<WarmStartSample>,
    /// The Stage-2 plan of every record, in the records' order (`fleet run`: the plans
    /// the recorder received, at most one per record).
    pub plans: Vec<PlanSample>,
    /// `fleet run` / `fleet record`: the true motion between the ticks as measured (the
    /// `truth` stream), which the continuous-time figures then use instead of the arcs
    /// rebuilt from the inputs; `None` from the simulator, whose inputs are the truth.
    pub truth: Option<TruthStream>,
}

/// Each robot's true pose between the ticks as a pose stream measured it
/// (`crate::fleet_run`: the loopback simulators' `truth`, 50 Hz by default).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TruthStream {
    /// Per robot id, its pose on the grid t = j·dt/`metrics::ARC_POINTS` of the
    /// continuous-time check (`metrics::arcs` has the same shape), the tick samples
    /// included; `None` where the stream has none.
    pub arcs: std::collections::BTreeMap<u32, Vec<Option<State>>>,
    /// Per robot: poses received per second of the recorded run.
    pub rate_hz: Vec<(u32, f64)>,
}

/// Simulator options.
#[derive(Debug, Clone, Copy)]
pub struct SimOptions {
    /// Keep a Stage-1 warm start every this many ticks (0: only tick 0).
    pub warm_start_every: u64,
    /// Probability in [0, 1) that a plan does not reach a given neighbour (0: every
    /// robot holds every plan of the previous tick, the ideal exchange).
    pub plan_loss: f64,
    /// Run the controllers as the agents configure them, with this real-time margin [m]
    /// (`realtime::agent_config`: inflated clearances, no tolerance); None: the scenario's
    /// own clearances, as the paper.
    pub agent_margin: Option<f64>,
    /// Threads that solve the robots of a tick; `None`: all cores
    /// (`std::thread::available_parallelism`). One is the sequential loop.
    pub threads: Option<NonZeroUsize>,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            warm_start_every: 10,
            plan_loss: 0.0,
            agent_margin: None,
            threads: None,
        }
    }
}

/// The thread count `threads` stands for: itself, or all cores for `None` (one when
/// the core count cannot be read).
pub fn thread_count(threads: Option<NonZeroUsize>) -> usize {
    threads
        .or_else(|| std::thread::available_parallelism().ok())
        .map_or(1, NonZeroUsize::get)
}

/// `f(i, &mut items[i])` for every item on up to `threads` threads (the calling thread
/// is one of them), each taking the next unstarted item; results in item order.
///
/// # Panics
/// Re-raises a panic of `f` on the calling thread.
fn par_map_mut<T: Send, R: Send>(
    items: &mut [T],
    threads: usize,
    f: impl Fn(usize, &mut T) -> R + Sync,
) -> Vec<R> {
    let threads = threads.min(items.len());
    if threads <= 1 {
        return items.iter_mut().enumerate().map(|(i, t)| f(i, t)).collect();
    }
    let queue = Mutex::new(items.iter_mut().enumerate());
    let work = || {
        let mut done = Vec::new();
        loop {
            // The lock is held only to take the next item, never across `f`.
            let next = queue.lock().unwrap_or_else(PoisonError::into_inner).next();
            let Some((i, t)) = next else { break done };
            done.push((i, f(i, t)));
        }
    };
    let mut done = std::thread::scope(|sc| {
        let helpers: Vec<_> = (1..threads).map(|_| sc.spawn(work)).collect();
        let mut done = work();
        for h in helpers {
            match h.join() {
                Ok(d) => done.extend(d),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        done
    });
    done.sort_unstable_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

/// What solving one robot at one tick gave.
struct Solved {
    out: TickOutput,
    stage1_ms: f64,
    stage2_ms: f64,
}

/// Robot `i`'s tick `k`: its neighbours from what the previous tick exchanged (`table`
/// when plans can be lost, else `published`), Stage 1 and Stage 2, each timed.
#[allow(clippy::too_many_arguments)]
fn solve_robot(
    s: &Scenario,
    k: u64,
    i: usize,
    ctl: &mut Controller,
    table: &mut NeighbourTable,
    x: &State,
    published: &[Option<Plan>],
    lossy: bool,
) -> Solved {
    let held: Vec<TickNeighbour> = if lossy { table.for_tick(k) } else { Vec::new() };
    let neighbours: Vec<Neighbour<'_>> = if lossy {
        held.iter().map(TickNeighbour::neighbour).collect()
    } else {
        published
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .filter_map(|(j, p)| {
                p.as_ref().map(|plan| Neighbour {
                    id: s.robots[j].id,
                    plan,
                    role: NeighbourRole::Cooperative,
                })
            })
            .collect()
    };
    if lossy && k == 0 {
        return Solved {
            out: TickOutput::announce(k, x, s.horizon),
            stage1_ms: 0.0,
            stage2_ms: 0.0,
        };
    }
    let t0 = Instant::now();
    ctl.stage1(k, x, &neighbours);
    let stage1_ms = ms(t0);
    let t1 = Instant::now();
    let out = ctl.stage2(k, x, &neighbours);
    Solved {
        out,
        stage1_ms,
        stage2_ms: ms(t1),
    }
}

/// Whether the plan robot `from` published at tick `k` is lost on its way to `to`:
/// a SplitMix64 finaliser of the four, compared with `loss`.
fn lost(seed: u64, k: u64, from: u32, to: u32, loss: f64) -> bool {
    let mut z = seed
        ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (u64::from(from) << 32 | u64::from(to)).wrapping_mul(0xD6E8_FEB8_6659_FD93);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z >> 11) as f64 / (1u64 << 53) as f64) < loss
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Runs the scenario lock-step for its whole duration.
///
/// # Errors
/// [`ConfigError`] when a controller cannot be built from the scenario.
pub fn run(s: &Scenario, opts: SimOptions) -> Result<SimResult, ConfigError> {
    let cfg = opts.agent_margin.map_or_else(
        || s.controller_config().build(),
        |m| crate::realtime::agent_config(s, m),
    )?;
    let mut ctls = s
        .robots
        .iter()
        .map(|r| Controller::new(&cfg, r.id, r.goal))
        .collect::<Result<Vec<_>, _>>()?;
    let mut dist: Vec<Disturbance> = s
        .robots
        .iter()
        .map(|r| Disturbance::new(s.seed, r.id, s.disturbance))
        .collect();
    let mut x: Vec<State> = s.robots.iter().map(|r| r.start).collect();
    // Plans every robot published at the previous tick (what all of them hold). Before
    // the first tick every robot announces that it stands still at its start, so that
    // tick 0 already has the coupled constraints (Assumption 1: starts are separated).
    let mut published: Vec<Option<Plan>> = s
        .robots
        .iter()
        .map(|r| Some(Plan::stationary(0, r.start, s.horizon)))
        .collect();
    let ticks = s.ticks() as u64;
    let mut records = Vec::with_capacity(ticks as usize * s.robots.len());
    let mut warm_starts = Vec::new();
    let mut plans = Vec::with_capacity(records.capacity());
    let lossy = opts.plan_loss > 0.0;
    let tag = fleet_tag(&s.name);
    let rules = NeighbourRules::for_scenario(s, crate::realtime::GATEWAY_TIMEOUT_S + 0.1);
    let mut tables: Vec<NeighbourTable> = s
        .robots
        .iter()
        .map(|r| {
            let mut t = NeighbourTable::new(tag, r.id, rules);
            for o in s.robots.iter().filter(|o| o.id != r.id) {
                t.on_presence(o.id, true, 0);
            }
            t
        })
        .collect();

    let threads = thread_count(opts.threads);
    let plant = s.robot_model();
    for k in 0..ticks {
        let mut robots: Vec<_> = ctls.iter_mut().zip(tables.iter_mut()).collect();
        let solved = par_map_mut(&mut robots, threads, |i, (ctl, table)| {
            solve_robot(s, k, i, ctl, table, &x[i], &published, lossy)
        });
        let mut next_published = Vec::with_capacity(s.robots.len());
        for (i, r) in solved.into_iter().enumerate() {
            let keep = k == 0 || (opts.warm_start_every > 0 && k % opts.warm_start_every == 0);
            if let (true, Some(w)) = (keep, &r.out.warm_start) {
                warm_starts.push(WarmStartSample {
                    robot: s.robots[i].id,
                    plan: w.clone(),
                });
            }
            records.push(TickRecord {
                k,
                t: k as f64 * s.dt,
                robot: s.robots[i].id,
                x: x[i],
                u: r.out.u,
                stage1_ms: r.stage1_ms,
                stage2_ms: r.stage2_ms,
                status: r.out.status,
                coupled: r.out.coupled.len(),
            });
            plans.push(PlanSample {
                robot: s.robots[i].id,
                k,
                states: r.out.plan.states.clone(),
            });
            next_published.push(Some(r.out.plan));
        }
        // Apply every input to the true plant, then exchange plans.
        for (i, rec) in records[records.len() - s.robots.len()..].iter().enumerate() {
            let d = dist[i].sample();
            let nominal = plant.step(&x[i], &rec.u, s.dt, s.integrator);
            x[i] = [
                nominal[0] + d[0],
                nominal[1] + d[1],
                model::wrap_angle(nominal[2] + d[2]),
            ];
        }
        if lossy {
            for (i, p) in next_published.iter().enumerate() {
                let Some(plan) = p else { continue };
                let from = s.robots[i].id;
                let flags = u8::from(plan.parked) << 1;
                let Ok(msg) = PlanMsg::new(tag, from, k, 0, flags, &plan.states) else {
                    continue;
                };
                let bytes = encode(&msg);
                for (j, t) in tables.iter_mut().enumerate() {
                    let to = s.robots[j].id;
                    if j != i && !lost(s.seed, k, from, to, opts.plan_loss) {
                        let _ = t.on_plan(from, &bytes);
                    }
                }
            }
        }
        published = next_published;
    }
    Ok(SimResult {
        scenario: s.clone(),
        records,
        final_states: s.robots.iter().map(|r| r.id).zip(x).collect(),
        warm_starts,
        plans,
        truth: None,
    })
}

#[cfg(all(test, feature = "fleet-tools"))]
#[allow(clippy::unwrap_used)] // tests may panic
mod tests {
    use super::*;

    /// The controller moves between threads (`par_map_mut` hands `&mut Controller` to
    /// helper threads); this fails to compile if it stops being `Send`.
    #[test]
    fn controller_and_neighbour_table_are_send() {
        fn send<T: Send>() {}
        send::<Controller>();
        send::<NeighbourTable>();
    }

    fn swap(n: usize, ticks: usize) -> Scenario {
        let p = format!(
            "{}/../deploy/scenarios/paper-sim.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        let s = Scenario::from_file(&p).unwrap_or_else(|e| panic!("{p}: {e}"));
        let o = crate::bench::BenchOptions {
            ticks: Some(ticks),
            robots: Some(n),
        };
        crate::bench::bench_scenario(&s, o).unwrap()
    }

    /// The run without its solve times (the only thing threads may change).
    type Outcome = (
        Vec<TickRecord>,
        Vec<(u32, State)>,
        Vec<WarmStartSample>,
        Vec<PlanSample>,
    );

    fn outcome(mut r: SimResult) -> Outcome {
        for rec in &mut r.records {
            rec.stage1_ms = 0.0;
            rec.stage2_ms = 0.0;
        }
        (r.records, r.final_states, r.warm_starts, r.plans)
    }

    fn run_with(s: &Scenario, plan_loss: f64, threads: usize) -> SimResult {
        let opts = SimOptions {
            warm_start_every: 3,
            plan_loss,
            threads: NonZeroUsize::new(threads),
            ..SimOptions::default()
        };
        run(s, opts).unwrap()
    }

    #[test]
    fn a_swap_is_bit_identical_on_one_and_on_two_threads() {
        let s = swap(8, 20);
        let one = run_with(&s, 0.0, 1);
        assert_eq!(one.records.len(), 8 * 20);
        assert!(one.records.iter().any(|r| r.u[0] > 0.0), "nobody moved");
        assert_eq!(outcome(one), outcome(run_with(&s, 0.0, 2)));
    }

    #[test]
    fn a_lossy_swap_is_bit_identical_on_one_and_on_three_threads() {
        let s = swap(4, 20);
        let one = run_with(&s, 0.2, 1);
        assert_eq!(outcome(one), outcome(run_with(&s, 0.2, 3)));
    }

    #[test]
    fn par_map_mut_keeps_item_order_and_touches_every_item_once() {
        let mut items: Vec<u64> = (0..37).collect();
        for threads in [1, 2, 5, 64] {
            let out = par_map_mut(&mut items, threads, |i, v| {
                *v += 1;
                (i, *v)
            });
            assert_eq!(out.len(), 37);
            assert!(out.iter().enumerate().all(|(i, (j, _))| i == *j));
        }
        assert!(items.iter().enumerate().all(|(i, v)| *v == i as u64 + 4));
        assert!(par_map_mut(&mut Vec::<u8>::new(), 2, |_, _| ()).is_empty());
    }
}
