//! The stream oracle, shared by the property tests (`tests/decode_props.rs`) and the
//! cargo-fuzz target (`fuzz/fuzz_targets/frame_decoder.rs`, which includes this file by
//! path).
//!
//! [`check_stream`] takes arbitrary bytes: the first picks a chunk size and a node id,
//! the rest go, in chunks of that size, through the frame accumulator in both directions
//! and, cut into pseudo CAN frames, through the CAN and ODrive decoders. It panics unless
//! nothing panicked and:
//! - the accumulator's counts add up (frames + drops = events reported, at most one event
//!   per 0x00 delimiter);
//! - every delivered message is one that `encode` can frame again, and that frame
//!   decodes to the same message.
#![allow(dead_code)] // each including crate uses part of it

use firmware_bridge::can::{decode_to_firmware, CanFrame, FirmwareDecoder};
use firmware_bridge::frame::{encode, Accumulator, Feed, MAX_FRAME};
use firmware_bridge::{odrive, FirmwareToGateway, GatewayToFirmware};
use serde::{de::DeserializeOwned, Serialize};

/// Feeds `data` in chunks of `chunk` bytes; returns the messages delivered and the number
/// of events (frames and drops) reported.
pub fn drain<T: Serialize + DeserializeOwned, const N: usize>(
    acc: &mut Accumulator<N>,
    data: &[u8],
    chunk: usize,
) -> (Vec<T>, u32) {
    let mut msgs = Vec::new();
    let mut events = 0;
    for c in data.chunks(chunk.max(1)) {
        let mut w = c;
        loop {
            w = match acc.feed::<T>(w) {
                Feed::Consumed => break,
                Feed::Dropped { remaining, .. } => {
                    events += 1;
                    remaining
                }
                Feed::Frame { msg, remaining } => {
                    msgs.push(msg);
                    events += 1;
                    remaining
                }
            };
        }
    }
    (msgs, events)
}

/// `msg` framed again decodes to itself (compared by `Debug`, so NaN speeds compare too).
pub fn reframes<T: Serialize + DeserializeOwned + core::fmt::Debug>(msg: &T) {
    let mut wire = [0u8; MAX_FRAME];
    let n = encode(msg, &mut wire).expect("a decoded message frames again");
    let mut acc = Accumulator::<64>::new();
    let (again, events) = drain::<T, 64>(&mut acc, &wire[..n], n);
    assert_eq!(events, 1);
    assert_eq!(format!("{again:?}"), format!("{:?}", [msg]));
}

fn check_direction<T: Serialize + DeserializeOwned + core::fmt::Debug>(data: &[u8], chunk: usize) {
    let zeros = data.iter().filter(|&&b| b == 0).count() as u32;
    let mut acc = Accumulator::<64>::new();
    let (msgs, events) = drain::<T, 64>(&mut acc, data, chunk);
    let s = acc.stats();
    assert_eq!(s.frames + s.dropped(), events);
    assert_eq!(s.frames as usize, msgs.len());
    assert!(events <= zeros);
    for m in &msgs {
        reframes(m);
    }
}

/// See the module docs.
pub fn check_stream(data: &[u8]) {
    let Some((&first, rest)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(first % 32) + 1;
    check_direction::<FirmwareToGateway>(rest, chunk);
    check_direction::<GatewayToFirmware>(rest, chunk);

    let node = first & 0x3F;
    let mut dec = FirmwareDecoder::new(node);
    let mut dec3 = FirmwareDecoder::three_wheels(node);
    for f in rest.chunks(10) {
        if f.len() < 2 {
            continue;
        }
        let id = u16::from_le_bytes([f[0], f[1]]) & 0x7FF;
        let len = (f.len() - 2).min(8);
        let frame = CanFrame::new(id, &f[2..2 + len]).expect("11-bit id, at most 8 bytes");
        let _ = dec.decode(&frame);
        let _ = dec3.decode(&frame);
        let _ = decode_to_firmware(node, &frame);
        let _ = odrive::decode_from_odrive(node, &frame);
        let _ = odrive::decode_to_odrive(node, &frame);
    }
}
