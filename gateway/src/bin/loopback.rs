//! `loopback`: the loopback simulator on its own. Creates a pseudo-terminal, prints its
//! path on stdout (one line), and publishes the true pose on Zenoh `truth` until Ctrl-C,
//! `[loopback] truth_rate` times a second (default 50).
//! Point a `gateway --port PATH` at it.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use tubefleet_gateway::cli::{self, BoxError};
use tubefleet_gateway::zenoh_io::{self, ZenohArgs};
use tubefleet_gateway::{loopback, Config};

/// tubefleet loopback simulator (motor controller + robot body on a pseudo-terminal).
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Gateway configuration (TOML): wheels, robot id and the `[loopback]` section.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Also create a symbolic link to the pseudo-terminal here (replaced if it exists).
    #[arg(long, value_name = "PATH")]
    link: Option<PathBuf>,
    /// Robot id (overrides `robot` in the configuration).
    #[arg(long)]
    robot: Option<u32>,
    /// Fleet name (overrides `fleet` in the configuration).
    #[arg(long)]
    fleet: Option<String>,
    /// Scenario file: the loopback's disturbance, seed, period and this robot's start pose
    /// (odometry then starts there too).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[tokio::main]
async fn main() -> Result<(), BoxError> {
    cli::init_logging();
    let args = Args::parse();
    let mut cfg = Config::load(&args.config)?;
    if let Some(f) = args.fleet {
        cfg.fleet = f;
    }
    if let Some(r) = args.robot {
        cfg.robot = r;
    }
    if let Some(s) = &args.scenario {
        cli::apply_scenario(&mut cfg, s)?;
    }
    let session = zenoh_io::open(&args.zenoh).await?;
    let sim = loopback::spawn_pty(&cfg)?;
    let path = sim.path.clone().ok_or("no pseudo-terminal")?;
    if let Some(link) = &args.link {
        let _ = std::fs::remove_file(link);
        std::os::unix::fs::symlink(&path, link)?;
    }
    println!("{}", path.display());
    let truth = zenoh_io::publish_truth(
        &session,
        &cfg.fleet,
        cfg.robot,
        sim.snapshot.clone(),
        Duration::from_secs_f64(1.0 / cfg.loopback.truth_rate),
    );
    tokio::select! {
        r = truth => r?,
        r = cli::shutdown_signal() => r?,
    }
    if let Some(link) = &args.link {
        let _ = std::fs::remove_file(link);
    }
    drop(sim);
    Ok(())
}
