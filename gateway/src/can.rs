//! CAN transports: a [`CanBus`] trait with a SocketCAN implementation ([`SocketCanBus`])
//! and an in-memory bus for tests and the loopback simulator ([`MemBus`]); on top of it
//! [`CanTransport`] speaks our protocol (two or three wheels) or ODrive CANSimple (one
//! axis per wheel, two or three axes).

use std::future::Future;
use std::time::Instant;

use firmware_bridge::can::{self as fcan, CanFrame, FirmwareDecoder};
use firmware_bridge::odrive::{self, FromOdrive};
use firmware_bridge::{GatewayToFirmware, WheelCommand, WheelCommand3};
use tokio::sync::broadcast;

use crate::config::CanProtocol;
use crate::kinematics::WheelVec;
use crate::motor_faults::{AxisAction, AxisFault, OdriveAxes};
use crate::transport::{Feedback, FeedbackDecoder, Transport};

/// CAN errors.
#[derive(Debug, thiserror::Error)]
pub enum CanBusError {
    /// Socket I/O.
    #[error("CAN socket: {0}")]
    Io(#[from] std::io::Error),
    /// The in-memory bus has no other end any more.
    #[error("in-memory CAN bus closed")]
    Closed,
    /// A node id or frame the mapping cannot express.
    #[error("CAN mapping: {0:?}")]
    Mapping(fcan::CanError),
}

/// A CAN bus port: send and receive classic frames.
pub trait CanBus: Send {
    /// Sends one frame.
    fn send(&mut self, f: &CanFrame) -> impl Future<Output = Result<(), CanBusError>> + Send;
    /// Receives the next frame sent by someone else (cancel-safe).
    fn recv(&mut self) -> impl Future<Output = Result<CanFrame, CanBusError>> + Send;
}

/// SocketCAN (Linux). Compiled everywhere; opening needs a real or vcan interface.
pub struct SocketCanBus {
    sock: socketcan::tokio::CanSocket,
}

impl SocketCanBus {
    /// Opens interface `ifname` (e.g. `can0`).
    ///
    /// # Errors
    /// The socket error (no such interface, no CAN support in the kernel).
    pub fn open(ifname: &str) -> Result<Self, CanBusError> {
        Ok(Self {
            sock: socketcan::tokio::CanSocket::open(ifname)?,
        })
    }
}

impl CanBus for SocketCanBus {
    async fn send(&mut self, f: &CanFrame) -> Result<(), CanBusError> {
        use socketcan::EmbeddedFrame;
        let id = socketcan::StandardId::new(f.id())
            .ok_or(CanBusError::Mapping(fcan::CanError::BadNode))?;
        let frame = socketcan::CanFrame::new(id, f.data())
            .ok_or(CanBusError::Mapping(fcan::CanError::BadLength))?;
        self.sock.write_frame(frame).await?;
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, CanBusError> {
        use socketcan::EmbeddedFrame;
        loop {
            let f = self.sock.read_frame().await?;
            // Only standard-id data frames are ours; skip extended, remote and error frames.
            if f.is_remote_frame() || f.is_extended() || matches!(f, socketcan::CanFrame::Error(_))
            {
                continue;
            }
            let socketcan::Id::Standard(id) = f.id() else {
                continue;
            };
            if let Some(ours) = CanFrame::new(id.as_raw(), f.data()) {
                return Ok(ours);
            }
        }
    }
}

/// An in-memory CAN bus: every frame a port sends reaches every other port.
#[derive(Debug, Clone)]
pub struct MemBus {
    tx: broadcast::Sender<(u64, CanFrame)>,
}

impl Default for MemBus {
    fn default() -> Self {
        Self::new()
    }
}

impl MemBus {
    /// A new, empty bus.
    pub fn new() -> Self {
        Self {
            tx: broadcast::channel(1024).0,
        }
    }

