//! Property tests of `decode`: valid messages of every kind round-trip, and mutated
//! encodings (bit flips, truncation, extension, another header, random bodies behind a
//! valid header) either decode to a message that re-encodes to the same bytes or are
//! rejected with the error the mutation calls for; nothing panics. The oracle is
//! `support/oracle.rs`, the same one the fuzz target runs.
//!
//! A fixed number of cases from a fixed seed, so a run is reproducible and takes well
//! under a second; `PROPTEST_RNG_SEED=<n>` explores other inputs and
//! `PROPTEST_CASES=<n>` runs longer.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

#[path = "support/oracle.rs"]
mod oracle;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use tubefleet_proto::{
    decode, decode_versioned, encode, Cmd, Counters, DecodeError, Goal, Odom, OmniCmd, PlanMsg,
    Pose2, Status, Truth, PROTOCOL_VERSION,
};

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

/// One message of any kind.
#[derive(Debug, Clone)]
enum AnyMsg {
    Cmd(Cmd),
    OmniCmd(OmniCmd),
    Odom(Odom),
    Truth(Truth),
    Goal(Goal),
    Status(Status),
    Plan(PlanMsg),
}

impl AnyMsg {
    fn encode(&self) -> Vec<u8> {
        match self {
            Self::Cmd(m) => encode(m),
            Self::OmniCmd(m) => encode(m),
            Self::Odom(m) => encode(m),
            Self::Truth(m) => encode(m),
            Self::Goal(m) => encode(m),
            Self::Status(m) => encode(m),
            Self::Plan(m) => encode(m),
        }
    }

    /// The message decoded back from `bytes` as its own kind, printed (`Debug` compares
    /// NaNs as equal; the bytes compare their payloads).
    fn decode_debug(&self, bytes: &[u8]) -> Result<String, DecodeError> {
        Ok(match self {
            Self::Cmd(_) => format!("{:?}", Self::Cmd(decode(bytes)?)),
            Self::OmniCmd(_) => format!("{:?}", Self::OmniCmd(decode(bytes)?)),
            Self::Odom(_) => format!("{:?}", Self::Odom(decode(bytes)?)),
            Self::Truth(_) => format!("{:?}", Self::Truth(decode(bytes)?)),
            Self::Goal(_) => format!("{:?}", Self::Goal(decode(bytes)?)),
            Self::Status(_) => format!("{:?}", Self::Status(decode(bytes)?)),
            Self::Plan(_) => format!("{:?}", Self::Plan(decode(bytes)?)),
        })
    }
}

/// Any f64 bit pattern: NaNs and infinities included.
fn float() -> impl Strategy<Value = f64> {
    any::<u64>().prop_map(f64::from_bits)
}

fn float32() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

fn pose() -> impl Strategy<Value = Pose2> {
    (float(), float(), float()).prop_map(|(x, y, theta)| Pose2 { x, y, theta })
}

fn counters() -> impl Strategy<Value = Counters> {
    any::<[u32; 9]>().prop_map(|c| Counters {
        malformed: c[0],
        wrong_version: c[1],
        foreign_fleet: c[2],
        spoofed: c[3],
        late_plans: c[4],
        lost_neighbours: c[5],
        fallback_ticks: c[6],
        goals_taken: c[7],
        missing_odom: c[8],
    })
}

fn status() -> impl Strategy<Value = Status> {
    (
        (any::<u32>(), any::<u32>(), any::<u64>(), pose()),
        (float32(), float32(), float32(), any::<u8>(), any::<bool>()),
        (counters(), float(), float(), any::<bool>()),
        (any::<u8>(), any::<[u32; 3]>(), any::<bool>()),
    )
        .prop_map(
            |(
                (fleet, robot, k, pose),
                (dist_to_goal, stage1_ms, stage2_ms, neighbours, reached),
                (counters, v, omega, fallback),
                (fallback_reason, plan_latency_us, estop),
            )| Status {
                fleet,
                robot,
                k,
                pose,
                dist_to_goal,
                stage1_ms,
                stage2_ms,
                neighbours,
                reached,
                counters,
                v,
                omega,
                fallback,
                fallback_reason,
                plan_latency_us,
                estop,
            },
        )
}

fn plan() -> impl Strategy<Value = PlanMsg> {
    (
        (
            any::<u32>(),
            any::<u32>(),
            any::<u64>(),
            any::<u64>(),
            any::<u8>(),
        ),
        any::<[i32; 3]>(),
        // Small steps (one-byte varints) as real plans have, and any step.
        prop::collection::vec(
            prop_oneof![
                any::<[i8; 3]>().prop_map(|d| d.map(i32::from)),
                any::<[i32; 3]>()
            ],
            0..40,
        ),
    )
        .prop_map(
            |((fleet, robot, k, stamp_us, flags), origin, deltas)| PlanMsg {
                fleet,
                robot,
                k,
                stamp_us,
                flags,
                origin,
                deltas,
            },
        )
}

