//! The decode oracle, shared by the property tests (`tests/decode_props.rs`) and the
//! cargo-fuzz target (`fuzz/fuzz_targets/decode.rs`, which includes this file by path).
//!
//! [`check_payload`] decodes any bytes as every message kind and panics unless the
//! outcome is the one the wire format allows:
//! - the header decides the error exactly: fewer than two bytes → `TooShort`; a version
//!   outside `OLDEST_PROTOCOL_VERSION..=PROTOCOL_VERSION` → `Version(v)`; another kind →
//!   `Kind(k)`;
//! - past a valid header, a body that does not decode is `Malformed`, `TrailingBytes` or
//!   `NonCanonical`;
//! - a body that decodes re-encodes to exactly the input: at the current version with
//!   `encode`, and at the older version by the layout that version had;
//! - the two readers of a `cmd` payload agree: whatever decodes as `Cmd` decodes as
//!   `OmniCmd` with `vy = 0`, and a payload only `OmniCmd` reads has `vy ≠ 0` and is
//!   trailing bytes to `Cmd`.
#![allow(dead_code)] // each including crate uses part of it

use tubefleet_proto::{
    decode_versioned, encode, Cmd, DecodeError, Goal, Message, Odom, OmniCmd, PlanMsg, Status,
    Truth, OLDEST_PROTOCOL_VERSION, PROTOCOL_VERSION,
};

// The older-version re-encoders below spell out the 1 → 2 change; a version bump has to
// revisit them.
const _: () = assert!(OLDEST_PROTOCOL_VERSION == 1 && PROTOCOL_VERSION == 2);

/// What `bytes` decoded to: the kind byte and the sender's version, or `None` when every
/// kind rejected it (with the right error).
pub fn check_payload(bytes: &[u8]) -> Option<(u8, u8)> {
    let outcomes = [
        check_as::<Cmd>(bytes, same_body_v1),
        check_as::<Odom>(bytes, same_body_v1),
        check_as::<Truth>(bytes, same_body_v1),
        check_as::<Goal>(bytes, same_body_v1),
        check_as::<Status>(bytes, status_v1),
        check_as::<PlanMsg>(bytes, same_body_v1),
    ];
    let mut ok = outcomes.into_iter().flatten();
    let first = ok.next();
    assert!(ok.next().is_none(), "one payload decoded as two kinds");
    let omni = check_omni_cmd(bytes);
    first.or(omni)
}

/// `OmniCmd` shares `Cmd`'s kind: it reads what `Cmd` reads (with `vy = 0`) and, beyond
/// that, only a command with a non-zero lateral velocity, which `Cmd` refuses as trailing
/// bytes. Messages are compared printed, so NaN speeds compare too.
fn check_omni_cmd(bytes: &[u8]) -> Option<(u8, u8)> {
    let outcome = check_as::<OmniCmd>(bytes, same_body_v1);
    match (
        decode_versioned::<Cmd>(bytes),
        decode_versioned::<OmniCmd>(bytes),
    ) {
        (Ok(c), Ok(o)) => {
            assert_eq!(
                format!("{:?}", (OmniCmd::from(c.msg), c.version)),
                format!("{:?}", (o.msg, o.version))
            );
        }
        (Err(e), Ok(o)) => {
            assert_eq!(e, DecodeError::TrailingBytes, "{o:?}");
            assert!(o.msg.vy != 0.0 && o.version == PROTOCOL_VERSION, "{o:?}");
        }
        (Ok(c), Err(e)) => panic!("{c:?} decodes as Cmd but not as OmniCmd: {e:?}"),
        (Err(_), Err(_)) => {}
    }
    outcome
}

/// The error the header alone decides for a decode as kind `kind`, if any.
pub fn header_error(bytes: &[u8], kind: u8) -> Option<DecodeError> {
    match bytes {
        [] | [_] => Some(DecodeError::TooShort),
        [v, ..] if !(OLDEST_PROTOCOL_VERSION..=PROTOCOL_VERSION).contains(v) => {
            Some(DecodeError::Version(*v))
        }
        [_, k, ..] if *k != kind => Some(DecodeError::Kind(*k)),
        _ => None,
    }
}

/// Whether `e` is one of the errors of a body behind a valid header.
pub fn is_body_error(e: DecodeError) -> bool {
    matches!(
        e,
        DecodeError::Malformed | DecodeError::TrailingBytes | DecodeError::NonCanonical
    )
}

fn check_as<T: Message + std::fmt::Debug>(
    bytes: &[u8],
    as_v1: fn(&T) -> Vec<u8>,
) -> Option<(u8, u8)> {
    match decode_versioned::<T>(bytes) {
        Ok(d) => {
            assert_eq!(
                header_error(bytes, T::KIND),
                None,
                "decoded past a bad header"
            );
            let again = if d.version == PROTOCOL_VERSION {
                encode(&d.msg)
            } else {
                as_v1(&d.msg)
            };
            assert_eq!(
                again,
                bytes,
                "kind {} version {} decoded to {:?}, which encodes differently",
                T::KIND,
                d.version,
                d.msg
            );
            Some((T::KIND, d.version))
        }
        Err(e) => {
            match header_error(bytes, T::KIND) {
                Some(want) => assert_eq!(e, want, "kind {}", T::KIND),
                None => assert!(
                    is_body_error(e),
                    "kind {}: {e:?} behind a valid header",
                    T::KIND
                ),
            }
            None
        }
    }
}

/// Version-1 bytes of a message whose body did not change from 1 to 2.
pub fn same_body_v1<T: Message>(m: &T) -> Vec<u8> {
    let mut b = encode(m);
    b[0] = 1;
    b
}

/// Version-1 bytes of a `Status` decoded from version 1: the version-2 encoding without
/// its last two fields, which must hold the documented defaults (a one-byte reason and
/// three zero varints, 4 bytes).
pub fn status_v1(s: &Status) -> Vec<u8> {
    let reason = if s.fallback {
        Status::FALLBACK_UNREPORTED
    } else {
        0
    };
    assert_eq!(
        s.fallback_reason, reason,
        "default fallback_reason of a v1 status"
    );
    assert_eq!(
        s.plan_latency_us, [0; 3],
        "default plan_latency_us of a v1 status"
    );
    let mut b = encode(s);
    assert_eq!(b[b.len() - 4..], [reason, 0, 0, 0]);
    b.truncate(b.len() - 4);
    b[0] = 1;
    b
}
