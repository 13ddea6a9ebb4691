//! Serial frames: round trips of every message, golden bytes, and recovery from corruption.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

#[path = "support/feed.rs"]
mod feed;
use feed::feed_all;
use firmware_bridge::frame::{encode, Accumulator, FrameError, MAX_FRAME};
use firmware_bridge::{
    EncoderReport, EncoderReport3, Faults, FirmwareState, FirmwareToGateway, GatewayToFirmware,
    Heartbeat, Status, WheelCommand, WheelCommand3,
};

fn to_fw() -> Vec<GatewayToFirmware> {
    vec![
        GatewayToFirmware::Command(WheelCommand {
            seq: 0,
            left: 0.0,
            right: 0.0,
        }),
        GatewayToFirmware::Command(WheelCommand {
            seq: 65535,
            left: -12.5,
            right: 3.25,
        }),
        GatewayToFirmware::Command(WheelCommand {
            seq: 300,
            left: f32::MAX,
            right: f32::MIN,
        }),
        GatewayToFirmware::Heartbeat(Heartbeat {
            uptime_ms: u32::MAX,
        }),
        GatewayToFirmware::ClearFaults,
        GatewayToFirmware::Command3(WheelCommand3 {
            seq: 65535,
            wheels: [f32::MAX, -0.0, f32::MIN],
        }),
    ]
}

fn from_fw() -> Vec<FirmwareToGateway> {
    vec![
        FirmwareToGateway::Encoders(EncoderReport {
            seq: 1,
            time_us: 10_000,
            left: -5,
            right: 7,
        }),
        FirmwareToGateway::Encoders(EncoderReport {
            seq: u16::MAX,
            time_us: u32::MAX,
            left: i32::MIN,
            right: i32::MAX,
        }),
        FirmwareToGateway::Status(Status {
            state: FirmwareState::WatchdogStop,
            faults: Faults(Faults::WATCHDOG_EXPIRED | Faults::SEQUENCE_GAP),
            last_command_seq: 42,
            missed_commands: 3,
        }),
        FirmwareToGateway::Status(Status {
            state: FirmwareState::Fault,
            faults: Faults(u16::MAX),
            last_command_seq: u16::MAX,
            missed_commands: u16::MAX,
        }),
        FirmwareToGateway::Heartbeat(Heartbeat { uptime_ms: 0 }),
        FirmwareToGateway::Encoders3(EncoderReport3 {
            seq: u16::MAX,
            time_us: u32::MAX,
            counts: [i32::MIN, 0, i32::MAX],
        }),
    ]
}

fn frame<T: serde::Serialize>(m: &T) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(m, &mut buf).unwrap();
    buf[..n].to_vec()
}

#[test]
fn every_message_round_trips_in_any_chunking() {
    for chunk in [1, 2, 3, 7, 64, 1000] {
        let mut wire = Vec::new();
        for m in to_fw() {
            wire.extend(frame(&m));
        }
        let mut acc = Accumulator::<64>::new();
        let (got, errs) = feed_all::<GatewayToFirmware, 64>(&mut acc, &wire, chunk);
        assert_eq!(got, to_fw());
        assert!(errs.is_empty());

        let mut wire = Vec::new();
        for m in from_fw() {
            wire.extend(frame(&m));
        }
        let mut acc = Accumulator::<64>::new();
        let (got, errs) = feed_all::<FirmwareToGateway, 64>(&mut acc, &wire, chunk);
        assert_eq!(got, from_fw());
        assert!(errs.is_empty());
        assert_eq!(acc.stats().frames as usize, from_fw().len());
        assert_eq!(acc.stats().dropped(), 0);
    }
}

#[test]
fn every_frame_fits_max_frame_and_has_no_inner_zero() {
    for f in to_fw().iter().map(frame).chain(from_fw().iter().map(frame)) {
        assert!(f.len() <= MAX_FRAME);
        assert_eq!(f[0], 0);
        assert_eq!(*f.last().unwrap(), 0);
        assert!(!f[1..f.len() - 1].contains(&0));
    }
}

