//! tubefleet wire types: what agents, gateways, the loopback simulator and the recorder
//! say to each other over Zenoh, and the key expressions they say it on.
//!
//! Every payload is `[PROTOCOL_VERSION, kind, postcard body]`. There is one [`encode`]
//! and one [`decode`] ([`decode_versioned`] also says which version the sender spoke);
//! decode rejects a protocol version it does not speak, a payload of another message
//! kind, malformed bodies, trailing bytes and bodies that are not in the one encoding
//! `encode` produces (an over-long varint), and never panics. Wire order is the
//! protocol: fields and variants are only ever appended, and the golden vectors in the
//! tests pin the bytes (`tests/wire.rs` for this version, `tests/upgrade.rs` for the
//! previous one). Two fields of version 2 are optional trailing fields, absent when they
//! hold their default so that the bytes of every message without them stay as they were:
//! [`Status::estop`] and the lateral velocity [`OmniCmd::vy`] of a `cmd` payload
//! (`tests/status_estop.rs`, `tests/cmd_vy.rs`). Property tests (`tests/decode_props.rs`) and a cargo-fuzz target
//! (`fuzz/`) check that no input makes decode panic and that whatever decodes re-encodes
//! to the same bytes.
//!
//! ```
//! use tubefleet_proto::{decode, encode, Cmd};
//! let cmd = Cmd { robot: 3, seq: 7, stamp_us: 1_000, v: 0.25, omega: -0.5 };
//! let bytes = encode(&cmd);
//! let back: Cmd = decode(&bytes)?;
//! assert_eq!(back, cmd);
//! # Ok::<(), tubefleet_proto::DecodeError>(())
//! ```
//!
//! # Rolling upgrades
//!
//! A build of protocol version N ([`PROTOCOL_VERSION`]) decodes payloads of version N and
//! of version N − 1 ([`OLDEST_PROTOCOL_VERSION`]) into the current types: a body that
//! changed between the two is read in its old layout, and the fields it lacked get
//! defaults documented on the type ([`Status`] is the one message that changed from 1 to
//! 2). It always encodes version N. Every other version, older than N − 1 or newer than
//! N, is rejected with [`DecodeError::Version`]: a newer body may mean something this
//! build cannot know. Callers learn what came from robots not yet upgraded through
//! [`decode_versioned`], whose [`Decoded::version`] is the sender's version.
//!
//! So a fleet is upgraded one robot at a time from N − 1 to N: upgraded robots read
//! everyone's payloads; robots still on N − 1 reject the upgraded ones' payloads as another
//! version (agents count them as `wrong_version` and see no plans from those neighbours).
//! Finish one upgrade before starting the next: version N + 1 will not read N − 1.
//!
//! # Fuzzing
//!
//! `fuzz/` is a standalone cargo-fuzz package (its own workspace, not a member of ours)
//! with one target, `decode`, which runs the property tests' oracle
//! (`tests/support/oracle.rs`) on arbitrary bytes. `tests/fuzz_targets_build.rs` checks in
//! CI that it and `firmware-bridge/fuzz` build on stable; running them needs nightly:
//!
//! ```sh
//! cargo install cargo-fuzz            # once
//! cd proto
//! cargo +nightly fuzz run decode -- -max_total_time=60
//! ```
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

extern crate alloc;

pub mod keys;
mod messages;
mod plan;
mod safety;
mod v1;

use alloc::vec::Vec;
use serde::{de::DeserializeOwned, Serialize};

pub use messages::{fleet_tag, Cmd, Counters, Goal, Odom, OmniCmd, Pose2, Status, Truth};
pub use plan::{PlanError, PlanMsg, PLAN_HEADING_STEP, PLAN_POSITION_STEP};
pub use safety::{
    Estop, EstopAction, EstopInput, EstopLatch, EstopOutcome, FaultClass, MotorFault,
};

