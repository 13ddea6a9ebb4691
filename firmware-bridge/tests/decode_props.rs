//! Property tests of the decoders: the serial frame accumulator (`frame`), our CAN mapping
//! (`can`) and the ODrive CANSimple layouts (`odrive`). Valid messages of every kind
//! round-trip; mutated frames, random payloads behind a valid CRC and arbitrary CAN frames
//! are decoded or refused with the error their bytes call for, the stream resynchronises
//! and nothing panics. `support/stream_oracle.rs` is the check the fuzz target also runs.
//!
//! A fixed number of cases from a fixed seed, so a run is reproducible and takes well
//! under a second; `PROPTEST_RNG_SEED=<n>` explores other inputs and
//! `PROPTEST_CASES=<n>` runs longer.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

#[path = "support/feed.rs"]
mod feed;
use feed::raw_frame;
#[path = "support/stream_oracle.rs"]
mod stream_oracle;

use firmware_bridge::can::{
    decode_to_firmware, encode_from_firmware, encode_to_firmware, msg_id, split_id, CanError,
    CanFrame, FirmwareDecoder,
};
use firmware_bridge::frame::{encode, Accumulator, FrameError, MAX_FRAME};
use firmware_bridge::odrive::{self, EncoderEstimates, FromOdrive, ToOdrive};
use firmware_bridge::{
    EncoderReport, EncoderReport3, Faults, FirmwareState, FirmwareToGateway, GatewayToFirmware,
    Heartbeat, Status, WheelCommand, WheelCommand3, PROTOCOL_VERSION,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use serde::{de::DeserializeOwned, Serialize};
use stream_oracle::reframes;

fn env<T: std::str::FromStr>(name: &str) -> Option<T> {
    std::env::var(name).ok().and_then(|s| s.parse().ok())
}

fn config(cases: u32) -> Config {
    Config {
        cases: env("PROPTEST_CASES").unwrap_or(cases),
        rng_seed: RngSeed::Fixed(env("PROPTEST_RNG_SEED").unwrap_or(14)),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Any f32 bit pattern: NaNs and infinities included.
fn float32() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

fn to_fw() -> impl Strategy<Value = GatewayToFirmware> {
    prop_oneof![
        (any::<u16>(), float32(), float32()).prop_map(|(seq, left, right)| {
            GatewayToFirmware::Command(WheelCommand { seq, left, right })
        }),
        any::<u32>().prop_map(|uptime_ms| GatewayToFirmware::Heartbeat(Heartbeat { uptime_ms })),
        Just(GatewayToFirmware::ClearFaults),
        (any::<u16>(), prop::array::uniform3(float32()))
            .prop_map(|(seq, wheels)| GatewayToFirmware::Command3(WheelCommand3 { seq, wheels })),
    ]
}

fn state() -> impl Strategy<Value = FirmwareState> {
    (0u8..4).prop_map(|c| FirmwareState::from_code(c).expect("codes 0-3"))
}

fn from_fw() -> impl Strategy<Value = FirmwareToGateway> {
    prop_oneof![
        (any::<u16>(), any::<u32>(), any::<i32>(), any::<i32>()).prop_map(
            |(seq, time_us, left, right)| FirmwareToGateway::Encoders(EncoderReport {
                seq,
                time_us,
                left,
                right
            })
        ),
        (state(), any::<u16>(), any::<u16>(), any::<u16>()).prop_map(
            |(state, faults, last_command_seq, missed_commands)| {
                FirmwareToGateway::Status(Status {
                    state,
                    faults: Faults(faults),
                    last_command_seq,
                    missed_commands,
                })
            }
        ),
        any::<u32>().prop_map(|uptime_ms| FirmwareToGateway::Heartbeat(Heartbeat { uptime_ms })),
        (any::<u16>(), any::<u32>(), any::<[i32; 3]>()).prop_map(|(seq, time_us, counts)| {
            FirmwareToGateway::Encoders3(EncoderReport3 {
                seq,
                time_us,
                counts,
            })
        }),
    ]
}

fn frame<T: Serialize>(m: &T) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(m, &mut buf).unwrap();
    buf[..n].to_vec()
}

/// Feeds `bytes` in chunks; the messages delivered and the drop reasons, in order.
fn feed<T: Serialize + DeserializeOwned>(bytes: &[u8], chunk: usize) -> (Vec<T>, Vec<FrameError>) {
    let mut acc = Accumulator::<64>::new();
    let (msgs, errs) = feed::feed_all(&mut acc, bytes, chunk);
    let s = acc.stats();
    assert_eq!(s.frames as usize, msgs.len());
    assert_eq!(s.dropped() as usize, errs.len());
    (msgs, errs)
}

fn debug<T: core::fmt::Debug + ?Sized>(v: &T) -> String {
    format!("{v:?}")
}

/// How a frame is damaged.
#[derive(Debug, Clone)]
enum Mutation {
    /// Flip these bits (index into the frame, bit).
    Flip(Vec<(prop::sample::Index, u8)>),
    /// Keep only the first bytes (the rest is lost).
    Truncate(prop::sample::Index),
    /// Insert these bytes before the closing delimiter.
    Extend(Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..4)
            .prop_map(Mutation::Flip),
        any::<prop::sample::Index>().prop_map(Mutation::Truncate),
        prop::collection::vec(any::<u8>(), 1..48).prop_map(Mutation::Extend),
    ]
}

fn mutate(mut f: Vec<u8>, m: &Mutation) -> Vec<u8> {
    match m {
        Mutation::Flip(flips) => {
            for (i, bit) in flips {
                let i = i.index(f.len());
                f[i] ^= 1 << bit;
            }
        }
        Mutation::Truncate(i) => f.truncate(i.index(f.len())),
        Mutation::Extend(extra) => {
            let end = f.len() - 1;
            f.splice(end..end, extra.iter().copied());
        }
    }
    f
}

fn random_payload_outcome<T: Serialize + DeserializeOwned + core::fmt::Debug>(
    version: u8,
    payload: &[u8],
) -> Result<(), TestCaseError> {
    let (msgs, errs) = feed::<T>(&raw_frame(version, payload), 7);
    prop_assert_eq!(msgs.len() + errs.len(), 1, "one frame, one event");
    if version != PROTOCOL_VERSION {
        prop_assert_eq!(errs, vec![FrameError::Version]);
    } else if let Some(m) = msgs.first() {
        // A payload the decoder accepts is the canonical encoding of its message (an
        // over-long varint is refused): the message frames again to the same bytes.
        reframes(m);
        prop_assert_eq!(frame(m), raw_frame(version, payload));
    } else {
        prop_assert!(
            errs == [FrameError::Payload] || errs == [FrameError::Varint],
            "{:?}",
            errs
        );
    }
    Ok(())
}

/// Expected outcome of `decode_to_firmware` for a frame of ours, by the table in `can.rs`.
fn to_firmware_rule(cmd: u8, d: &[u8]) -> Result<bool, CanError> {
    match cmd {
        msg_id::COMMAND | msg_id::COMMAND3 | msg_id::GW_HEARTBEAT if d.len() != 8 => {
            Err(CanError::BadLength)
        }
        msg_id::GW_HEARTBEAT if d[0] != PROTOCOL_VERSION => Err(CanError::Version),
        msg_id::COMMAND | msg_id::COMMAND3 | msg_id::GW_HEARTBEAT => Ok(true),
        msg_id::CLEAR_FAULTS if !d.is_empty() => Err(CanError::BadLength),
        msg_id::CLEAR_FAULTS => Ok(true),
        _ => Ok(false),
    }
}

fn can_frame() -> impl Strategy<Value = (u8, CanFrame)> {
    (
        0u8..64,
        prop_oneof![
            0u16..0x800,
            (0u16..64, 0u16..0x20).prop_map(|(n, c)| n << 5 | c)
        ],
        prop::collection::vec(any::<u8>(), 0..=8),
    )
        .prop_map(|(node, id, data)| (node, CanFrame::new(id, &data).expect("valid frame")))
}

/// One event on the CAN bus as the gateway's decoder for node 5 sees it.
#[derive(Debug, Clone)]
enum BusEvent {
    Stamp(u16, u32),
    Counts(i32, i32),
    Status(Status),
    Heartbeat(u32),
    /// A frame from another node.
    Foreign(u8, u8, [u8; 8]),
    /// A stamp or counts frame cut short.
    Short(bool, u8),
}

const NODE: u8 = 5;

fn bus_event() -> impl Strategy<Value = BusEvent> {
    prop_oneof![
        (any::<u16>(), any::<u32>()).prop_map(|(s, t)| BusEvent::Stamp(s, t)),
        (any::<i32>(), any::<i32>()).prop_map(|(l, r)| BusEvent::Counts(l, r)),
        (state(), any::<u16>(), any::<u16>(), any::<u16>()).prop_map(|(state, f, l, m)| {
            BusEvent::Status(Status {
                state,
                faults: Faults(f),
                last_command_seq: l,
                missed_commands: m,
            })
        }),
        any::<u32>().prop_map(BusEvent::Heartbeat),
        (
            (0u8..64).prop_filter("another node", |n| *n != NODE),
            0u8..0x20,
            any::<[u8; 8]>()
        )
            .prop_map(|(n, c, d)| BusEvent::Foreign(n, c, d)),
        (any::<bool>(), 0u8..8).prop_map(|(stamp, len)| BusEvent::Short(stamp, len)),
    ]
}

fn bus_frame(e: &BusEvent) -> CanFrame {
    let id = |cmd: u8| u16::from(NODE) << 5 | u16::from(cmd);
    let mut two = [CanFrame::default(); 2];
    match e {
        BusEvent::Stamp(seq, t) => {
            let r = FirmwareToGateway::Encoders(EncoderReport {
                seq: *seq,
                time_us: *t,
                left: 0,
                right: 0,
            });
            encode_from_firmware(NODE, &r, &mut two).unwrap();
            two[0]
        }
        BusEvent::Counts(l, r) => {
            let r = FirmwareToGateway::Encoders(EncoderReport {
                seq: 0,
                time_us: 0,
                left: *l,
                right: *r,
            });
            encode_from_firmware(NODE, &r, &mut two).unwrap();
            two[1]
        }
        BusEvent::Status(s) => {
            encode_from_firmware(NODE, &FirmwareToGateway::Status(*s), &mut two).unwrap();
            two[0]
        }
        BusEvent::Heartbeat(u) => {
            let h = FirmwareToGateway::Heartbeat(Heartbeat { uptime_ms: *u });
            encode_from_firmware(NODE, &h, &mut two).unwrap();
            two[0]
        }
        BusEvent::Foreign(n, c, d) => CanFrame::new(u16::from(*n) << 5 | u16::from(*c), d).unwrap(),
        BusEvent::Short(stamp, len) => {
            let cmd = if *stamp {
                msg_id::ENCODER_STAMP
            } else {
                msg_id::ENCODER_COUNTS
            };
            CanFrame::new(id(cmd), &[0xAB; 8][..usize::from(*len)]).unwrap()
        }
    }
}

proptest! {
    #![proptest_config(config(2048))]

    #[test]
    fn frames_round_trip_in_any_chunking_after_garbage(
        to in prop::collection::vec(to_fw(), 1..6),
        from in prop::collection::vec(from_fw(), 1..6),
        garbage in prop::collection::vec(any::<u8>(), 0..80),
        chunk in 1usize..40,
    ) {
        // Garbage first (a line that was noisy before the frames): whatever it does, the
        // frames after it arrive, all of them, in order.
        let mut wire = garbage.clone();
        wire.extend(to.iter().flat_map(frame));
        let (got, _) = feed::<GatewayToFirmware>(&wire, chunk);
        prop_assert!(got.len() >= to.len());
        prop_assert_eq!(debug(&got[got.len() - to.len()..]), debug(&to[..]));

        let mut wire = garbage;
        wire.extend(from.iter().flat_map(frame));
        let (got, _) = feed::<FirmwareToGateway>(&wire, chunk);
        prop_assert!(got.len() >= from.len());
        prop_assert_eq!(&got[got.len() - from.len()..], &from[..]);
    }

    #[test]
    fn a_damaged_frame_costs_only_itself(
        victim in from_fw(),
        m in mutation(),
        next in from_fw(),
        chunk in 1usize..40,
    ) {
        let mut wire = mutate(frame(&victim), &m);
        wire.extend(frame(&next));
        let (got, errs) = feed::<FirmwareToGateway>(&wire, chunk);
        // The frame after the damage always arrives, last.
        prop_assert_eq!(got.last(), Some(&next));
        for g in &got {
            reframes(g);
        }
        // Damage that leaves the frame's bytes intact (a longer frame) is dropped, never
        // delivered as a message.
        if let Mutation::Extend(extra) = &m {
            if !extra.contains(&0) {
                prop_assert_eq!(got.len(), 1);
                prop_assert_eq!(errs.len(), 1);
            }
        }
    }

    #[test]
    fn a_damaged_command_costs_only_itself(
        victim in to_fw(),
        m in mutation(),
        next in to_fw(),
        chunk in 1usize..40,
    ) {
        let mut wire = mutate(frame(&victim), &m);
        wire.extend(frame(&next));
        let (got, _) = feed::<GatewayToFirmware>(&wire, chunk);
        prop_assert_eq!(got.last().map(debug), Some(debug(&next)));
        for g in &got {
            reframes(g);
        }
    }

    #[test]
    fn random_payloads_behind_a_valid_crc_reach_the_payload_decoder(
        version in prop_oneof![3 => Just(PROTOCOL_VERSION), 1 => any::<u8>()],
        payload in prop::collection::vec(any::<u8>(), 0..30),
    ) {
        random_payload_outcome::<FirmwareToGateway>(version, &payload)?;
        random_payload_outcome::<GatewayToFirmware>(version, &payload)?;
    }

    #[test]
    fn arbitrary_streams_keep_the_counts(data in prop::collection::vec(any::<u8>(), 0..300)) {
        stream_oracle::check_stream(&data);
    }

    #[test]
    fn can_commands_round_trip_to_the_milliradian(
        node in 0u8..64,
        seq in any::<u16>(),
        left in -1000.0f32..1000.0,
        right in -1000.0f32..1000.0,
    ) {
        let m = GatewayToFirmware::Command(WheelCommand { seq, left, right });
        let f = encode_to_firmware(node, &m).unwrap();
        let Some(GatewayToFirmware::Command(c)) = decode_to_firmware(node, &f).unwrap() else {
            return Err(TestCaseError::fail("not a command"));
        };
        prop_assert_eq!(c.seq, seq);
        // Half a quantum, plus f32 rounding of the decoded value.
        prop_assert!((c.left - left).abs() <= 0.0006, "{} -> {}", left, c.left);
        prop_assert!((c.right - right).abs() <= 0.0006, "{} -> {}", right, c.right);
        // A decoded command encodes to the same frame.
        prop_assert_eq!(encode_to_firmware(node, &GatewayToFirmware::Command(c)).unwrap(), f);
    }

    #[test]
    fn any_can_frame_to_firmware_follows_the_table((node, f) in can_frame()) {
        let (n, cmd) = split_id(f.id());
        let got = decode_to_firmware(node, &f);
        if n != node {
            prop_assert_eq!(got, Ok(None));
            return Ok(());
        }
        prop_assert_eq!(got.map(|m| m.is_some()), to_firmware_rule(cmd, f.data()));
        if let Ok(Some(m)) = got {
            if let GatewayToFirmware::Command(c) = m {
                prop_assert!(c.left.is_finite() && c.left.abs() <= 8388.61);
                prop_assert!(c.right.is_finite() && c.right.abs() <= 8388.61);
            } else if let GatewayToFirmware::Command3(c) = m {
                prop_assert!(c.wheels.iter().all(|w| w.is_finite() && w.abs() <= 327.69));
            } else {
                // Heartbeats and ClearFaults carry every byte that matters: the same frame.
                let again = encode_to_firmware(node, &m).unwrap();
                prop_assert_eq!(again.id(), f.id());
                prop_assert_eq!(decode_to_firmware(node, &again), Ok(Some(m)));
            }
        }
    }

    #[test]
    fn three_wheel_can_commands_round_trip_to_ten_milliradians(
        node in 0u8..64,
        seq in any::<u16>(),
        wheels in prop::array::uniform3(-327.0f32..327.0),
    ) {
        let m = GatewayToFirmware::Command3(WheelCommand3 { seq, wheels });
        let f = encode_to_firmware(node, &m).unwrap();
        let Some(GatewayToFirmware::Command3(c)) = decode_to_firmware(node, &f).unwrap() else {
            return Err(TestCaseError::fail("not a three-wheel command"));
        };
        prop_assert_eq!(c.seq, seq);
        for (got, sent) in c.wheels.iter().zip(wheels) {
            // Half a unit (5 mrad/s), plus f32 rounding.
            prop_assert!((got - sent).abs() <= 0.00501, "{} -> {}", sent, got);
        }
        prop_assert_eq!(encode_to_firmware(node, &GatewayToFirmware::Command3(c)).unwrap(), f);
    }

    #[test]
    fn firmware_messages_round_trip_over_can(node in 0u8..64, m in from_fw()) {
        let mut frames = [CanFrame::default(); firmware_bridge::can::MAX_FRAMES];
        let n = encode_from_firmware(node, &m, &mut frames).unwrap();
        let mut dec = if matches!(m, FirmwareToGateway::Encoders3(_)) {
            FirmwareDecoder::three_wheels(node)
        } else {
            FirmwareDecoder::new(node)
        };
        let got: Vec<_> = frames[..n].iter().map(|f| dec.decode(f)).collect();
        let mut want = vec![Ok(None); n - 1];
        want.push(Ok(Some(m)));
        prop_assert_eq!(got, want);
        prop_assert_eq!(dec.orphans(), 0);
    }

    #[test]
    fn the_can_decoder_pairs_stamps_with_counts(events in prop::collection::vec(bus_event(), 0..40)) {
        let mut dec = FirmwareDecoder::new(NODE);
        let mut stamp: Option<(u16, u32)> = None;
        let mut orphans = 0;
        for e in &events {
            let want = match e {
                BusEvent::Stamp(s, t) => {
                    stamp = Some((*s, *t));
                    Ok(None)
                }
                BusEvent::Counts(left, right) => match stamp.take() {
                    Some((seq, time_us)) => Ok(Some(FirmwareToGateway::Encoders(EncoderReport {
                        seq,
                        time_us,
                        left: *left,
                        right: *right,
                    }))),
                    None => {
                        orphans += 1;
                        Err(CanError::Orphan)
                    }
                },
                BusEvent::Status(s) => Ok(Some(FirmwareToGateway::Status(*s))),
                BusEvent::Heartbeat(u) => Ok(Some(FirmwareToGateway::Heartbeat(Heartbeat {
                    uptime_ms: *u,
                }))),
                BusEvent::Foreign(..) => Ok(None),
                BusEvent::Short(..) => Err(CanError::BadLength),
            };
            prop_assert_eq!(dec.decode(&bus_frame(e)), want, "{:?}", e);
        }
        prop_assert_eq!(dec.orphans(), orphans);
    }

    #[test]
    fn odrive_frames_round_trip_bit_for_bit(
        node in 0u8..64,
        (a, b) in (any::<u32>(), any::<u32>()),
        axis_error in any::<u32>(),
        (axis_state, procedure_result, done) in (any::<u8>(), any::<u8>(), any::<bool>()),
    ) {
        let (a, b) = (f32::from_bits(a), f32::from_bits(b));
        let f = odrive::set_input_vel(node, a, b).unwrap();
        let Ok(Some(ToOdrive::InputVel { vel, torque_ff })) = odrive::decode_to_odrive(node, &f) else {
            return Err(TestCaseError::fail("not Set_Input_Vel"));
        };
        prop_assert_eq!((vel.to_bits(), torque_ff.to_bits()), (a.to_bits(), b.to_bits()));

        let f = odrive::encoder_estimates(node, &EncoderEstimates { pos: a, vel: b }).unwrap();
        let Ok(Some(FromOdrive::Encoder(e))) = odrive::decode_from_odrive(node, &f) else {
            return Err(TestCaseError::fail("not Get_Encoder_Estimates"));
        };
        prop_assert_eq!((e.pos.to_bits(), e.vel.to_bits()), (a.to_bits(), b.to_bits()));

        let h = odrive::Heartbeat { axis_error, axis_state, procedure_result, trajectory_done: done };
        let f = odrive::heartbeat(node, &h).unwrap();
        prop_assert_eq!(odrive::decode_from_odrive(node, &f), Ok(Some(FromOdrive::Heartbeat(h))));

        let f = odrive::set_axis_state(node, axis_state).unwrap();
        prop_assert_eq!(
            odrive::decode_to_odrive(node, &f),
            Ok(Some(ToOdrive::AxisState(u32::from(axis_state))))
        );
        let f = odrive::clear_errors(node).unwrap();
        prop_assert_eq!(odrive::decode_to_odrive(node, &f), Ok(Some(ToOdrive::ClearErrors)));
    }

    #[test]
    fn any_can_frame_to_or_from_an_odrive_follows_the_length_rules((node, f) in can_frame()) {
        let (n, cmd) = split_id(f.id());
        let len = f.data().len();
        let from = odrive::decode_from_odrive(node, &f);
        let to = odrive::decode_to_odrive(node, &f);
        if n != node {
            prop_assert_eq!(from, Ok(None));
            prop_assert_eq!(to, Ok(None));
            return Ok(());
        }
        let from_want = match cmd {
            odrive::cmd::HEARTBEAT if len < 7 => Err(CanError::BadLength),
            odrive::cmd::GET_ENCODER_ESTIMATES if len != 8 => Err(CanError::BadLength),
            odrive::cmd::HEARTBEAT | odrive::cmd::GET_ENCODER_ESTIMATES => Ok(true),
            _ => Ok(false),
        };
        prop_assert_eq!(from.map(|m| m.is_some()), from_want);
        let to_want = match cmd {
            odrive::cmd::SET_INPUT_VEL if len != 8 => Err(CanError::BadLength),
            odrive::cmd::SET_AXIS_STATE if len < 4 => Err(CanError::BadLength),
            odrive::cmd::SET_INPUT_VEL | odrive::cmd::SET_AXIS_STATE | odrive::cmd::CLEAR_ERRORS => {
                Ok(true)
            }
            _ => Ok(false),
        };
        prop_assert_eq!(to.map(|m| m.is_some()), to_want);
    }
}