fn any_msg() -> impl Strategy<Value = AnyMsg> {
    prop_oneof![
        (any::<u32>(), any::<u32>(), any::<u64>(), float(), float()).prop_map(
            |(robot, seq, stamp_us, v, omega)| AnyMsg::Cmd(Cmd {
                robot,
                seq,
                stamp_us,
                v,
                omega
            })
        ),
        (
            (any::<u32>(), any::<u32>(), any::<u64>(), float(), float()),
            prop_oneof![Just(0.0), float()],
        )
            .prop_map(|((robot, seq, stamp_us, v, omega), vy)| {
                AnyMsg::OmniCmd(OmniCmd {
                    cmd: Cmd {
                        robot,
                        seq,
                        stamp_us,
                        v,
                        omega,
                    },
                    vy,
                })
            }),
        (
            any::<u32>(),
            any::<u32>(),
            any::<u64>(),
            pose(),
            float(),
            float()
        )
            .prop_map(|(robot, seq, stamp_us, pose, v, omega)| AnyMsg::Odom(Odom {
                robot,
                seq,
                stamp_us,
                pose,
                v,
                omega
            })),
        (any::<u32>(), any::<u64>(), pose()).prop_map(|(robot, stamp_us, pose)| {
            AnyMsg::Truth(Truth {
                robot,
                stamp_us,
                pose,
            })
        }),
        (any::<u32>(), any::<u32>(), any::<u32>(), pose()).prop_map(|(fleet, robot, seq, pose)| {
            AnyMsg::Goal(Goal {
                fleet,
                robot,
                seq,
                pose,
            })
        }),
        status().prop_map(AnyMsg::Status),
        plan().prop_map(AnyMsg::Plan),
    ]
}

proptest! {
    #![proptest_config(config(2048))]

    #[test]
    fn every_kind_round_trips(m in any_msg()) {
        let bytes = m.encode();
        prop_assert_eq!(oracle::check_payload(&bytes), Some((bytes[1], PROTOCOL_VERSION)));
        prop_assert_eq!(m.decode_debug(&bytes)?, format!("{m:?}"));
    }

    #[test]
    fn bit_flips_decode_to_the_same_bytes_or_are_refused(
        m in any_msg(),
        flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..4),
    ) {
        let mut bytes = m.encode();
        for (i, bit) in &flips {
            let i = i.index(bytes.len());
            bytes[i] ^= 1 << bit;
        }
        oracle::check_payload(&bytes);
    }

    #[test]
    fn body_bit_flips_reach_the_body_decoders(
        m in any_msg(),
        flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..4),
    ) {
        let mut bytes = m.encode();
        let body = bytes.len() - 2;
        for (i, bit) in &flips {
            bytes[2 + i.index(body)] ^= 1 << bit;
        }
        // The header is intact: the outcome is the body decoder's.
        match m.decode_debug(&bytes) {
            Ok(_) => {}
            Err(e) => prop_assert!(oracle::is_body_error(e), "{:?}", e),
        }
        oracle::check_payload(&bytes);
    }

    #[test]
    fn truncated_encodings_are_malformed(m in any_msg(), cut in any::<prop::sample::Index>()) {
        let bytes = m.encode();
        let n = cut.index(bytes.len());
        // An e-stopped status cut by its optional trailing `01` is the same status not
        // stopped (tests/status_estop.rs).
        if let AnyMsg::Status(s) = &m {
            if s.estop && n == bytes.len() - 1 {
                prop_assert_eq!(decode::<Status>(&bytes[..n]), Ok(Status { estop: false, ..*s }));
                return Ok(());
            }
        }
        // Likewise a command cut by its whole lateral velocity is the unicycle command.
        if let AnyMsg::OmniCmd(c) = &m {
            if c.vy != 0.0 && n == bytes.len() - 8 {
                prop_assert_eq!(
                    format!("{:?}", decode::<OmniCmd>(&bytes[..n])),
                    format!("{:?}", Ok::<_, DecodeError>(OmniCmd { vy: 0.0, ..*c }))
                );
                return Ok(());
            }
        }
        let want = if n < 2 { DecodeError::TooShort } else { DecodeError::Malformed };
        prop_assert_eq!(m.decode_debug(&bytes[..n]), Err(want));
        oracle::check_payload(&bytes[..n]);
    }

    #[test]
    fn extended_encodings_have_trailing_bytes(
        m in any_msg(),
        extra in prop::collection::vec(any::<u8>(), 1..16),
    ) {
        let mut bytes = m.encode();
        bytes.extend_from_slice(&extra);
        // A status that is not e-stopped has an optional trailing field (`Status::estop`):
        // one more byte is that field, spelled right (01), wrong (00) or not at all.
        let want = match (&m, extra.as_slice()) {
            (AnyMsg::Status(s), [1]) if !s.estop => {
                prop_assert_eq!(decode::<Status>(&bytes), Ok(Status { estop: true, ..*s }));
                return Ok(());
            }
            (AnyMsg::Status(s), [0]) if !s.estop => DecodeError::NonCanonical,
            (AnyMsg::Status(s), [_]) if !s.estop => DecodeError::Malformed,
            // A command without a lateral velocity has room for one (`OmniCmd::vy`):
            // eight more bytes are that field, zero (refused: spelled by absence) or not.
            (AnyMsg::OmniCmd(c), tail) if c.vy == 0.0 && tail.len() == 8 => {
                let vy = f64::from_le_bytes(tail.try_into().unwrap());
                if vy != 0.0 {
                    prop_assert_eq!(
                        format!("{:?}", decode::<OmniCmd>(&bytes)),
                        format!("{:?}", Ok::<_, DecodeError>(OmniCmd { vy, ..*c }))
                    );
                    return Ok(());
                }
                DecodeError::NonCanonical
            }
            (AnyMsg::OmniCmd(c), tail) if c.vy == 0.0 && tail.len() < 8 => DecodeError::Malformed,
            _ => DecodeError::TrailingBytes,
        };
        prop_assert_eq!(m.decode_debug(&bytes), Err(want));
        oracle::check_payload(&bytes);
    }

    #[test]
    fn another_header_is_refused_by_version_or_kind(
        m in any_msg(),
        version in any::<u8>(),
        kind in any::<u8>(),
    ) {
        let mut bytes = m.encode();
        bytes[0] = version;
        bytes[1] = kind;
        oracle::check_payload(&bytes);
        let mut bytes = m.encode();
        bytes[0] = version;
        if !(1..=PROTOCOL_VERSION).contains(&version) {
            prop_assert_eq!(m.decode_debug(&bytes), Err(DecodeError::Version(version)));
        }
    }

    #[test]
    fn random_bodies_behind_a_valid_header(
        version in 1..=PROTOCOL_VERSION,
        kind in 0u8..9,
        body in prop::collection::vec(any::<u8>(), 0..160),
    ) {
        let mut bytes = vec![version, kind];
        bytes.extend_from_slice(&body);
        oracle::check_payload(&bytes);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        oracle::check_payload(&bytes);
    }
}

