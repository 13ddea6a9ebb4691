//! `OmniCmd::vy`, the optional trailing lateral velocity of a `cmd` payload (protocol
//! version 2): absent when zero (the bytes of the unicycle `Cmd`, unchanged), eight
//! little-endian bytes of an `f64` when not; every other tail is refused, and a decoder of
//! `Cmd` (and every build from before the field) refuses a command that has one.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

use tubefleet_proto::{
    decode, decode_versioned, encode, Cmd, DecodeError, Message, OmniCmd, PROTOCOL_VERSION,
};

fn cmd() -> Cmd {
    Cmd {
        robot: 3,
        seq: 1,
        stamp_us: 300,
        v: 0.5,
        omega: -1.0,
    }
}

/// The `Cmd` golden bytes of `tests/wire.rs`: header, robot, seq, stamp_us (300 = AC 02),
/// v and ω as little-endian f64.
fn golden_cmd() -> Vec<u8> {
    let mut b = vec![PROTOCOL_VERSION, 1, 3, 1, 0xAC, 0x02];
    b.extend_from_slice(&0.5f64.to_le_bytes());
    b.extend_from_slice(&(-1.0f64).to_le_bytes());
    b
}

#[test]
fn a_command_without_lateral_velocity_keeps_the_unicycle_bytes() {
    assert_eq!(OmniCmd::KIND, Cmd::KIND);
    assert_eq!(encode(&cmd()), golden_cmd());
    for vy in [0.0, -0.0] {
        assert_eq!(encode(&OmniCmd { cmd: cmd(), vy }), golden_cmd());
    }
    // Both readers take the unicycle bytes; the omni one with vy = 0.
    assert_eq!(decode::<Cmd>(&golden_cmd()), Ok(cmd()));
    assert_eq!(
        decode::<OmniCmd>(&golden_cmd()),
        Ok(OmniCmd {
            cmd: cmd(),
            vy: 0.0
        })
    );
}

#[test]
fn a_lateral_velocity_is_eight_trailing_bytes() {
    // 0.25 m/s to the left: f64 0x3FD0000000000000, little endian.
    let m = OmniCmd {
        cmd: cmd(),
        vy: 0.25,
    };
    let mut want = golden_cmd();
    want.extend_from_slice(&[0, 0, 0, 0, 0, 0, 0xD0, 0x3F]);
    let bytes = encode(&m);
    assert_eq!(bytes, want, "{bytes:02x?}");
    let d = decode_versioned::<OmniCmd>(&bytes).unwrap();
    assert_eq!((d.msg, d.version), (m, PROTOCOL_VERSION));
    for vy in [-0.3, 1e-9, f64::MAX, f64::INFINITY] {
        let m = OmniCmd { cmd: cmd(), vy };
        assert_eq!(decode::<OmniCmd>(&encode(&m)), Ok(m));
    }
    // NaN travels as its bits (the gateway refuses non-finite commands).
    let nan = decode::<OmniCmd>(&encode(&OmniCmd {
        cmd: cmd(),
        vy: f64::NAN,
    }))
    .unwrap();
    assert!(nan.vy.is_nan());
}

#[test]
fn a_unicycle_decoder_refuses_a_lateral_velocity_as_an_old_build_does() {
    // What a build from before the field (which knew only `Cmd`) does with it, and what
    // `decode::<Cmd>` still does: trailing bytes, the command is dropped.
    let bytes = encode(&OmniCmd {
        cmd: cmd(),
        vy: -0.1,
    });
    assert_eq!(decode::<Cmd>(&bytes), Err(DecodeError::TrailingBytes));
}

#[test]
fn other_tails_are_refused() {
    let with = |tail: &[u8]| [golden_cmd().as_slice(), tail].concat();
    // Zero has one spelling: absence, in either sign.
    assert_eq!(
        decode::<OmniCmd>(&with(&0.0f64.to_le_bytes())),
        Err(DecodeError::NonCanonical)
    );
    assert_eq!(
        decode::<OmniCmd>(&with(&(-0.0f64).to_le_bytes())),
        Err(DecodeError::NonCanonical)
    );
    for n in 1..8 {
        assert_eq!(
            decode::<OmniCmd>(&with(&[0x3F; 8][..n])),
            Err(DecodeError::Malformed),
            "{n}-byte tail"
        );
    }
    let mut nine = 0.25f64.to_le_bytes().to_vec();
    nine.push(0);
    assert_eq!(
        decode::<OmniCmd>(&with(&nine)),
        Err(DecodeError::TrailingBytes)
    );
    // A truncated unicycle body is malformed whichever reader takes it.
    let cut = &golden_cmd()[..golden_cmd().len() - 1];
    assert_eq!(decode::<OmniCmd>(cut), Err(DecodeError::Malformed));
}

#[test]
fn a_version_1_command_has_no_lateral_velocity() {
    let mut v1 = golden_cmd();
    v1[0] = 1;
    let d = decode_versioned::<OmniCmd>(&v1).unwrap();
    assert_eq!((d.msg, d.version), (OmniCmd::from(cmd()), 1));
    v1.extend_from_slice(&0.25f64.to_le_bytes());
    assert_eq!(decode::<OmniCmd>(&v1), Err(DecodeError::TrailingBytes));
}
