//! `fleet`: simulate or benchmark a whole scenario on one machine.
//!
//! - `fleet sim SCENARIO --out DIR [--strict]`: validates the scenario, runs the whole
//!   fleet lock-step in this process (deterministic for a seed), writes `trace.csv`,
//!   `summary.json`, the SVG plots and `run.mcap` (Foxglove; see `docs/outputs.md`) into
//!   DIR, and prints a table like the paper's Table I with the safety figures and a
//!   verdict line; on the paper's case-study-2 files also its Table II or III, with the
//!   same file rerun under the DMPC baseline as a row of its own. Exit status 0 when the run completed (whatever the verdict), 3 with
//!   `--strict` when the verdict is FAIL, 1 on any error (bad scenario, unwritable DIR),
//!   with the message on stderr.
//! - `fleet bench [SCENARIO] [--ticks T] [--robots N]`: per-robot per-tick solve time of
//!   Stage 1, Stage 2 and both, median / p99 / max, and the real-time factor (default
//!   scenario `deploy/scenarios/paper-sim.toml`, relative to the working directory).
//! - `fleet table [SCENARIO] [--save-failed DIR]`: the controller's acceptance table in
//!   lock step (`tubefleet_agent::acceptance`), one line per row; exit status 3 when a row
//!   fails; `--save-failed` writes each failed row's scenario file into DIR.
//! - `--threads N` on `sim`, `bench` and `table`: the robots of a tick are solved on N
//!   threads (default: all cores; 1: one after the other); the outcome is the same.
//!
//! - `fleet run SCENARIO --out DIR`: the fleet as real processes on this machine — per
//!   robot a loopback simulator, a `gateway` and an `agent` over Zenoh — with this
//!   process as router and recorder; writes the same outputs as `fleet sim` plus
//!   `network.json` (plan sizes, plan latency, each agent's CPU share and memory, the
//!   agents' drop counters), shows a live line per robot, and stops every child at the
//!   end, on Ctrl-C too. The `agent`, `gateway` and `loopback` binaries are taken from
//!   the folder of this executable (or `--bin-dir`).
//! - `fleet record SCENARIO --out DIR [zenoh options]`: the recorder alone, for a fleet
//!   already running on other hosts.
//!
//! - `--foxglove [ADDR]` on `run` and `record`: serve a live view for Foxglove (WebSocket)
//!   at ADDR (default 127.0.0.1:8765) while the fleet drives; `fleet sim --live` plays the
//!   finished simulation out on it at real time (see `tubefleet_agent::foxglove_live`).
//!
//! Logs go to stderr through `tracing`, filtered by `RUST_LOG` (default `info`).

use std::num::NonZeroUsize;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};
use tubefleet_agent::acceptance;
use tubefleet_agent::bench::{self, BenchOptions};
use tubefleet_agent::fleet_run::{self, NetworkFigures, RunOptions};
use tubefleet_agent::foxglove_live::{self, FoxgloveArgs, LiveView};
use tubefleet_agent::output;
use tubefleet_agent::report;
use tubefleet_agent::scenario::Scenario;
use tubefleet_agent::sim::{self, SimOptions};
use tubefleet_agent::zconf::ZenohArgs;