    /// A new port on the bus.
    pub fn port(&self) -> MemPort {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
        MemPort {
            id: NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            tx: self.tx.clone(),
            rx: self.tx.subscribe(),
            lagged: 0,
        }
    }
}

/// One node's port on a [`MemBus`].
#[derive(Debug)]
pub struct MemPort {
    id: u64,
    tx: broadcast::Sender<(u64, CanFrame)>,
    rx: broadcast::Receiver<(u64, CanFrame)>,
    lagged: u64,
}

impl MemPort {
    /// Frames this port missed because it read too slowly.
    pub fn lagged(&self) -> u64 {
        self.lagged
    }
}

impl CanBus for MemPort {
    async fn send(&mut self, f: &CanFrame) -> Result<(), CanBusError> {
        // No receivers is not an error on a real bus either (the frame is just not acked).
        let _ = self.tx.send((self.id, *f));
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, CanBusError> {
        loop {
            match self.rx.recv().await {
                Ok((from, f)) if from != self.id => return Ok(f),
                Ok(_) => {}
                Err(broadcast::error::RecvError::Lagged(n)) => self.lagged += n,
                Err(broadcast::error::RecvError::Closed) => return Err(CanBusError::Closed),
            }
        }
    }
}

enum Proto {
    Ours {
        node: u8,
        decoder: FirmwareDecoder,
        feedback: FeedbackDecoder,
    },
    Odrive {
        axes: OdriveAxes,
        /// Node id and ±1 sign of each wheel's axis, in wheel order.
        wheels: Vec<(u8, f64)>,
        /// Angle [rad] each axis reported since the last wheel sample.
        angles: Vec<Option<f64>>,
        pending: Option<AxisFault>,
        warned_silent: bool,
    },
}

/// Wheel commands and feedback over a [`CanBus`].
pub struct CanTransport<B> {
    bus: B,
    proto: Proto,
    seq: u16,
    dropped: u64,
    epoch: Instant,
}

impl<B: CanBus> CanTransport<B> {
    /// A transport speaking `protocol` on `bus` for a two-wheel robot (three axes for
    /// [`CanProtocol::Odrive3`]); `counts_per_rev` is used by our protocol.
    pub fn new(bus: B, protocol: CanProtocol, counts_per_rev: u32) -> Self {
        Self::with_wheels(bus, protocol, counts_per_rev, 2)
    }

    /// A transport for a robot with `wheels` wheels (2 or 3): with our protocol, a
    /// three-wheel robot's encoder reports are paired as three frames
    /// ([`FirmwareDecoder::three_wheels`]). The ODrive protocols fix the count themselves.
    pub fn with_wheels(bus: B, protocol: CanProtocol, counts_per_rev: u32, wheels: usize) -> Self {
        let odrive = |wheels: Vec<(u8, f64)>| Proto::Odrive {
            axes: OdriveAxes::with_nodes(&wheels.iter().map(|w| w.0).collect::<Vec<_>>()),
            angles: vec![None; wheels.len()],
            wheels,
            pending: None,
            warned_silent: false,
        };
        let proto = match protocol {
            CanProtocol::Tubefleet { node } => Proto::Ours {
                node,
                decoder: if wheels == 3 {
                    FirmwareDecoder::three_wheels(node)
                } else {
                    FirmwareDecoder::new(node)
                },
                feedback: FeedbackDecoder::new(counts_per_rev),
            },
            CanProtocol::Odrive {
                left_node,
                right_node,
                left_direction,
                right_direction,
            } => odrive(vec![
                (left_node, f64::from(left_direction)),
                (right_node, f64::from(right_direction)),
            ]),
            // The signs of an omni robot's wheels are `wheels.directions`, applied by the
            // kinematics before the transport.
            CanProtocol::Odrive3 { nodes } => odrive(nodes.iter().map(|&n| (n, 1.0)).collect()),
        };
        Self {
            bus,
            proto,
            seq: 0,
            dropped: 0,
            epoch: Instant::now(),
        }
    }
}

impl<B: CanBus> Transport for CanTransport<B> {
    type Error = CanBusError;