/// Version of this wire protocol, the first byte of every payload. 2: `Status` gained
/// `fallback_reason` and `plan_latency_us`.
///
/// Decoding accepts this version and the one before, [`OLDEST_PROTOCOL_VERSION`]; newer
/// and older versions are rejected with [`DecodeError::Version`] (see "Rolling upgrades"
/// in the crate docs). Version 1 agents do not read version 2 payloads. Bumping the
/// version means: keep the previous layout of every changed body in a `v<N-1>` module,
/// map it in that type's [`Message::decode_body`], move [`OLDEST_PROTOCOL_VERSION`] up,
/// and pin the previous version's golden bytes in `tests/upgrade.rs`.
pub const PROTOCOL_VERSION: u8 = 2;

/// The oldest protocol version [`decode`] accepts: [`PROTOCOL_VERSION`] − 1.
pub const OLDEST_PROTOCOL_VERSION: u8 = 1;

/// A message type with a fixed kind byte (the second byte of every payload).
pub trait Message: Serialize + DeserializeOwned {
    /// Kind byte; unique per message type.
    const KIND: u8;

    /// Decodes a body (the payload after its two header bytes) sent in protocol
    /// `version`, which [`decode`] has checked is between [`OLDEST_PROTOCOL_VERSION`] and
    /// [`PROTOCOL_VERSION`]. The default reads the current layout, right for every message
    /// whose body did not change between those versions; a message whose body changed
    /// overrides it to read the older layout into the current type.
    ///
    /// # Errors
    /// [`DecodeError::Malformed`], [`DecodeError::TrailingBytes`] or
    /// [`DecodeError::NonCanonical`]; never panics.
    fn decode_body(version: u8, body: &[u8]) -> Result<Self, DecodeError> {
        let _ = version;
        crate::body(body)
    }

    /// Appends the body to `out` (after the two header bytes). The default is postcard of
    /// the value; a message with an optional trailing field ([`Status::estop`],
    /// [`OmniCmd::vy`]) overrides it, and its [`Message::decode_body`] reads the same
    /// layout.
    fn encode_body(&self, out: &mut Vec<u8>) {
        append_body(self, out);
    }
}

/// Why a payload was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum DecodeError {
    /// Shorter than the two header bytes.
    TooShort,
    /// Another protocol version (the version found).
    Version(u8),
    /// A payload of another message kind (the kind found).
    Kind(u8),
    /// The body does not decode as this message.
    Malformed,
    /// Bytes left over after the message.
    TrailingBytes,
    /// The body decodes but is not the encoding [`encode`] gives that message (an
    /// over-long varint): a second spelling of one message, refused.
    NonCanonical,
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TooShort => write!(f, "payload shorter than its header"),
            Self::Version(v) => write!(
                f,
                "protocol version {v}, expected {OLDEST_PROTOCOL_VERSION} to {PROTOCOL_VERSION}"
            ),
            Self::Kind(k) => write!(f, "message kind {k} where another kind was expected"),
            Self::Malformed => write!(f, "malformed message body"),
            Self::TrailingBytes => write!(f, "trailing bytes after the message"),
            Self::NonCanonical => write!(f, "message body not in its canonical encoding"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for DecodeError {}

/// Encodes a message with its header.
pub fn encode<T: Message>(msg: &T) -> Vec<u8> {
    let mut out = alloc::vec![PROTOCOL_VERSION, T::KIND];
    msg.encode_body(&mut out);
    out
}

/// Appends postcard of `msg` to `out`. Serialising our own plain structs into a Vec cannot
/// fail; an empty body would be rejected by `decode` rather than passed on silently.
fn append_body<T: Serialize + ?Sized>(msg: &T, out: &mut Vec<u8>) {
    if let Ok(body) = postcard::to_allocvec(msg) {
        out.extend_from_slice(&body);
    }
}

/// A decoded message and the protocol version its sender spoke.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded<T> {
    /// The message, in the current types.
    pub msg: T,
    /// The sender's protocol version: [`PROTOCOL_VERSION`] or an older one that this
    /// build still reads (down to [`OLDEST_PROTOCOL_VERSION`]).
    pub version: u8,
}