fn sample_status() -> Status {
    Status {
        fleet: 7,
        robot: 1,
        k: 42,
        pose: Pose2 {
            x: 1.25,
            y: -0.5,
            theta: 0.75,
        },
        dist_to_goal: 0.5,
        stage1_ms: 0.4,
        stage2_ms: 0.9,
        neighbours: 2,
        reached: false,
        counters: Counters {
            malformed: 3,
            spoofed: 1,
            ..Counters::default()
        },
        v: 0.2,
        omega: -0.1,
        fallback: true,
        fallback_reason: 7,
        plan_latency_us: [350, 4_200, 9_000],
        estop: false,
    }
}

/// Every single-bit flip of a status body, one at a time: the mutations do reach the
/// body decoder, not just the header checks. Some decode to another valid status; the
/// others are refused there in each of the three ways: malformed (a bool of 2), trailing
/// bytes (a varint cut short by a cleared continuation bit) and non-canonical (a varint's
/// last byte cleared to zero).
#[test]
fn single_bit_flips_of_a_status_body_decode_or_fail_in_the_body() {
    let good = encode(&sample_status());
    let (mut decoded, mut malformed, mut trailing, mut non_canonical) = (0, 0, 0, 0);
    for i in 2..good.len() {
        for bit in 0..8 {
            let mut b = good.clone();
            b[i] ^= 1 << bit;
            assert_eq!(
                oracle::check_payload(&b).is_some(),
                decode::<Status>(&b).is_ok()
            );
            match decode::<Status>(&b) {
                Ok(_) => decoded += 1,
                Err(DecodeError::Malformed) => malformed += 1,
                Err(DecodeError::TrailingBytes) => trailing += 1,
                Err(DecodeError::NonCanonical) => non_canonical += 1,
                Err(e) => panic!("byte {i} bit {bit}: {e:?} behind a valid header"),
            }
        }
    }
    assert!(
        decoded > 0 && malformed > 0 && trailing > 0 && non_canonical > 0,
        "decoded {decoded}, malformed {malformed}, trailing {trailing}, \
         non-canonical {non_canonical}"
    );
}

/// postcard's decoder takes an over-long varint (`0x83 0x00` for 3); ours refuses it, so
/// a message has one spelling on the wire.
#[test]
fn over_long_varints_are_refused() {
    let cmd = Cmd {
        robot: 3,
        seq: 1,
        stamp_us: 300,
        v: 0.5,
        omega: -1.0,
    };
    let good = encode(&cmd);
    assert_eq!(good[2], 3);
    let mut long = good[..2].to_vec();
    long.extend_from_slice(&[0x83, 0x00]);
    long.extend_from_slice(&good[3..]);
    assert_eq!(decode::<Cmd>(&long), Err(DecodeError::NonCanonical));
    // The same bytes with a proper varint decode.
    assert_eq!(decode_versioned::<Cmd>(&good).map(|d| d.msg), Ok(cmd));
}