    async fn send(&mut self, wheels: WheelVec) -> Result<(), CanBusError> {
        match &mut self.proto {
            Proto::Ours { node, .. } => {
                self.seq = self.seq.wrapping_add(1);
                let msg = match *wheels {
                    [a, b, c] => GatewayToFirmware::Command3(WheelCommand3 {
                        seq: self.seq,
                        wheels: [a as f32, b as f32, c as f32],
                    }),
                    _ => GatewayToFirmware::Command(WheelCommand {
                        seq: self.seq,
                        left: wheels.first().copied().unwrap_or(0.0) as f32,
                        right: wheels.get(1).copied().unwrap_or(0.0) as f32,
                    }),
                };
                let f = fcan::encode_to_firmware(*node, &msg).map_err(CanBusError::Mapping)?;
                self.bus.send(&f).await
            }
            Proto::Odrive {
                axes,
                wheels: axis_of,
                warned_silent,
                ..
            } => {
                let now = self.epoch.elapsed().as_secs_f64();
                // Clear_Errors only for a clearable error, arming only after a heartbeat
                // (see `crate::motor_faults`).
                for a in axes.actions(now) {
                    let f = match a {
                        AxisAction::ClearErrors(n) => odrive::clear_errors(n),
                        AxisAction::Arm(n) => {
                            odrive::set_axis_state(n, odrive::axis_state::CLOSED_LOOP_CONTROL)
                        }
                    }
                    .map_err(CanBusError::Mapping)?;
                    self.bus.send(&f).await?;
                }
                if !*warned_silent && now > 2.0 && axes.silent().next().is_some() {
                    *warned_silent = true;
                    let silent: Vec<u8> = axes.silent().collect();
                    tracing::warn!(
                        ?silent,
                        "no heartbeat from ODrive node(s) after {now:.1} s: not arming them \
                         (enable the CANSimple heartbeat)"
                    );
                }
                // Zero on every axis unless all are known good: one wheel down stops the
                // robot. A setpoint vector of the wrong length (never from our core) is zero.
                let drive = axes.drive_ok() && wheels.len() == axis_of.len();
                let to_turns = |w: f64, dir: f64| (w * dir / std::f64::consts::TAU) as f32;
                for (i, &(node, dir)) in axis_of.iter().enumerate() {
                    let w = if drive { wheels[i] } else { 0.0 };
                    let f = odrive::set_input_vel(node, to_turns(w, dir), 0.0)
                        .map_err(CanBusError::Mapping)?;
                    self.bus.send(&f).await?;
                }
                Ok(())
            }
        }
    }

    async fn recv(&mut self) -> Result<Feedback, CanBusError> {
        if let Proto::Odrive { pending, .. } = &mut self.proto {
            if let Some(fault) = pending.take() {
                return Ok(Feedback::MotorFault(fault));
            }
        }
        loop {
            let f = self.bus.recv().await?;
            match &mut self.proto {
                Proto::Ours {
                    decoder, feedback, ..
                } => match decoder.decode(&f) {
                    Ok(Some(msg)) => return Ok(feedback.feed(msg)),
                    Ok(None) => {}
                    Err(e) => {
                        self.dropped += 1;
                        tracing::debug!(id = f.id(), "dropped CAN frame: {e:?}");
                    }
                },
                Proto::Odrive {
                    axes,
                    wheels,
                    angles,
                    pending,
                    ..
                } => {
                    for (i, (&(node, dir), slot)) in
                        wheels.iter().zip(angles.iter_mut()).enumerate()
                    {
                        match odrive::decode_from_odrive(node, &f) {
                            Ok(Some(FromOdrive::Encoder(e))) => {
                                *slot = Some(f64::from(e.pos) * dir * std::f64::consts::TAU);
                            }
                            Ok(Some(FromOdrive::Heartbeat(h))) => {
                                // The fault change (if any) is the next feedback.
                                *pending = axes.on_heartbeat(i, h);
                                return Ok(Feedback::Odrive { node, heartbeat: h });
                            }
                            Ok(None) => {}
                            Err(e) => {
                                self.dropped += 1;
                                tracing::debug!(id = f.id(), "dropped CAN frame: {e:?}");
                            }
                        }
                    }
                    // A wheel sample once every axis reported since the last one.
                    if angles.iter().all(Option::is_some) {
                        let a: Vec<f64> = angles.iter_mut().filter_map(Option::take).collect();
                        if let Some(angles) = WheelVec::from_slice(&a) {
                            return Ok(Feedback::Wheels {
                                angles,
                                time: self.epoch.elapsed().as_secs_f64(),
                            });
                        }
                    }
                }
            }
        }
    }

    fn dropped(&self) -> u64 {
        self.dropped
    }
}
