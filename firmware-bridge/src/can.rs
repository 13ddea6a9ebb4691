//! Our messages on classic CAN (11-bit identifiers, at most 8 data bytes).
//!
//! Identifier = `node << 5 | message id`, the same split as ODrive CANSimple (node 0–63,
//! message 0–31), so our nodes and ODrive axes can share a bus if node ids differ.
//! All integers little endian. Lower ids win arbitration, so the command has the lowest.
//!
//! | id   | direction | name          | bytes                                                        |
//! |------|-----------|---------------|--------------------------------------------------------------|
//! | 0x01 | gw → fw   | Command       | seq u16 · left i24 · right i24 (wheel speed, 1 mrad/s units) |
//! | 0x02 | fw → gw   | EncoderStamp  | seq u16 · 0 u16 · time_us u32                                |
//! | 0x03 | fw → gw   | EncoderCounts | left i32 · right i32                                         |
//! | 0x04 | fw → gw   | Status        | state u8 · 0 u8 · faults u16 · last_seq u16 · missed u16     |
//! | 0x05 | fw → gw   | Heartbeat     | version u8 · 0 0 0 · uptime_ms u32                           |
//! | 0x06 | gw → fw   | Heartbeat     | version u8 · 0 0 0 · uptime_ms u32                           |
//! | 0x07 | gw → fw   | ClearFaults   | (empty)                                                      |
//! | 0x08 | gw → fw   | Command3      | seq u16 · w0 i16 · w1 i16 · w2 i16 (wheel speed, 10 mrad/s units) |
//! | 0x09 | fw → gw   | EncoderCounts3 | w2 i32 · 0 u32 (wheel 2; wheels 0 and 1 in EncoderCounts)   |
//!
//! An encoder report does not fit in 8 bytes, so it is two frames: the stamp, then the
//! counts (the stamp's lower id also sends it first). [`FirmwareDecoder`] pairs them; counts
//! without a preceding stamp are dropped and counted. Speeds are quantised to 1 mrad/s and
//! saturate at ±8388.607 rad/s.
//!
//! **Three wheels** (omnidirectional robots; ids 0x08 and 0x09, appended after the
//! two-wheel ones). A three-wheel command must fit one frame, so that a command is applied
//! whole or not at all: the sequence number and three 16-bit speeds in units of
//! 10 mrad/s, saturating at ±327.67 rad/s (≈ 3100 rpm at the wheel; 0.3 mm/s of rim speed
//! on a 30 mm wheel per unit). A three-wheel encoder report is three frames: the stamp
//! (0x02) and counts (0x03, wheels 0 and 1) of the two-wheel report, then EncoderCounts3
//! (0x09) with wheel 2; a decoder made with [`FirmwareDecoder::three_wheels`] pairs the
//! three and drops (and counts) counts that arrive without what must precede them. A
//! two-wheel decoder ignores 0x09, and firmware built before 0x08 ignores it too, so its
//! watchdog stops the wheels.

use crate::firmware_to_gateway::{
    EncoderReport, EncoderReport3, Faults, FirmwareState, FirmwareToGateway, Status,
};
use crate::gateway_to_firmware::{GatewayToFirmware, Heartbeat, WheelCommand, WheelCommand3};
use crate::PROTOCOL_VERSION;