/// Simulate or benchmark a tubefleet scenario on one machine.
#[derive(Debug, Parser)]
#[command(name = "fleet", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate the whole fleet lock-step in this process and write trace, summary, plots.
    Sim {
        /// Scenario file (TOML, see deploy/scenarios/README.md).
        scenario: PathBuf,
        /// Output directory (created if needed; existing outputs are overwritten).
        #[arg(long)]
        out: PathBuf,
        /// Exit with status 3 when a robot did not arrive or a safety check failed.
        #[arg(long)]
        strict: bool,
        /// After writing the outputs, play the run out at real time as a live view for
        /// Foxglove (at --foxglove ADDR, default 127.0.0.1:8765), once a client connects.
        #[arg(long)]
        live: bool,
        #[command(flatten)]
        live_view: FoxgloveArgs,
        /// Keep a Stage-1 warm start for the plot every this many ticks (and tick 0).
        #[arg(long, default_value_t = 10)]
        warm_start_every: u64,
        /// Lose each plan on its way to each neighbour with this probability (0 to 0.9),
        /// seeded from the scenario: the agents' neighbour rules over a lossy link, in
        /// lock step (see `fleet run` for the real thing).
        #[arg(long, default_value_t = 0.0, value_parser = parse_loss)]
        plan_loss: f64,
        /// Threads that solve the robots of a tick (default: all cores; 1: sequential).
        /// The outcome is the same for any count.
        #[arg(long)]
        threads: Option<NonZeroUsize>,
        #[command(flatten)]
        solver: SolverArg,
    },
    /// Run the fleet as processes (loopback simulator, gateway, agent per robot) over Zenoh.
    Run {
        /// Scenario file (TOML, see deploy/scenarios/README.md).
        scenario: PathBuf,
        /// Output directory (created if needed; also gets the children's logs).
        #[arg(long)]
        out: PathBuf,
        /// Folder of the agent, gateway and loopback binaries (default: this executable's).
        #[arg(long)]
        bin_dir: Option<PathBuf>,
        /// Router endpoint of this process (default: a free port on 127.0.0.1).
        #[arg(long)]
        listen: Option<String>,
        #[command(flatten)]
        live_view: FoxgloveArgs,
        /// No live per-robot lines.
        #[arg(long)]
        quiet: bool,
        /// Exit with status 3 when a robot did not arrive or a safety check failed.
        #[arg(long)]
        strict: bool,
    },
    /// Record a fleet already running (on any hosts) and write trace, summary, plots.
    Record {
        /// Scenario file the fleet runs.
        scenario: PathBuf,
        #[command(flatten)]
        live_view: FoxgloveArgs,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// No live per-robot lines.
        #[arg(long)]
        quiet: bool,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Print per-robot per-tick solve times (Stage 1, Stage 2, both): median, p99, max.
    Bench {
        /// Scenario file.
        #[arg(default_value = "deploy/scenarios/paper-sim.toml")]
        scenario: PathBuf,
        /// Ticks to simulate (default: the scenario's duration).
        #[arg(long)]
        ticks: Option<usize>,
        /// Replace the fleet by an antipodal swap of this many robots on a circle.
        #[arg(long)]
        robots: Option<usize>,
        /// Print the report as JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Threads that solve the robots of a tick (default: all cores; 1: sequential).
        /// The outcome is the same for any count.
        #[arg(long)]
        threads: Option<NonZeroUsize>,
        #[command(flatten)]
        solver: SolverArg,
    },
    /// The controller's acceptance table, in lock step: paper-sim seeds, antipodal swaps
    /// (lossless and lossy), random fleets, ten times the disturbance. One line per
    /// run; exits with status 3 when a row fails.
    Table {
        /// Base scenario of every row.
        #[arg(default_value = "deploy/scenarios/paper-sim.toml")]
        scenario: PathBuf,
        /// paper-sim disturbance seeds 1..=N.
        #[arg(long, default_value_t = 100)]
        seeds: u64,
        /// Largest antipodal swap (of 4, 8, 16, 32).
        #[arg(long, default_value_t = 32)]
        max_swap: usize,
        /// Random fleets 1..=N.
        #[arg(long, default_value_t = 10)]
        random: u64,
        /// Plan loss of the lossy swap rows.
        #[arg(long, default_value_t = 0.2, value_parser = parse_loss)]
        loss: f64,
        /// Threads that solve the robots of a tick (default: all cores; 1: sequential).
        /// The outcome is the same for any count.
        #[arg(long)]
        threads: Option<NonZeroUsize>,
        /// Write the scenario of each failed row to DIR (`swap-8-loss-0.2.toml`, ...), to
        /// rerun it with `fleet sim` and look at its plots.
        #[arg(long, value_name = "DIR")]
        save_failed: Option<PathBuf>,
        #[command(flatten)]
        solver: SolverArg,
    },
}

/// `--solver` of `sim`, `bench` and `table`.
#[derive(Debug, clap::Args)]
struct SolverArg {
    /// QP solver, instead of the scenario's `solver` key: clarabel or ipm.
    #[arg(long = "solver", value_parser = parse_backend)]
    name: Option<tubefleet_agent::scenario::Backend>,
}

/// An error for `main` to return: printed by its `Display` (with causes), not `Debug`.
struct CliError(Box<dyn std::error::Error>);

impl<E: std::error::Error + 'static> From<E> for CliError {
    fn from(e: E) -> Self {
        Self(Box::new(e))
    }
}