impl<T> Decoded<T> {
    /// Whether the sender speaks an older protocol version than this build.
    pub fn is_older(&self) -> bool {
        self.version < PROTOCOL_VERSION
    }
}

/// Decodes a message, checking version, kind and that nothing trails it.
///
/// Accepts [`PROTOCOL_VERSION`] and [`OLDEST_PROTOCOL_VERSION`]; use [`decode_versioned`]
/// to learn which one the sender spoke.
///
/// # Errors
/// [`DecodeError`] saying what was wrong; never panics on any input.
pub fn decode<T: Message>(bytes: &[u8]) -> Result<T, DecodeError> {
    decode_versioned(bytes).map(|d| d.msg)
}

/// Decodes a message like [`decode`] and also returns the sender's protocol version.
///
/// ```
/// use tubefleet_proto::{decode_versioned, encode, Truth, Pose2, PROTOCOL_VERSION};
/// let truth = Truth { robot: 2, stamp_us: 5, pose: Pose2::default() };
/// let mut bytes = encode(&truth);
/// assert_eq!(decode_versioned::<Truth>(&bytes)?.version, PROTOCOL_VERSION);
/// bytes[0] = PROTOCOL_VERSION - 1; // a robot not yet upgraded (Truth did not change)
/// let d = decode_versioned::<Truth>(&bytes)?;
/// assert!(d.is_older());
/// assert_eq!(d.msg, truth);
/// # Ok::<(), tubefleet_proto::DecodeError>(())
/// ```
///
/// # Errors
/// [`DecodeError`] saying what was wrong; never panics on any input.
pub fn decode_versioned<T: Message>(bytes: &[u8]) -> Result<Decoded<T>, DecodeError> {
    let [version, kind, body @ ..] = bytes else {
        return Err(DecodeError::TooShort);
    };
    let version = *version;
    if !(OLDEST_PROTOCOL_VERSION..=PROTOCOL_VERSION).contains(&version) {
        return Err(DecodeError::Version(version));
    }
    if *kind != T::KIND {
        return Err(DecodeError::Kind(*kind));
    }
    let msg = T::decode_body(version, body)?;
    Ok(Decoded { msg, version })
}

/// Reads a whole body as `T`: no trailing bytes, and in the one encoding postcard writes
/// for the value read (postcard's decoder also takes over-long varints).
fn body<T: Serialize + DeserializeOwned>(body: &[u8]) -> Result<T, DecodeError> {
    let (msg, rest) = body_prefix::<T>(body)?;
    if !rest.is_empty() {
        return Err(DecodeError::TrailingBytes);
    }
    Ok(msg)
}

/// Reads a `T` from the start of `body`, in its canonical encoding like [`body`], and
/// returns the bytes after it.
fn body_prefix<T: Serialize + DeserializeOwned>(body: &[u8]) -> Result<(T, &[u8]), DecodeError> {
    let (msg, rest) = postcard::take_from_bytes::<T>(body).map_err(|_| DecodeError::Malformed)?;
    let same = SameAs {
        expected: &body[..body.len() - rest.len()],
        pos: 0,
    };
    match postcard::serialize_with_flavor(&msg, same) {
        Ok(true) => Ok((msg, rest)),
        _ => Err(DecodeError::NonCanonical),
    }
}

/// A postcard output that compares each written byte with `expected` instead of storing
/// it, stopping at the first difference; finishes `true` when all of `expected` was written.
struct SameAs<'a> {
    expected: &'a [u8],
    pos: usize,
}

impl postcard::ser_flavors::Flavor for SameAs<'_> {
    type Output = bool;

    fn try_push(&mut self, data: u8) -> postcard::Result<()> {
        if self.expected.get(self.pos) == Some(&data) {
            self.pos += 1;
            Ok(())
        } else {
            Err(postcard::Error::SerializeBufferFull)
        }
    }

    fn finalize(self) -> postcard::Result<bool> {
        Ok(self.pos == self.expected.len())
    }
}
