//! tubefleet's fleet tools around the controller (the `tubefleet-mpc` crate): the
//! scenario file, the lock-step fleet simulator, the networked node and the outputs.
//!
//! The simulator is pure: no I/O, no clock, no network; the simulator, the networked
//! `agent`, the benchmarks and the tests all call the same `tubefleet_mpc::Controller`
//! code. Dependencies point one way: [`sim`] and [`node`] use [`scenario`],
//! [`realtime`] and [`neighbours`]; [`bench`] and the output writers use [`sim`]; no
//! module imports the networked node but the binaries and [`fleet_run`]. The adapters
//! are [`node`] (one robot as a Zenoh node), [`fleet_run`] (the fleet as processes on
//! one machine), [`zconf`] (Zenoh options), [`foxglove_live`] (the live view for Foxglove); the output writers are [`output`],
//! [`trace`], [`summary`], [`plots`], [`report`].
//!
//! Feature `fleet-tools` (default) builds the workstation side: [`fleet_run`], [`bench`],
//! [`acceptance`], the output writers but [`trace`], and the live view. Without it the
//! crate is what a robot's `agent` binary needs: [`node`] and what it uses.
#![warn(missing_docs)]

#[cfg(feature = "fleet-tools")]
pub mod acceptance;
#[cfg(feature = "fleet-tools")]
pub mod bench;
pub mod disturbance;
#[cfg(feature = "fleet-tools")]
pub mod fleet_run;
#[cfg(feature = "fleet-tools")]
pub mod foxglove_live;
#[cfg(feature = "fleet-tools")]
pub mod mcap_out;
pub mod metrics;
pub mod neighbours;
pub mod node;
#[cfg(feature = "fleet-tools")]
pub mod output;
#[cfg(feature = "fleet-tools")]
pub mod plots;
pub mod realtime;
#[cfg(feature = "fleet-tools")]
pub mod report;
pub mod scenario;
pub mod sim;
#[cfg(feature = "fleet-tools")]
pub mod summary;
pub mod trace;
pub mod zconf;