/// A classic CAN data frame with a standard (11-bit) identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A frame, or `None` if `id` is not 11-bit or `data` exceeds 8 bytes.
    pub fn new(id: u16, data: &[u8]) -> Option<Self> {
        if id > 0x7FF || data.len() > 8 {
            return None;
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Some(Self {
            id,
            len: data.len() as u8,
            data: d,
        })
    }

    fn full(id: u16, data: [u8; 8]) -> Self {
        Self { id, len: 8, data }
    }

    /// The 11-bit identifier.
    pub const fn id(&self) -> u16 {
        self.id
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

/// CAN mapping errors.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CanError {
    /// Node id above 63.
    BadNode,
    /// A known message id with the wrong length.
    BadLength,
    /// A field holds a value outside its range (e.g. unknown state code).
    BadValue,
    /// Heartbeat of another protocol version.
    Version,
    /// Encoder counts without a stamp before them.
    Orphan,
    /// The output holds fewer frames than the message needs ([`MAX_FRAMES`] always
    /// suffices).
    BufferTooSmall,
}

/// Most frames one message takes (a three-wheel encoder report).
pub const MAX_FRAMES: usize = 3;

/// Message ids (low 5 bits of the identifier).
pub mod msg_id {
    /// gw → fw wheel command.
    pub const COMMAND: u8 = 0x01;
    /// fw → gw encoder seq and time.
    pub const ENCODER_STAMP: u8 = 0x02;
    /// fw → gw encoder counts.
    pub const ENCODER_COUNTS: u8 = 0x03;
    /// fw → gw status.
    pub const STATUS: u8 = 0x04;
    /// fw → gw heartbeat.
    pub const FW_HEARTBEAT: u8 = 0x05;
    /// gw → fw heartbeat.
    pub const GW_HEARTBEAT: u8 = 0x06;
    /// gw → fw clear faults.
    pub const CLEAR_FAULTS: u8 = 0x07;
    /// gw → fw three-wheel command.
    pub const COMMAND3: u8 = 0x08;
    /// fw → gw encoder count of wheel 2 (three-wheel report).
    pub const ENCODER_COUNTS3: u8 = 0x09;
}

/// `node << 5 | cmd`.
pub fn can_id(node: u8, cmd: u8) -> Result<u16, CanError> {
    if node > 0x3F {
        return Err(CanError::BadNode);
    }
    Ok((u16::from(node) << 5) | u16::from(cmd & 0x1F))
}

/// Splits an identifier into (node, message id).
pub const fn split_id(id: u16) -> (u8, u8) {
    (((id >> 5) & 0x3F) as u8, (id & 0x1F) as u8)
}

const SPEED_SCALE: f32 = 1000.0;
const I24_MAX: i32 = (1 << 23) - 1;

fn speed_to_i24(x: f32) -> [u8; 3] {
    let q = if x.is_finite() {
        let s = x * SPEED_SCALE;
        // Round half away from zero without libm.
        let r = if s >= 0.0 { s + 0.5 } else { s - 0.5 };
        (r as i32).clamp(-I24_MAX, I24_MAX)
    } else {
        0
    };
    let b = q.to_le_bytes();
    [b[0], b[1], b[2]]
}

fn i24_to_speed(b: [u8; 3]) -> f32 {
    let ext = if b[2] & 0x80 != 0 { 0xFF } else { 0 };
    i32::from_le_bytes([b[0], b[1], b[2], ext]) as f32 / SPEED_SCALE
}

const SPEED3_SCALE: f32 = 100.0;

fn speed_to_i16(x: f32) -> [u8; 2] {
    let q = if x.is_finite() {
        let s = x * SPEED3_SCALE;
        let r = if s >= 0.0 { s + 0.5 } else { s - 0.5 };
        (r as i32).clamp(-i32::from(i16::MAX), i32::from(i16::MAX)) as i16
    } else {
        0
    };
    q.to_le_bytes()
}

fn i16_to_speed(b: [u8; 2]) -> f32 {
    f32::from(i16::from_le_bytes(b)) / SPEED3_SCALE
}

fn heartbeat_bytes(h: &Heartbeat) -> [u8; 8] {
    let u = h.uptime_ms.to_le_bytes();
    [PROTOCOL_VERSION, 0, 0, 0, u[0], u[1], u[2], u[3]]
}

fn heartbeat_from(d: &[u8]) -> Result<Heartbeat, CanError> {
    if d.len() != 8 {
        return Err(CanError::BadLength);
    }
    if d[0] != PROTOCOL_VERSION {
        return Err(CanError::Version);
    }
    Ok(Heartbeat {
        uptime_ms: u32::from_le_bytes([d[4], d[5], d[6], d[7]]),
    })
}

/// Encodes a gateway message for `node`.
///
/// # Errors
/// [`CanError::BadNode`] if `node > 63`.
pub fn encode_to_firmware(node: u8, msg: &GatewayToFirmware) -> Result<CanFrame, CanError> {
    Ok(match msg {
        GatewayToFirmware::Command(c) => {
            let s = c.seq.to_le_bytes();
            let l = speed_to_i24(c.left);
            let r = speed_to_i24(c.right);
            CanFrame::full(
                can_id(node, msg_id::COMMAND)?,
                [s[0], s[1], l[0], l[1], l[2], r[0], r[1], r[2]],
            )
        }
        GatewayToFirmware::Heartbeat(h) => {
            CanFrame::full(can_id(node, msg_id::GW_HEARTBEAT)?, heartbeat_bytes(h))
        }
        GatewayToFirmware::ClearFaults => CanFrame {
            id: can_id(node, msg_id::CLEAR_FAULTS)?,
            len: 0,
            data: [0; 8],
        },
        GatewayToFirmware::Command3(c) => {
            let s = c.seq.to_le_bytes();
            let [a, b, d] = c.wheels.map(speed_to_i16);
            CanFrame::full(
                can_id(node, msg_id::COMMAND3)?,
                [s[0], s[1], a[0], a[1], b[0], b[1], d[0], d[1]],
            )
        }
    })
}

/// Decodes a frame addressed to firmware `node`; `Ok(None)` for frames of other nodes or
/// of the other direction.
///
/// # Errors
/// A [`CanError`] if the frame is ours but malformed.
pub fn decode_to_firmware(node: u8, f: &CanFrame) -> Result<Option<GatewayToFirmware>, CanError> {
    let (n, cmd) = split_id(f.id);
    if n != node {
        return Ok(None);
    }
    let d = f.data();
    Ok(Some(match cmd {
        msg_id::COMMAND => {
            if d.len() != 8 {
                return Err(CanError::BadLength);
            }
            GatewayToFirmware::Command(WheelCommand {
                seq: u16::from_le_bytes([d[0], d[1]]),
                left: i24_to_speed([d[2], d[3], d[4]]),
                right: i24_to_speed([d[5], d[6], d[7]]),
            })
        }
        msg_id::GW_HEARTBEAT => GatewayToFirmware::Heartbeat(heartbeat_from(d)?),
        msg_id::CLEAR_FAULTS => {
            if !d.is_empty() {
                return Err(CanError::BadLength);
            }
            GatewayToFirmware::ClearFaults
        }
        msg_id::COMMAND3 => {
            if d.len() != 8 {
                return Err(CanError::BadLength);
            }
            GatewayToFirmware::Command3(WheelCommand3 {
                seq: u16::from_le_bytes([d[0], d[1]]),
                wheels: [
                    i16_to_speed([d[2], d[3]]),
                    i16_to_speed([d[4], d[5]]),
                    i16_to_speed([d[6], d[7]]),
                ],
            })
        }
        _ => return Ok(None),
    }))
}

/// Encodes a firmware message for `node` into `out`, returning how many frames (1, 2, or
/// 3 for a three-wheel encoder report; at most [`MAX_FRAMES`]).
///
/// # Errors
/// [`CanError::BadNode`] if `node > 63`, [`CanError::BufferTooSmall`] if `out` holds
/// fewer frames than the message needs.
pub fn encode_from_firmware(
    node: u8,
    msg: &FirmwareToGateway,
    out: &mut [CanFrame],
) -> Result<usize, CanError> {
    let need = match msg {
        FirmwareToGateway::Encoders(_) => 2,
        FirmwareToGateway::Encoders3(_) => 3,
        _ => 1,
    };
    if out.len() < need {
        return Err(CanError::BufferTooSmall);
    }
    match msg {
        FirmwareToGateway::Encoders(e) => {
            let s = e.seq.to_le_bytes();
            let t = e.time_us.to_le_bytes();
            out[0] = CanFrame::full(
                can_id(node, msg_id::ENCODER_STAMP)?,
                [s[0], s[1], 0, 0, t[0], t[1], t[2], t[3]],
            );
            let l = e.left.to_le_bytes();
            let r = e.right.to_le_bytes();
            out[1] = CanFrame::full(
                can_id(node, msg_id::ENCODER_COUNTS)?,
                [l[0], l[1], l[2], l[3], r[0], r[1], r[2], r[3]],
            );
            Ok(2)
        }
        FirmwareToGateway::Status(s) => {
            let f = s.faults.0.to_le_bytes();
            let q = s.last_command_seq.to_le_bytes();
            let m = s.missed_commands.to_le_bytes();
            out[0] = CanFrame::full(
                can_id(node, msg_id::STATUS)?,
                [s.state.code(), 0, f[0], f[1], q[0], q[1], m[0], m[1]],
            );
            Ok(1)
        }
        FirmwareToGateway::Heartbeat(h) => {
            out[0] = CanFrame::full(can_id(node, msg_id::FW_HEARTBEAT)?, heartbeat_bytes(h));
            Ok(1)
        }
        FirmwareToGateway::Encoders3(e) => {
            let two = FirmwareToGateway::Encoders(EncoderReport {
                seq: e.seq,
                time_us: e.time_us,
                left: e.counts[0],
                right: e.counts[1],
            });
            encode_from_firmware(node, &two, out)?;
            let c = e.counts[2].to_le_bytes();
            out[2] = CanFrame::full(
                can_id(node, msg_id::ENCODER_COUNTS3)?,
                [c[0], c[1], c[2], c[3], 0, 0, 0, 0],
            );
            Ok(3)
        }
    }
}

/// Gateway-side decoder for one firmware node: pairs encoder stamp and counts (and, for
/// three wheels, the third count).
#[derive(Debug, Clone, Default)]
pub struct FirmwareDecoder {
    node: u8,
    three: bool,
    stamp: Option<(u16, u32)>,
    /// Three wheels: stamp and the counts of wheels 0 and 1, waiting for wheel 2.
    pending: Option<(u16, u32, i32, i32)>,
    orphans: u32,
}

impl FirmwareDecoder {
    /// A decoder for frames from two-wheel firmware `node`.
    pub const fn new(node: u8) -> Self {
        Self {
            node,
            three: false,
            stamp: None,
            pending: None,
            orphans: 0,
        }
    }

    /// A decoder for frames from three-wheel firmware `node`: stamp, counts and
    /// EncoderCounts3 make one [`FirmwareToGateway::Encoders3`].
    pub const fn three_wheels(node: u8) -> Self {
        Self {
            node,
            three: true,
            stamp: None,
            pending: None,
            orphans: 0,
        }
    }

    /// Encoder count frames dropped for want of a stamp.
    pub const fn orphans(&self) -> u32 {
        self.orphans
    }

    /// Decodes one frame; `Ok(None)` for other nodes, the other direction, or a stamp
    /// waiting for its counts (three wheels: or counts waiting for wheel 2's).
    ///
    /// # Errors
    /// A [`CanError`] if the frame is ours but malformed, or counts arrive without a stamp.
    pub fn decode(&mut self, f: &CanFrame) -> Result<Option<FirmwareToGateway>, CanError> {
        let (n, cmd) = split_id(f.id);
        if n != self.node {
            return Ok(None);
        }
        let d = f.data();
        let need8 = || {
            if d.len() == 8 {
                Ok(())
            } else {
                Err(CanError::BadLength)
            }
        };
        Ok(Some(match cmd {
            msg_id::ENCODER_STAMP => {
                need8()?;
                self.pending = None;
                self.stamp = Some((
                    u16::from_le_bytes([d[0], d[1]]),
                    u32::from_le_bytes([d[4], d[5], d[6], d[7]]),
                ));
                return Ok(None);
            }
            msg_id::ENCODER_COUNTS => {
                need8()?;
                self.pending = None;
                let Some((seq, time_us)) = self.stamp.take() else {
                    self.orphans = self.orphans.saturating_add(1);
                    return Err(CanError::Orphan);
                };
                let left = i32::from_le_bytes([d[0], d[1], d[2], d[3]]);
                let right = i32::from_le_bytes([d[4], d[5], d[6], d[7]]);
                if self.three {
                    self.pending = Some((seq, time_us, left, right));
                    return Ok(None);
                }
                FirmwareToGateway::Encoders(EncoderReport {
                    seq,
                    time_us,
                    left,
                    right,
                })
            }
            msg_id::ENCODER_COUNTS3 if self.three => {
                need8()?;
                let Some((seq, time_us, c0, c1)) = self.pending.take() else {
                    self.stamp = None;
                    self.orphans = self.orphans.saturating_add(1);
                    return Err(CanError::Orphan);
                };
                FirmwareToGateway::Encoders3(EncoderReport3 {
                    seq,
                    time_us,
                    counts: [c0, c1, i32::from_le_bytes([d[0], d[1], d[2], d[3]])],
                })
            }
            msg_id::STATUS => {
                need8()?;
                FirmwareToGateway::Status(Status {
                    state: FirmwareState::from_code(d[0]).ok_or(CanError::BadValue)?,
                    faults: Faults(u16::from_le_bytes([d[2], d[3]])),
                    last_command_seq: u16::from_le_bytes([d[4], d[5]]),
                    missed_commands: u16::from_le_bytes([d[6], d[7]]),
                })
            }
            msg_id::FW_HEARTBEAT => FirmwareToGateway::Heartbeat(heartbeat_from(d)?),
            _ => return Ok(None),
        }))
    }
}
