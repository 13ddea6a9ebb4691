//! tubefleet gateway: the agent's (v, ω) → wheel speeds → motor frames over serial or CAN,
//! encoder feedback → odometry; and the loopback simulator that stands in for motor
//! controller and robot body. Differential-drive robots (two wheels) and three-wheel
//! omnidirectional ones (`[wheels] kind = "omni3"`, which also take a lateral velocity
//! `vy`, [`tubefleet_proto::OmniCmd`]).
//!
//! - [`config`]: validated TOML configuration.
//! - [`kinematics`], [`odometry`]: `diff_drive_controller`-style kinematics, limits and
//!   exact-arc odometry; the three-wheel omni mapping and its inverse.
//! - [`control`]: the pure gateway core (command timeout, limiting, odometry, holds), clock
//!   passed in; [`estop`]: the fleet e-stop latch.
//! - [`transport`] with [`serial`] and [`can`]: one trait, several links;
//!   [`motor_faults`]: ODrive fault classes, arming, and zero while an axis is down.
//! - [`run`]: the async loop; [`zenoh_io`]: the Zenoh side; [`loopback`]: the simulator.
//!
//! # Stops an operator should know
//!
//! Four things command zero wheel speed, at once and bypassing the acceleration limits:
//! no fresh `cmd` for `timing.command_timeout`; the firmware's own watchdog (gateway gone);
//! the **fleet e-stop**; a **motor fault**.
//!
//! **Fleet e-stop** (`tubefleet/<fleet>/estop`, [`tubefleet_proto::Estop`]; send it with the
//! `estop` binary: `estop --fleet demo engage --repeat-ms 1000`, later
//! `estop --fleet demo release`). Every gateway of the fleet commands zero as soon as the
//! engage arrives (measured over loopback Zenoh: ~5 ms from publish to a zero setpoint at
//! the motor controller; the wheels then spin down with their own time constant) and holds
//! it while commands keep coming, until a release with a newer sequence. A payload on the
//! key that does not decode also engages. A gateway started after the engage only learns of
//! it from a re-publish, hence `--repeat-ms`. Details: [`estop`].
//!
//! **Motor faults** (ODrive over CAN; published as [`tubefleet_proto::MotorFault`] on
//! `tubefleet/<fleet>/<robot>/fault` when they appear, change and clear). Every wheel goes
//! to zero whichever axis faulted. The gateway clears only what its own command stream
//! caused — `WATCHDOG_TIMER_EXPIRED`, `MISSING_INPUT` (and the transient `INITIALIZING`) —
//! and drives again once the axis heartbeats closed-loop control. Every other error
//! (driver, over-current, voltage, temperature, spin-out, configuration, calibration, an
//! ODrive-side e-stop, unknown bits) is **latched**: the gateway never sends Clear_Errors
//! for it and keeps the robot stopped for the rest of its run, even if the error later
//! disappears. To recover: fix the cause, clear the error on the ODrive itself
//! (odrivetool `odrv0.clear_errors()`, or a power cycle), then restart the gateway; a
//! gateway that starts on an axis still reporting a latched error stays stopped. The
//! gateway needs the ODrive's CANSimple heartbeat (default 100 ms): it arms an axis only
//! after a heartbeat, and sees a fault at the next one. Table and argument:
//! [`motor_faults`], [`firmware_bridge::odrive::classify`]. Rehearse with the loopback:
//! `[loopback] odrive_fault = { axis = 1, code = 0x20, after = 2.0 }`.
#![warn(missing_docs)]

pub mod can;
pub mod cli;
pub mod config;
pub mod control;
pub mod estop;
pub mod kinematics;
pub mod loopback;
pub mod motor_faults;
pub mod odometry;
pub mod run;
pub mod serial;
pub mod transport;
pub mod zenoh_io;

pub use config::{Config, ConfigError};
