//! CAN mapping of our messages and the ODrive CANSimple layouts, byte for byte.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

use firmware_bridge::can::{
    decode_to_firmware, encode_from_firmware, encode_to_firmware, CanError, CanFrame,
    FirmwareDecoder,
};
use firmware_bridge::odrive::{self, EncoderEstimates, FromOdrive, ToOdrive};
use firmware_bridge::{
    EncoderReport, EncoderReport3, Faults, FirmwareState, FirmwareToGateway, GatewayToFirmware,
    Heartbeat, Status, WheelCommand, WheelCommand3,
};

#[test]
fn command_golden_bytes_and_round_trip() {
    let m = GatewayToFirmware::Command(WheelCommand {
        seq: 0x0102,
        left: 1.5,
        right: -0.001,
    });
    let f = encode_to_firmware(3, &m).unwrap();
    assert_eq!(f.id(), 3 << 5 | 0x01);
    // seq 0x0102 LE; 1500 mrad/s = 0x0005DC; -1 = 0xFFFFFF.
    assert_eq!(f.data(), &[0x02, 0x01, 0xDC, 0x05, 0x00, 0xFF, 0xFF, 0xFF]);
    assert_eq!(decode_to_firmware(3, &f).unwrap(), Some(m));
    assert_eq!(decode_to_firmware(4, &f).unwrap(), None, "other node");
}

#[test]
fn command_speed_quantises_to_a_milliradian_and_saturates() {
    let m = GatewayToFirmware::Command(WheelCommand {
        seq: 1,
        left: 12.3456,
        right: 1e9,
    });
    let f = encode_to_firmware(1, &m).unwrap();
    let Some(GatewayToFirmware::Command(c)) = decode_to_firmware(1, &f).unwrap() else {
        panic!("not a command");
    };
    assert!((c.left - 12.3456).abs() <= 0.0005 + 1e-6);
    assert!((c.right - 8388.607).abs() < 1e-3);
}

#[test]
fn heartbeat_and_clear_round_trip() {
    for m in [
        GatewayToFirmware::Heartbeat(Heartbeat {
            uptime_ms: 0xDEAD_BEEF,
        }),
        GatewayToFirmware::ClearFaults,
    ] {
        let f = encode_to_firmware(63, &m).unwrap();
        assert_eq!(decode_to_firmware(63, &f).unwrap(), Some(m));
    }
    let f = encode_to_firmware(
        1,
        &GatewayToFirmware::Heartbeat(Heartbeat {
            uptime_ms: 0x0403_0201,
        }),
    )
    .unwrap();
    assert_eq!(f.id(), 0x26);
    assert_eq!(f.data(), &[1, 0, 0, 0, 0x01, 0x02, 0x03, 0x04]);
    assert_eq!(
        encode_to_firmware(64, &GatewayToFirmware::ClearFaults),
        Err(CanError::BadNode)
    );
}

#[test]
fn firmware_messages_round_trip_through_the_pairing_decoder() {
    let msgs = [
        FirmwareToGateway::Encoders(EncoderReport {
            seq: 9,
            time_us: 0x1122_3344,
            left: -1,
            right: i32::MAX,
        }),
        FirmwareToGateway::Status(Status {
            state: FirmwareState::WatchdogStop,
            faults: Faults(Faults::WATCHDOG_EXPIRED),
            last_command_seq: 77,
            missed_commands: 2,
        }),
        FirmwareToGateway::Heartbeat(Heartbeat { uptime_ms: 5 }),
    ];
    let mut dec = FirmwareDecoder::new(2);
    for m in msgs {
        let mut out = [CanFrame::new(0, &[]).unwrap(); 2];
        let n = encode_from_firmware(2, &m, &mut out).unwrap();
        let mut got = None;
        for f in &out[..n] {
            if let Some(x) = dec.decode(f).unwrap() {
                got = Some(x);
            }
        }
        assert_eq!(got, Some(m));
    }
    // Encoder golden bytes.
    let mut out = [CanFrame::new(0, &[]).unwrap(); 2];
    encode_from_firmware(
        2,
        &FirmwareToGateway::Encoders(EncoderReport {
            seq: 1,
            time_us: 2,
            left: 3,
            right: -4,
        }),
        &mut out,
    )
    .unwrap();
    assert_eq!(out[0].id(), 0x42);
    assert_eq!(out[0].data(), &[1, 0, 0, 0, 2, 0, 0, 0]);
    assert_eq!(out[1].id(), 0x43);
    assert_eq!(out[1].data(), &[3, 0, 0, 0, 0xFC, 0xFF, 0xFF, 0xFF]);
    // Counts without a stamp are dropped and counted.
    assert_eq!(dec.decode(&out[1]), Err(CanError::Orphan));
    assert_eq!(dec.orphans(), 1);
    // Short frames are errors, not panics.
    let short = CanFrame::new(0x43, &[1, 2]).unwrap();
    assert_eq!(dec.decode(&short), Err(CanError::BadLength));
}