/// Golden vectors: these bytes are the protocol. A change here breaks deployed firmware.
#[test]
fn golden_bytes() {
    let cases: Vec<(Vec<u8>, &[u8])> = vec![
        (
            frame(&GatewayToFirmware::Command(WheelCommand {
                seq: 1,
                left: 1.0,
                right: -1.0,
            })),
            GOLDEN_COMMAND,
        ),
        (
            frame(&GatewayToFirmware::Heartbeat(Heartbeat { uptime_ms: 1000 })),
            GOLDEN_GW_HEARTBEAT,
        ),
        (frame(&GatewayToFirmware::ClearFaults), GOLDEN_CLEAR),
        (
            frame(&FirmwareToGateway::Encoders(EncoderReport {
                seq: 2,
                time_us: 20_000,
                left: 100,
                right: -100,
            })),
            GOLDEN_ENCODERS,
        ),
        (
            frame(&FirmwareToGateway::Status(Status {
                state: FirmwareState::Running,
                faults: Faults(Faults::SEQUENCE_GAP),
                last_command_seq: 7,
                missed_commands: 1,
            })),
            GOLDEN_STATUS,
        ),
        (
            frame(&GatewayToFirmware::Command3(WheelCommand3 {
                seq: 1,
                wheels: [1.0, -1.0, 0.5],
            })),
            GOLDEN_COMMAND3,
        ),
        (
            frame(&FirmwareToGateway::Encoders3(EncoderReport3 {
                seq: 2,
                time_us: 20_000,
                counts: [100, -100, 1],
            })),
            GOLDEN_ENCODERS3,
        ),
    ];
    for (got, want) in cases {
        assert_eq!(got, want, "got {got:02x?}");
    }
}

// 00 · COBS(version 01 · variant 00 · seq 01 · 1.0f32 LE · -1.0f32 LE · crc 0x17fe LE) · 00
const GOLDEN_COMMAND: &[u8] = &[
    0x00, 0x02, 0x01, 0x02, 0x01, 0x01, 0x03, 0x80, 0x3f, 0x01, 0x05, 0x80, 0xbf, 0xfe, 0x17, 0x00,
];
// Three wheels (computed with an independent CRC-16/CCITT-FALSE and COBS, which reproduce
// GOLDEN_COMMAND): version 01 · variant 03 · seq 01 · 1.0, -1.0, 0.5 f32 LE · crc 0xf8c6 LE
const GOLDEN_COMMAND3: &[u8] = &[
    0x00, 0x04, 0x01, 0x03, 0x01, 0x01, 0x03, 0x80, 0x3f, 0x01, 0x03, 0x80, 0xbf, 0x01, 0x01, 0x04,
    0x3f, 0xc6, 0xf8, 0x00,
];
// version 01 · variant 03 · seq 02 · time a0 9c 01 · zigzag 100, -100, 1 = c8 01, c7 01, 02 ·
// crc 0x817b LE
const GOLDEN_ENCODERS3: &[u8] = &[
    0x00, 0x0e, 0x01, 0x03, 0x02, 0xa0, 0x9c, 0x01, 0xc8, 0x01, 0xc7, 0x01, 0x02, 0x7b, 0x81, 0x00,
];
// version 01 · variant 01 · uptime 1000 = varint e8 07 · crc
const GOLDEN_GW_HEARTBEAT: &[u8] = &[0x00, 0x07, 0x01, 0x01, 0xe8, 0x07, 0xb8, 0x2c, 0x00];
// version 01 · variant 02 · crc
const GOLDEN_CLEAR: &[u8] = &[0x00, 0x05, 0x01, 0x02, 0x7c, 0x0e, 0x00];
// version 01 · variant 00 · seq 02 · time 20000 = a0 9c 01 · zigzag(100) = c8 01 · zigzag(-100) = c7 01 · crc
const GOLDEN_ENCODERS: &[u8] = &[
    0x00, 0x02, 0x01, 0x0b, 0x02, 0xa0, 0x9c, 0x01, 0xc8, 0x01, 0xc7, 0x01, 0x76, 0x35, 0x00,
];
// version 01 · variant 01 · Running 01 · faults 08 · last seq 07 · missed 01 · crc
const GOLDEN_STATUS: &[u8] = &[
    0x00, 0x09, 0x01, 0x01, 0x01, 0x08, 0x07, 0x01, 0x42, 0xb7, 0x00,
];

#[test]
fn every_single_bit_flip_is_rejected_counted_and_the_next_frame_decodes() {
    let good = from_fw();
    for victim in &good {
        let bad = frame(victim);
        let next = FirmwareToGateway::Heartbeat(Heartbeat { uptime_ms: 99 });
        for byte in 1..bad.len() - 1 {
            for bit in 0..8 {
                let mut corrupt = bad.clone();
                corrupt[byte] ^= 1 << bit;
                let mut wire = corrupt.clone();
                wire.extend(frame(&next));
                let mut acc = Accumulator::<64>::new();
                let (got, errs) = feed_all::<FirmwareToGateway, 64>(&mut acc, &wire, 5);
                // A flip can make a 0x00 (splitting the frame in two); each part is dropped.
                assert_eq!(got, vec![next], "byte {byte} bit {bit}");
                assert!(!errs.is_empty(), "byte {byte} bit {bit}");
                assert_eq!(acc.stats().dropped() as usize, errs.len());
            }
        }
    }
}

