//! Loopback simulator: stands in for the motor controller and the robot body.
//!
//! It runs the [`firmware_bridge`] watchdog and protocol ([`SimFirmware`]), first-order
//! wheel dynamics, encoder quantisation and the disturbed body ([`Body`]: a unicycle for
//! `wheels.kind = "diff"`, a three-wheel omni robot for `"omni3"`), in real time, and
//! speaks the same bytes as firmware:
//! - over a pseudo-terminal ([`spawn_pty`]): the gateway opens the slave path as a serial
//!   device, exactly as on a robot;
//! - over the in-memory CAN bus ([`spawn_can`]) with our CAN mapping, or as one ODrive
//!   axis per wheel speaking CANSimple ([`spawn_odrive`], [`spawn_odrive_axes`]).
//!
//! The true state is published on a [`tokio::sync::watch`] channel ([`Snapshot`]); the
//! `gateway` binary forwards it to Zenoh `truth`.

mod body;
mod firmware;
mod odrive;

pub use body::{Body, Disturbance};
pub use firmware::SimFirmware;
pub use odrive::SimAxis;

use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::path::PathBuf;
use std::time::Duration;

use firmware_bridge::can as fcan;
use firmware_bridge::frame::MAX_FRAME;
use firmware_bridge::FirmwareState;
use tokio::io::unix::AsyncFd;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};

use crate::can::{CanBus, MemPort};
use crate::config::Config;
use crate::kinematics::{Kinematics, WheelVec};

/// What the simulator is doing, published every firmware period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Simulated time since start [s].
    pub time: f64,
    /// True pose [m, m, rad].
    pub pose: [f64; 3],
    /// True wheel speeds [rad/s], one per wheel.
    pub wheel_speeds: WheelVec,
    /// Firmware setpoint [rad/s], one per wheel.
    pub setpoint: WheelVec,
    /// True wheel angles [rad], one per wheel.
    pub wheel_angles: WheelVec,
    /// Firmware state.
    pub state: FirmwareState,
    /// Commands accepted so far.
    pub commands: u64,
    /// Frames the firmware dropped.
    pub rx_dropped: u32,
}

/// A running simulator.
pub struct Loopback {
    /// Latest snapshot.
    pub snapshot: watch::Receiver<Snapshot>,
    /// Serial device path of the pseudo-terminal (None on CAN).
    pub path: Option<PathBuf>,
    task: JoinHandle<()>,
    control: Option<mpsc::UnboundedSender<SimControl>>,
}

/// Operations on a running simulated ODrive.
#[derive(Debug, Clone, Copy)]
enum SimControl {
    Inject { axis: usize, code: u32 },
    OperatorClear { axis: usize },
}

impl Loopback {
    /// Raises ODrive Axis_Error bits `code` on wheel `axis` (0 left, 1 right; omni: 0–2),
    /// which disarms it. False if this simulator is not ODrive axes or has stopped.
    pub fn inject_odrive_error(&self, axis: usize, code: u32) -> bool {
        self.control
            .as_ref()
            .is_some_and(|c| c.send(SimControl::Inject { axis, code }).is_ok())
    }

    /// Clears wheel `axis`'s errors as an operator does on the drive (odrivetool); the
    /// axis stays IDLE. False if this simulator is not ODrive axes or has stopped.
    pub fn operator_clear_odrive(&self, axis: usize) -> bool {
        self.control
            .as_ref()
            .is_some_and(|c| c.send(SimControl::OperatorClear { axis }).is_ok())
    }

    /// Stops the simulator (closes the pseudo-terminal).
    pub fn stop(self) {
        self.task.abort();
    }
}