impl CliError {
    /// A scenario error, prefixed with the file it came from.
    fn scenario(path: &std::path::Path, e: tubefleet_agent::scenario::ScenarioError) -> Self {
        use tubefleet_agent::scenario::ScenarioError;
        match e {
            // The I/O error already names the path.
            e @ ScenarioError::Io { .. } => e.into(),
            e => Self(format!("{}: {e}", path.display()).into()),
        }
    }
}

impl std::fmt::Debug for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The message, then each cause that it does not already quote.
        let mut msg = self.0.to_string();
        let mut cause = self.0.source();
        while let Some(c) = cause {
            let c_msg = c.to_string();
            if !msg.contains(&c_msg) {
                msg = format!("{msg}: {c_msg}");
            }
            cause = c.source();
        }
        write!(f, "{msg}")
    }
}

fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn"));
    // Ignore a second initialisation (there is none in this binary).
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

fn parse_loss(v: &str) -> Result<f64, String> {
    let p: f64 = v
        .parse()
        .map_err(|_| format!("`{v}` is not a number (a probability, e.g. 0.2)"))?;
    if (0.0..=0.9).contains(&p) {
        Ok(p)
    } else {
        Err(format!("{p} is outside 0 to 0.9 (a probability, e.g. 0.2)"))
    }
}

fn sim_cmd(
    path: &std::path::Path,
    out: &std::path::Path,
    strict: bool,
    live: Option<std::net::SocketAddr>,
    opts: SimOptions,
    solver: Option<tubefleet_agent::scenario::Backend>,
) -> Result<ExitCode, CliError> {
    let s = load_scenario(path, solver)?;
    let loss = if opts.plan_loss > 0.0 {
        format!(", {:.0} % of plans lost", 100.0 * opts.plan_loss)
    } else {
        String::new()
    };
    eprintln!(
        "fleet sim: {} ({}, {} QP solver), {} robots, {} ticks of {} s{loss} ...",
        s.name,
        report::controller_name(s.controller),
        s.solver.name(),
        s.robots.len(),
        s.ticks(),
        s.dt
    );
    let started = Instant::now();
    let res = sim::run(&s, opts)?;
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "fleet sim: simulated in {wall:.2} s wall clock on {} threads ({:.2}x real time); writing {}",
        sim::thread_count(opts.threads),
        s.ticks() as f64 * s.dt / wall.max(1e-9),
        out.display()
    );
    let written = output::write_all(&res, out)?;
    if written.summary.fleet.fallback_ticks > 0 {
        tracing::warn!(
            ticks = written.summary.fleet.fallback_ticks,
            "some ticks fell back to the shifted previous plan (see summary.json, fallbacks)"
        );
    }
    // Tables II and III: the same file under the DMPC baseline beside this run.
    let dmpc = if report::paper_cost_rows(&s).is_some() && opts.plan_loss == 0.0 {
        eprintln!("fleet sim: the same scenario with the DMPC baseline (Table II/III) ...");
        Some(acceptance::dmpc_baseline(&s)?)
    } else {
        None
    };
    let baselines: Vec<report::BaselineRow<'_>> = dmpc
        .iter()
        .map(|m| report::BaselineRow {
            method: "DMPC",
            metrics: m,
        })
        .collect();
    println!(
        "{}",
        report::table_with_baselines(&written.summary, &written.metrics, &baselines)
    );
    if report::paper_column(&s).is_some() && opts.plan_loss == 0.0 {
        println!("{}", acceptance::table_one(&s)?);
    }
    println!("outputs:");
    for f in &written.files {
        println!("  {}", f.display());
    }
    if live.is_some() {
        runtime()?.block_on(async {
            if let Some(mut view) = LiveView::start_or_warn(&s, live).await {
                let wait = std::time::Duration::from_secs(120);
                foxglove_live::replay(&res, &mut view, wait).await;
                view.stop().await;
            }
        });
    }
    let ok = written.summary.fleet.all_reached && written.summary.fleet.safe;
    Ok(if strict && !ok {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

/// The scenario at `path`, with its QP solver replaced by `solver` when given (the
/// `--solver` flag of `sim`, `bench` and `table`).
fn load_scenario(
    path: &std::path::Path,
    solver: Option<tubefleet_agent::scenario::Backend>,
) -> Result<Scenario, CliError> {
    let mut s = Scenario::from_file(path).map_err(|e| CliError::scenario(path, e))?;
    if let Some(solver) = solver {
        s.solver = solver;
    }
    Ok(s)
}

/// A `--solver` value.
fn parse_backend(name: &str) -> Result<tubefleet_agent::scenario::Backend, String> {
    tubefleet_agent::scenario::Backend::from_name(name)
        .ok_or_else(|| format!("unknown QP solver {name:?}: clarabel or ipm"))
}

fn bench_cmd(
    path: &std::path::Path,
    ticks: Option<usize>,
    robots: Option<usize>,
    json: bool,
    threads: Option<NonZeroUsize>,
    solver: Option<tubefleet_agent::scenario::Backend>,
) -> Result<ExitCode, CliError> {
    let s = load_scenario(path, solver)?;
    let r = bench::run(&s, BenchOptions { ticks, robots }, threads)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!("{r}");
    }
    Ok(ExitCode::SUCCESS)
}

fn table_cmd(
    path: &std::path::Path,
    opts: acceptance::TableOptions,
    save_failed: Option<&std::path::Path>,
    solver: Option<tubefleet_agent::scenario::Backend>,
) -> Result<ExitCode, CliError> {
    let s = load_scenario(path, solver)?;
    if let Some(dir) = save_failed {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError(format!("{}: {e}", dir.display()).into()))?;
    }
    eprintln!(
        "fleet table: every row from {} ({} QP solver)",
        path.display(),
        s.solver.name()
    );
    let started = Instant::now();
    let mut write_error = None;
    let rows = acceptance::table(&s, opts, |r| {
        eprintln!(
            "fleet table: {:<30} {} ({:.0} s)",
            r.case,
            if r.passed() { "ok" } else { "FAIL" },
            started.elapsed().as_secs_f64()
        );
        if let (Some(dir), false, None) = (save_failed, r.passed(), &write_error) {
            match save_row(dir, r) {
                Ok(cmd) => eprintln!("fleet table:   rerun: {cmd}"),
                Err(e) => write_error = Some(e),
            }
        }
    })?;
    if let Some(e) = write_error {
        return Err(e);
    }
    print!("{}", acceptance::render(&rows));
    Ok(if rows.iter().all(acceptance::Row::passed) {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}

/// Writes a failed row's scenario into `dir`; returns the `fleet sim` command that reruns it.
fn save_row(dir: &std::path::Path, r: &acceptance::Row) -> Result<String, CliError> {
    let slug: String = r
        .case
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' {
                c
            } else {
                '-'
            }
        })
        .collect();
    let file = dir.join(format!("{slug}.toml"));
    std::fs::write(&file, r.scenario_toml()?)
        .map_err(|e| CliError(format!("{}: {e}", file.display()).into()))?;
    let loss = if r.plan_loss > 0.0 {
        format!(" --plan-loss {}", r.plan_loss)
    } else {
        String::new()
    };
    Ok(format!(
        "fleet sim {} --out out/{slug}{loss}",
        file.display()
    ))
}