#[test]
fn truncated_frames_cost_only_themselves() {
    let msgs = from_fw();
    for m in &msgs {
        let f = frame(m);
        // Cut after k bytes (leading delimiter kept), then a good frame follows.
        for k in 2..f.len() - 1 {
            let mut wire = f[..k].to_vec();
            let next = FirmwareToGateway::Heartbeat(Heartbeat { uptime_ms: 5 });
            wire.extend(frame(&next));
            let mut acc = Accumulator::<64>::new();
            let (got, errs) = feed_all::<FirmwareToGateway, 64>(&mut acc, &wire, 3);
            assert_eq!(got, vec![next], "cut at {k}");
            assert_eq!(errs.len(), 1, "cut at {k}");
            assert_eq!(acc.stats().dropped(), 1);
        }
    }
}

#[test]
fn garbage_between_frames_is_skipped_and_counted() {
    let a = GatewayToFirmware::Command(WheelCommand {
        seq: 1,
        left: 2.0,
        right: 2.0,
    });
    let b = GatewayToFirmware::Command(WheelCommand {
        seq: 2,
        left: 3.0,
        right: 3.0,
    });
    let mut wire = b"\x00hello, line noise\x00\x13\x37".to_vec();
    wire.extend(frame(&a));
    wire.extend([0xFFu8; 500]); // longer than the accumulator: overfull, then resync
    wire.extend(frame(&b));
    let mut acc = Accumulator::<64>::new();
    let (got, errs) = feed_all::<GatewayToFirmware, 64>(&mut acc, &wire, 16);
    assert_eq!(got, vec![a, b]);
    assert_eq!(errs.len(), 3, "{errs:?}");
    assert_eq!(acc.stats().overfull, 1);
    assert_eq!(acc.stats().frames, 2);
}

#[test]
fn wrong_version_and_wrong_direction_are_rejected() {
    // A firmware message fed to the firmware-side decoder: CRC fine, payload wrong.
    let f = frame(&FirmwareToGateway::Status(Status {
        state: FirmwareState::Idle,
        faults: Faults(0),
        last_command_seq: 0,
        missed_commands: 0,
    }));
    let mut acc = Accumulator::<64>::new();
    let (got, errs) = feed_all::<GatewayToFirmware, 64>(&mut acc, &f, 64);
    assert!(got.is_empty());
    assert_eq!(errs, vec![FrameError::Payload]);

    // Version 2 with a valid CRC.
    let body = [2u8, 2, 0];
    let crc = firmware_bridge::crc16::crc16(&body).to_le_bytes();
    let raw = [body[0], body[1], body[2], crc[0], crc[1]];
    let mut stuffed = [0u8; 16];
    let n = firmware_bridge::cobs::encode(&raw, &mut stuffed).unwrap();
    let mut wire = vec![0];
    wire.extend(&stuffed[..n]);
    wire.push(0);
    let mut acc = Accumulator::<64>::new();
    let (got, errs) = feed_all::<GatewayToFirmware, 64>(&mut acc, &wire, 64);
    assert!(got.is_empty());
    assert_eq!(errs, vec![FrameError::Version]);
}

#[test]
fn frame_sizes() {
    assert_eq!(MAX_FRAME, 38);
    let cmd = frame(&GatewayToFirmware::Command(WheelCommand {
        seq: u16::MAX,
        left: -1.0,
        right: 1.0,
    }));
    assert_eq!(cmd.len(), 18, "largest wheel command");
    let enc = frame(&FirmwareToGateway::Encoders(EncoderReport {
        seq: u16::MAX,
        time_us: u32::MAX,
        left: i32::MIN,
        right: i32::MIN,
    }));
    assert_eq!(enc.len(), 25, "largest encoder report");
    // Three wheels: payload variant 1 + seq varint 3 + 3 × f32 = 16 bytes; body with version
    // and CRC 19; COBS adds one; two delimiters.
    let cmd3 = frame(&GatewayToFirmware::Command3(WheelCommand3 {
        seq: u16::MAX,
        wheels: [-1.0, 1.0, 0.0],
    }));
    assert_eq!(cmd3.len(), 22, "largest three-wheel command");
    // 1 + 3 + 5 (time) + 3 × 5 (zig-zag i32) = 24, body 27, frame 30.
    let enc3 = frame(&FirmwareToGateway::Encoders3(EncoderReport3 {
        seq: u16::MAX,
        time_us: u32::MAX,
        counts: [i32::MIN; 3],
    }));
    assert_eq!(enc3.len(), 30, "largest three-wheel encoder report");
    assert!(enc3.len() <= MAX_FRAME);
}