impl Drop for Loopback {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// The simulated robot of a configuration (true geometry = configured geometry).
pub fn body_of(cfg: &Config) -> Body {
    let lb = &cfg.loopback;
    Body::new(
        Kinematics::new(&cfg.wheels),
        lb.wheel_time_constant,
        cfg.wheels.encoder_resolution(),
        lb.start,
        Disturbance::new(lb.seed, cfg.robot, lb.disturbance),
        lb.dt,
    )
}

/// Largest physics substep [s].
const SUBSTEP: f64 = 0.001;

struct Core {
    body: Body,
    fw: SimFirmware,
    t0: Instant,
    last: Instant,
}

impl Core {
    fn new(cfg: &Config) -> Self {
        let now = Instant::now();
        Self {
            body: body_of(cfg),
            fw: SimFirmware::with_wheels(
                cfg.loopback.firmware_timeout,
                cfg.loopback.max_wheel_speed,
                cfg.wheels.count(),
            ),
            t0: now,
            last: now,
        }
    }

    fn now_us(&self) -> u32 {
        // Firmware clock: wrapping µs since start.
        (self.t0.elapsed().as_micros() & 0xFFFF_FFFF) as u32
    }

    /// Advances physics to now in substeps, re-reading the watchdog each substep.
    fn advance(&mut self) {
        let now = Instant::now();
        let mut left = (now - self.last).as_secs_f64();
        self.last = now;
        let end_us = self.now_us();
        while left > 0.0 {
            let dt = left.min(SUBSTEP);
            let t_us = end_us
                .wrapping_sub((left * 1e6) as u32)
                .wrapping_add((dt * 1e6) as u32);
            let sp = self.fw.setpoint(t_us);
            self.body.step(dt, &sp);
            left -= dt;
        }
    }