fn print_network(n: &NetworkFigures) {
    println!(
        "plan size              min {} B, median {} B, max {} B",
        n.plan_bytes[0], n.plan_bytes[1], n.plan_bytes[2]
    );
    println!(
        "plan latency           median {:.2} ms, p99 {:.2} ms, max {:.2} ms (publish → recorder)",
        n.plan_latency_ms[0], n.plan_latency_ms[1], n.plan_latency_ms[2]
    );
    for (id, l) in &n.neighbour_latency_ms {
        println!(
            "agent {id:>3} plan latency median {:.2} ms, p99 {:.2} ms, max {:.2} ms (neighbours' plans, publish → this agent)",
            l[0], l[1], l[2]
        );
    }
    for a in &n.agents {
        println!(
            "agent {:>3}              CPU {:5.1} % of a core, peak RSS {:.1} MiB",
            a.robot, a.cpu_percent, a.rss_mib
        );
    }
    for (id, c) in &n.counters {
        println!(
            "agent {:>3} dropped      malformed {}, wrong version {}, foreign fleet {}, spoofed {}; late plans {}, lost neighbours {}, fallbacks {}, missing odometry {}, goals taken {}",
            id, c.malformed, c.wrong_version, c.foreign_fleet, c.spoofed, c.late_plans, c.lost_neighbours, c.fallback_ticks, c.missing_odom, c.goals_taken
        );
    }
}