#[test]
fn three_wheel_command_golden_bytes_quantise_to_ten_milliradians_and_saturate() {
    let m = GatewayToFirmware::Command3(WheelCommand3 {
        seq: 0x0102,
        wheels: [1.5, -0.01, 400.0],
    });
    let f = encode_to_firmware(3, &m).unwrap();
    assert_eq!(f.id(), 3 << 5 | 0x08);
    // seq 0x0102 LE; 1.5 rad/s = 150 = 0x0096; -0.01 = -1 = 0xFFFF; 400 saturates at
    // 327.67 = 32767 = 0x7FFF.
    assert_eq!(f.data(), &[0x02, 0x01, 0x96, 0x00, 0xFF, 0xFF, 0xFF, 0x7F]);
    let Some(GatewayToFirmware::Command3(c)) = decode_to_firmware(3, &f).unwrap() else {
        panic!("not a three-wheel command");
    };
    assert_eq!(c.seq, 0x0102);
    assert!((c.wheels[0] - 1.5).abs() < 1e-6);
    assert!((c.wheels[1] + 0.01).abs() < 1e-6);
    assert!((c.wheels[2] - 327.67).abs() < 1e-4);
    // Half a unit rounds away from zero; non-finite speeds go out as zero.
    let f = encode_to_firmware(
        3,
        &GatewayToFirmware::Command3(WheelCommand3 {
            seq: 1,
            wheels: [0.125, -0.125, f32::NAN],
        }),
    )
    .unwrap();
    assert_eq!(&f.data()[2..], &[13, 0, 0xF3, 0xFF, 0, 0]);
    assert_eq!(decode_to_firmware(4, &f).unwrap(), None, "other node");
    let short = CanFrame::new(3 << 5 | 0x08, &[1, 2, 3]).unwrap();
    assert_eq!(decode_to_firmware(3, &short), Err(CanError::BadLength));
}

#[test]
fn a_three_wheel_encoder_report_is_three_frames_paired_in_order() {
    let m = FirmwareToGateway::Encoders3(EncoderReport3 {
        seq: 1,
        time_us: 2,
        counts: [3, -4, 0x0102_0304],
    });
    let mut two = [CanFrame::default(); 2];
    assert_eq!(
        encode_from_firmware(2, &m, &mut two),
        Err(CanError::BufferTooSmall)
    );
    let mut out = [CanFrame::default(); firmware_bridge::can::MAX_FRAMES];
    assert_eq!(encode_from_firmware(2, &m, &mut out), Ok(3));
    // The two-wheel stamp and counts, then wheel 2.
    assert_eq!(
        (out[0].id(), out[0].data()),
        (0x42, &[1, 0, 0, 0, 2, 0, 0, 0][..])
    );
    assert_eq!(
        (out[1].id(), out[1].data()),
        (0x43, &[3, 0, 0, 0, 0xFC, 0xFF, 0xFF, 0xFF][..])
    );
    assert_eq!(
        (out[2].id(), out[2].data()),
        (0x49, &[0x04, 0x03, 0x02, 0x01, 0, 0, 0, 0][..])
    );
    let mut dec = FirmwareDecoder::three_wheels(2);
    assert_eq!(dec.decode(&out[0]), Ok(None));
    assert_eq!(dec.decode(&out[1]), Ok(None));
    assert_eq!(dec.decode(&out[2]), Ok(Some(m)));
    // Wheel 2 without the two frames before it, or after a lone stamp: dropped, counted.
    assert_eq!(dec.decode(&out[2]), Err(CanError::Orphan));
    assert_eq!(dec.decode(&out[0]), Ok(None));
    assert_eq!(dec.decode(&out[2]), Err(CanError::Orphan));
    assert_eq!(dec.orphans(), 2);
    // A new stamp discards a report still waiting for wheel 2.
    dec.decode(&out[0]).unwrap();
    dec.decode(&out[1]).unwrap();
    dec.decode(&out[0]).unwrap();
    assert_eq!(dec.decode(&out[2]), Err(CanError::Orphan));
    // A two-wheel decoder reads the first two frames as a two-wheel report and ignores
    // wheel 2's frame.
    let mut two_dec = FirmwareDecoder::new(2);
    assert_eq!(two_dec.decode(&out[0]), Ok(None));
    assert_eq!(
        two_dec.decode(&out[1]),
        Ok(Some(FirmwareToGateway::Encoders(EncoderReport {
            seq: 1,
            time_us: 2,
            left: 3,
            right: -4
        })))
    );
    assert_eq!(two_dec.decode(&out[2]), Ok(None));
}

