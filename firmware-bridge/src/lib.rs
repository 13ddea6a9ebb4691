//! Byte protocol between the tubefleet gateway and motor-controller firmware.
//!
//! - [`gateway_to_firmware`] and [`firmware_to_gateway`]: the messages, by direction
//!   (two-wheel robots, and three-wheel ones with `Command3` / `Encoders3`).
//! - [`frame`]: serial framing, `0x00 · COBS(version · postcard · CRC-16) · 0x00`, and the
//!   fixed-size [`frame::Accumulator`] that resynchronises after garbage and counts drops.
//! - [`can`]: the same messages on classic 8-byte CAN frames with node ids.
//! - [`odrive`]: ODrive CANSimple byte layouts (a third-party motor controller).
//! - [`watchdog`]: the firmware-side command watchdog and its sequence-gap policy.
//!
//! `no_std`, no heap, no `unsafe`, no panics on input; checked for `thumbv7em-none-eabihf`.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod can;
pub mod cobs;
pub mod crc16;
pub mod firmware_to_gateway;
pub mod frame;
pub mod gateway_to_firmware;
pub mod odrive;
pub mod watchdog;

pub use firmware_to_gateway::{
    EncoderReport, EncoderReport3, Faults, FirmwareState, FirmwareToGateway, Status,
};
pub use gateway_to_firmware::{GatewayToFirmware, Heartbeat, WheelCommand, WheelCommand3};

/// Protocol version: the first byte of every serial frame and of CAN heartbeats.
pub const PROTOCOL_VERSION: u8 = 1;