    fn snapshot(&mut self) -> Snapshot {
        let now = self.now_us();
        Snapshot {
            time: self.body.time(),
            pose: self.body.pose(),
            wheel_speeds: self.body.wheel_speeds(),
            setpoint: self.fw.setpoint(now),
            wheel_angles: self.body.wheel_angles(),
            state: self.fw.state(),
            commands: self.fw.commands(),
            rx_dropped: self.fw.rx_stats().dropped(),
        }
    }
}

fn io_err(e: nix::Error) -> std::io::Error {
    std::io::Error::from(e)
}

/// Starts the simulator on a new pseudo-terminal; open [`Loopback::path`] as a serial port.
///
/// # Errors
/// The OS error if no pseudo-terminal can be created.
pub fn spawn_pty(cfg: &Config) -> std::io::Result<Loopback> {
    use nix::fcntl::{fcntl, FcntlArg, OFlag};
    use nix::sys::termios;

    let pty = nix::pty::openpty(None, None).map_err(io_err)?;
    // Raw slave: no echo, no line editing, so bytes pass through untouched.
    let mut t = termios::tcgetattr(pty.slave.as_fd()).map_err(io_err)?;
    termios::cfmakeraw(&mut t);
    termios::tcsetattr(pty.slave.as_fd(), termios::SetArg::TCSANOW, &t).map_err(io_err)?;
    let path = nix::unistd::ttyname(pty.slave.as_fd()).map_err(io_err)?;
    let flags = fcntl(pty.master.as_raw_fd(), FcntlArg::F_GETFL).map_err(io_err)?;
    fcntl(
        pty.master.as_raw_fd(),
        FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
    )
    .map_err(io_err)?;
    // `OwnedFd` owns its descriptor, which is what the deprecation is about; the
    // replacement `register` is `unsafe`, which this crate does not use.
    #[allow(deprecated)]
    let master = AsyncFd::new(pty.master)?;
    let mut core = Core::new(cfg);
    let (tx, rx) = watch::channel(core.snapshot());
    let period = Duration::from_secs_f64(cfg.loopback.firmware_period);
    // The slave stays open here so the master never sees a hang-up while the gateway
    // closes and reopens the port.
    let slave = pty.slave;
    let task = tokio::spawn(async move {
        let _slave: OwnedFd = slave;
        run_pty(master, &mut core, period, tx).await;
    });
    Ok(Loopback {
        snapshot: rx,
        path: Some(path),
        task,
        control: None,
    })
}

async fn run_pty(
    master: AsyncFd<OwnedFd>,
    core: &mut Core,
    period: Duration,
    tx: watch::Sender<Snapshot>,
) {
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut buf = [0u8; 512];
    loop {
        tokio::select! {
            r = master.readable() => {
                let Ok(mut guard) = r else { return };
                loop {
                    match guard.try_io(|fd| nix::unistd::read(fd.as_raw_fd(), &mut buf).map_err(io_err)) {
                        Ok(Ok(0)) => break,
                        Ok(Ok(n)) => {
                            core.advance();
                            let now = core.now_us();
                            core.fw.on_bytes(now, &buf[..n]);
                        }
                        // EIO: no slave open at the moment; wait for the next tick.
                        Ok(Err(_)) => { tokio::time::sleep(Duration::from_millis(5)).await; break }
                        Err(_would_block) => break,
                    }
                }
            }
            _ = tick.tick() => {
                core.advance();
                let now = core.now_us();
                let (enc, status) = core.fw.reports(now, &core.body.encoder_counts());
                let mut out = [0u8; MAX_FRAME];
                for m in std::iter::once(enc).chain(status) {
                    let n = SimFirmware::frame(&m, &mut out);
                    // Nobody reading (buffer full) loses the frame, as a UART would.
                    let _ = nix::unistd::write(master.get_ref(), &out[..n]);
                }
                let _ = tx.send(core.snapshot());
            }
        }
    }
}

/// Starts the simulator on an in-memory CAN bus port, as firmware node `node` with our
/// CAN mapping.
pub fn spawn_can(cfg: &Config, mut port: MemPort, node: u8) -> Loopback {
    let mut core = Core::new(cfg);
    let (tx, rx) = watch::channel(core.snapshot());
    let period = Duration::from_secs_f64(cfg.loopback.firmware_period);
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
        loop {
            tokio::select! {
                f = port.recv() => {
                    let Ok(f) = f else { return };
                    core.advance();
                    if let Ok(Some(msg)) = fcan::decode_to_firmware(node, &f) {
                        let now = core.now_us();
                        core.fw.on_message(now, msg);
                    }
                }
                _ = tick.tick() => {
                    core.advance();
                    let now = core.now_us();
                    let (enc, status) = core.fw.reports(now, &core.body.encoder_counts());
                    for m in std::iter::once(enc).chain(status) {
                        let mut frames = [fcan::CanFrame::default(); fcan::MAX_FRAMES];
                        if let Ok(n) = fcan::encode_from_firmware(node, &m, &mut frames) {
                            for f in &frames[..n] {
                                let _ = port.send(f).await;
                            }
                        }
                    }
                    let _ = tx.send(core.snapshot());
                }
            }
        }
    });
    Loopback {
        snapshot: rx,
        path: None,
        task,
        control: None,
    }
}

/// Starts two simulated ODrive axes (left, right: node id, ±1 mounting sign) on an
/// in-memory CAN bus port.
pub fn spawn_odrive(cfg: &Config, port: MemPort, left: (u8, i8), right: (u8, i8)) -> Loopback {
    spawn_odrive_axes(cfg, port, &[left, right])
}