/// Byte layouts from the ODrive "CAN Protocol" documentation (CANSimple, 0.6.x).
#[test]
fn odrive_set_input_vel_layout() {
    // Node 1, Set_Input_Vel 0x0D → id 0x2D. Input_Vel -2.5 rev/s = 0xC0200000 LE,
    // Input_Torque_FF 0.25 Nm = 0x3E800000 LE.
    let f = odrive::set_input_vel(1, -2.5, 0.25).unwrap();
    assert_eq!(f.id(), 0x02D);
    assert_eq!(f.data(), &[0x00, 0x00, 0x20, 0xC0, 0x00, 0x00, 0x80, 0x3E]);
    assert_eq!(
        odrive::decode_to_odrive(1, &f).unwrap(),
        Some(ToOdrive::InputVel {
            vel: -2.5,
            torque_ff: 0.25
        })
    );
    // Doc example: axis 1, command 0x0C → 0x2C.
    assert_eq!(firmware_bridge::can::can_id(1, 0x0C).unwrap(), 0x2C);
}

#[test]
fn odrive_encoder_estimates_layout() {
    // Node 3, 0x09 → id 0x69. Pos_Estimate 1.0 rev = 0x3F800000, Vel_Estimate -0.5 = 0xBF000000.
    let raw = CanFrame::new(0x69, &[0x00, 0x00, 0x80, 0x3F, 0x00, 0x00, 0x00, 0xBF]).unwrap();
    assert_eq!(
        odrive::decode_from_odrive(3, &raw).unwrap(),
        Some(FromOdrive::Encoder(EncoderEstimates {
            pos: 1.0,
            vel: -0.5
        }))
    );
    let f = odrive::encoder_estimates(
        3,
        &EncoderEstimates {
            pos: 1.0,
            vel: -0.5,
        },
    )
    .unwrap();
    assert_eq!(f, raw);
}

#[test]
fn odrive_heartbeat_layout() {
    // Node 0, id 0x001: Axis_Error u32 (0x01000000 watchdog) · Axis_State 8 · Procedure_Result 0 ·
    // Trajectory_Done_Flag 1 · reserved.
    let raw = CanFrame::new(0x001, &[0x00, 0x00, 0x00, 0x01, 0x08, 0x00, 0x01, 0x00]).unwrap();
    let Some(FromOdrive::Heartbeat(h)) = odrive::decode_from_odrive(0, &raw).unwrap() else {
        panic!("not a heartbeat");
    };
    assert_eq!(h.axis_error, odrive::AXIS_ERROR_WATCHDOG_TIMER_EXPIRED);
    assert_eq!(h.axis_state, odrive::axis_state::CLOSED_LOOP_CONTROL);
    assert_eq!(h.procedure_result, 0);
    assert!(h.trajectory_done);
    assert_eq!(odrive::heartbeat(0, &h).unwrap(), raw);
}

#[test]
fn odrive_axis_state_and_clear_errors_layout() {
    let f = odrive::set_axis_state(2, odrive::axis_state::CLOSED_LOOP_CONTROL).unwrap();
    assert_eq!(f.id(), 2 << 5 | 0x07);
    assert_eq!(f.data(), &[8, 0, 0, 0]);
    let f = odrive::clear_errors(2).unwrap();
    assert_eq!(f.id(), 2 << 5 | 0x18);
    assert_eq!(
        odrive::decode_to_odrive(2, &f).unwrap(),
        Some(ToOdrive::ClearErrors)
    );
}