fn finish_run(
    res: &tubefleet_agent::sim::SimResult,
    net: &NetworkFigures,
    out: &std::path::Path,
    strict: bool,
) -> Result<ExitCode, CliError> {
    let written = output::write_all(res, out)?;
    let net_path = out.join("network.json");
    std::fs::write(&net_path, serde_json::to_string_pretty(net)?)?;
    println!("{}", report::table(&written.summary, &written.metrics));
    print_network(net);
    println!("outputs:");
    for f in written.files.iter().chain(std::iter::once(&net_path)) {
        println!("  {}", f.display());
    }
    let ok = written.summary.fleet.all_reached && written.summary.fleet.safe;
    Ok(if strict && !ok {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

fn runtime() -> Result<tokio::runtime::Runtime, CliError> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?)
}

#[allow(clippy::too_many_arguments)]
fn run_cmd(
    foxglove: Option<std::net::SocketAddr>,
    path: &std::path::Path,
    out: &std::path::Path,
    bin_dir: Option<PathBuf>,
    listen: Option<String>,
    quiet: bool,
    strict: bool,
) -> Result<ExitCode, CliError> {
    let s = Scenario::from_file(path).map_err(|e| CliError::scenario(path, e))?;
    let bin_dir = match bin_dir {
        Some(d) => d,
        None => std::env::current_exe()?
            .parent()
            .map(std::path::Path::to_path_buf)
            .unwrap_or_default(),
    };
    std::fs::create_dir_all(out)?;
    eprintln!(
        "fleet run: {} ({}), {} robots as processes over Zenoh, up to {} s ...",
        s.name,
        report::controller_name(s.controller),
        s.robots.len(),
        s.duration
    );
    let opts = RunOptions {
        scenario_path: path.to_path_buf(),
        bin_dir,
        listen,
        out_dir: out.to_path_buf(),
        live: !quiet,
        foxglove,
    };
    let (res, net) = runtime()?.block_on(fleet_run::run(&s, &opts))?;
    finish_run(&res, &net, out, strict)
}

fn record_cmd(
    foxglove: Option<std::net::SocketAddr>,
    path: &std::path::Path,
    out: &std::path::Path,
    quiet: bool,
    zenoh: &ZenohArgs,
) -> Result<ExitCode, CliError> {
    let s = Scenario::from_file(path).map_err(|e| CliError::scenario(path, e))?;
    let zcfg = zenoh::Config::try_from(zenoh)?;
    std::fs::create_dir_all(out)?;
    eprintln!("fleet record: {} for up to {} s ...", s.name, s.duration);
    let (res, net) = runtime()?.block_on(fleet_run::record(&s, zcfg, !quiet, foxglove))?;
    finish_run(&res, &net, out, false)
}

fn main() -> Result<ExitCode, CliError> {
    let cli = Cli::parse();
    init_logging();
    match cli.command {
        Command::Sim {
            scenario,
            out,
            strict,
            live,
            live_view,
            warm_start_every,
            plan_loss,
            threads,
            solver,
        } => sim_cmd(
            &scenario,
            &out,
            strict,
            live_view.foxglove.or_else(|| {
                live.then(|| foxglove_live::parse_addr(foxglove_live::DEFAULT_ADDR).ok())
                    .flatten()
            }),
            SimOptions {
                warm_start_every,
                plan_loss,
                threads,
                ..SimOptions::default()
            },
            solver.name,
        ),
        Command::Bench {
            scenario,
            ticks,
            robots,
            json,
            threads,
            solver,
        } => bench_cmd(&scenario, ticks, robots, json, threads, solver.name),
        Command::Table {
            scenario,
            seeds,
            max_swap,
            random,
            loss,
            threads,
            save_failed,
            solver,
        } => table_cmd(
            &scenario,
            acceptance::TableOptions {
                seeds,
                max_swap,
                random,
                loss,
                threads,
            },
            save_failed.as_deref(),
            solver.name,
        ),
        Command::Run {
            live_view,
            scenario,
            out,
            bin_dir,
            listen,
            quiet,
            strict,
        } => run_cmd(
            live_view.foxglove,
            &scenario,
            &out,
            bin_dir,
            listen,
            quiet,
            strict,
        ),
        Command::Record {
            live_view,
            scenario,
            out,
            quiet,
            zenoh,
        } => record_cmd(live_view.foxglove, &scenario, &out, quiet, &zenoh),
    }
}