/// Starts one simulated ODrive axis per wheel (node id, ±1 mounting sign; in wheel order,
/// as many as the configuration has wheels) on an in-memory CAN bus port. An omni robot's
/// axes have sign 1: its wheel signs are `wheels.directions`, in the kinematics.
pub fn spawn_odrive_axes(cfg: &Config, mut port: MemPort, wheels: &[(u8, i8)]) -> Loopback {
    let mut core = Core::new(cfg);
    let timeout = cfg.loopback.firmware_timeout;
    let counts = f64::from(cfg.wheels.encoder_resolution());
    let n = cfg.wheels.count();
    let mut axes: Vec<SimAxis> = wheels
        .iter()
        .take(n)
        .map(|&(node, dir)| SimAxis::new(node, f64::from(dir), timeout))
        .collect();
    let mut snap = core.snapshot();
    snap.state = FirmwareState::Idle;
    let (tx, rx) = watch::channel(snap);
    let period = Duration::from_secs_f64(cfg.loopback.firmware_period);
    let (control_tx, mut control) = mpsc::unbounded_channel();
    let planned_fault = cfg.loopback.odrive_fault;
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let mut ticks: u64 = 0;
        let mut sp = WheelVec::zeros(n);
        let mut planned = planned_fault;
        loop {
            tokio::select! {
                f = port.recv() => {
                    let Ok(f) = f else { return };
                    advance_with(&mut core, &sp);
                    let now = core.t0.elapsed().as_secs_f64();
                    for a in &mut axes {
                        a.on_frame(now, &f);
                    }
                }
                Some(c) = control.recv() => {
                    advance_with(&mut core, &sp);
                    match c {
                        SimControl::Inject { axis, code } => {
                            if let Some(a) = axes.get_mut(axis) { a.inject(code) }
                        }
                        SimControl::OperatorClear { axis } => {
                            if let Some(a) = axes.get_mut(axis) { a.operator_clear() }
                        }
                    }
                    // The drive stops driving the wheel at once.
                    let now = core.t0.elapsed().as_secs_f64();
                    sp = setpoints(&mut axes, now, n);
                }
                _ = tick.tick() => {
                    advance_with(&mut core, &sp);
                    let now = core.t0.elapsed().as_secs_f64();
                    if let Some(f) = planned.filter(|f| now >= f.after) {
                        planned = None;
                        if let Some(a) = axes.get_mut(usize::from(f.axis)) {
                            tracing::warn!(axis = f.axis, "loopback ODrive: raising Axis_Error {:#010x} (configured)", f.code);
                            a.inject(f.code);
                        }
                    }
                    sp = setpoints(&mut axes, now, n);
                    ticks += 1;
                    let ang = core.body.wheel_angles();
                    let spd = core.body.wheel_speeds();
                    for (i, a) in axes.iter().enumerate() {
                        if let Some(f) = a.estimates(ang[i], spd[i], counts) {
                            let _ = port.send(&f).await;
                        }
                        if ticks % 10 == 0 {
                            if let Some(f) = a.heartbeat() {
                                let _ = port.send(&f).await;
                            }
                        }
                    }
                    let running = axes.iter().all(SimAxis::closed_loop);
                    let _ = tx.send(Snapshot {
                        time: core.body.time(),
                        pose: core.body.pose(),
                        wheel_speeds: spd,
                        setpoint: sp,
                        wheel_angles: ang,
                        state: if running { FirmwareState::Running } else { FirmwareState::WatchdogStop },
                        commands: 0,
                        rx_dropped: 0,
                    });
                }
            }
        }
    });
    Loopback {
        snapshot: rx,
        path: None,
        task,
        control: Some(control_tx),
    }
}

/// The axes' setpoints now, one per wheel (a wheel without an axis stands still).
fn setpoints(axes: &mut [SimAxis], now: f64, n: usize) -> WheelVec {
    let mut sp = [0.0; 3];
    for (s, a) in sp.iter_mut().zip(axes.iter_mut()) {
        *s = a.setpoint(now);
    }
    WheelVec::from_slice(&sp[..n]).unwrap_or(WheelVec::zeros(n))
}

/// Advances physics to now with fixed setpoints (the ODrive axes are polled per tick).
fn advance_with(core: &mut Core, sp: &[f64]) {
    let now = Instant::now();
    let mut left = (now - core.last).as_secs_f64();
    core.last = now;
    while left > 0.0 {
        let dt = left.min(SUBSTEP);
        core.body.step(dt, sp);
        left -= dt;
    }
}
