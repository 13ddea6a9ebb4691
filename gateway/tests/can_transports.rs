//! CAN transports on the in-memory bus: our protocol against the loopback simulator, and
//! ODrive CANSimple against a scripted pair of axes.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use std::time::Duration;

use firmware_bridge::can::CanFrame;
use firmware_bridge::odrive::{self, EncoderEstimates, ToOdrive};
use tokio::sync::mpsc;
use tubefleet_gateway::can::{CanBus, CanTransport, MemBus};
use tubefleet_gateway::config::CanProtocol;
use tubefleet_gateway::kinematics::WheelSpeeds;
use tubefleet_gateway::loopback;
use tubefleet_gateway::run;
use tubefleet_gateway::transport::{Feedback, Transport};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn our_protocol_over_the_in_memory_bus_drives_the_simulator() {
    let cfg = common::config("");
    let bus = MemBus::new();
    let sim = loopback::spawn_can(&cfg, bus.port(), 5);
    let transport = CanTransport::new(bus.port(), CanProtocol::Tubefleet { node: 5 }, 4096);
    let (cmd_tx, cmd_rx) = mpsc::channel(16);
    let (odom_tx, mut odom_rx) = mpsc::channel(4096);
    let gcfg = cfg.clone();
    let gw = tokio::spawn(async move { run::run(&gcfg, transport, cmd_rx, odom_tx).await });
    for seq in 1..=20 {
        cmd_tx
            .send(common::cmd(seq, 0.2, 0.5))
            .await
            .expect("alive");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    cmd_tx.send(common::cmd(21, 0.0, 0.0)).await.expect("alive");
    tokio::time::sleep(Duration::from_millis(400)).await;
    let mut last = None;
    while let Ok(o) = odom_rx.try_recv() {
        last = Some(o);
    }
    let o = last.expect("odometry");
    let t = sim.snapshot.borrow().pose;
    let err = ((o.pose.x - t[0]).powi(2) + (o.pose.y - t[1]).powi(2)).sqrt();
    eprintln!(
        "CAN: odom ({:.4}, {:.4}) truth ({:.4}, {:.4}) error {:.2} mm",
        o.pose.x,
        o.pose.y,
        t[0],
        t[1],
        err * 1e3
    );
    assert!(o.pose.x > 0.2, "did not drive: {o:?}");
    assert!(err < 0.005);
    gw.abort();
}

#[tokio::test]
async fn odrive_gets_set_input_vel_in_turns_per_second_and_estimates_become_wheel_angles() {
    let bus = MemBus::new();
    let mut axes = bus.port();
    let proto = CanProtocol::Odrive {
        left_node: 0,
        right_node: 1,
        left_direction: 1,
        right_direction: -1,
    };
    let mut tr = CanTransport::new(bus.port(), proto, 4096);
    let one = WheelSpeeds {
        left: 1.0,
        right: 1.0,
    }
    .into();
    // Nothing heard from the axes yet: nothing is armed, both setpoints are zero.
    tr.send(one).await.expect("send");
    for n in [0u8, 1] {
        let f = recv_frame(&mut axes).await;
        assert_eq!(
            odrive::decode_to_odrive(n, &f).expect("ok"),
            Some(ToOdrive::InputVel {
                vel: 0.0,
                torque_ff: 0.0
            })
        );
    }
    // Both axes report IDLE without error: armed (no Clear_Errors: there is nothing to
    // clear), still zero until a heartbeat shows closed-loop control.
    for n in [0u8, 1] {
        axes.send(&heartbeat(n, 0, 1)).await.expect("send");
        let fb = tokio::time::timeout(Duration::from_secs(1), tr.recv())
            .await
            .expect("feedback")
            .expect("ok");
        assert!(
            matches!(fb, Feedback::Odrive { node, .. } if node == n),
            "{fb:?}"
        );
    }
    tr.send(one).await.expect("send");
    let mut got = Vec::new();
    for _ in 0..4 {
        got.push(recv_frame(&mut axes).await);
    }
    let arm: Vec<_> = got
        .iter()
        .zip([0, 1, 0, 1])
        .map(|(f, n)| odrive::decode_to_odrive(n, f).expect("ok"))
        .collect();
    let zero = Some(ToOdrive::InputVel {
        vel: 0.0,
        torque_ff: 0.0,
    });
    assert_eq!(
        arm,
        [
            Some(ToOdrive::AxisState(8)),
            Some(ToOdrive::AxisState(8)),
            zero,
            zero
        ]
    );
    for n in [0u8, 1] {
        axes.send(&heartbeat(n, 0, 8)).await.expect("send");
        let _ = tokio::time::timeout(Duration::from_secs(1), tr.recv())
            .await
            .expect("feedback")
            .expect("ok");
    }
    // One rad/s forward on both wheels: left axis +1/2π turn/s, right axis (mirrored) −1/2π.
    tr.send(one).await.expect("send");
    let mut got = Vec::new();
    for _ in 0..2 {
        got.push(recv_frame(&mut axes).await);
    }
    let got = &got[..];
    let turns = (1.0 / std::f64::consts::TAU) as f32;
    assert_eq!(got[0].id(), 0x00D);
    assert_eq!(
        got[0].data(),
        &[turns.to_le_bytes(), 0f32.to_le_bytes()].concat()[..]
    );
    assert_eq!(got[1].id(), 0x02D);
    assert_eq!(
        odrive::decode_to_odrive(1, &got[1]).expect("ok"),
        Some(ToOdrive::InputVel {
            vel: -turns,
            torque_ff: 0.0
        })
    );
    // The axes report one turn forward each (the right axis as −1 turn).
    let l = odrive::encoder_estimates(0, &EncoderEstimates { pos: 1.0, vel: 0.0 }).expect("frame");
    let r = odrive::encoder_estimates(
        1,
        &EncoderEstimates {
            pos: -1.0,
            vel: 0.0,
        },
    )
    .expect("frame");
    axes.send(&l).await.expect("send");
    axes.send(&CanFrame::new(0x7FF, &[1, 2, 3]).expect("frame"))
        .await
        .expect("send"); // foreign frame
    axes.send(&r).await.expect("send");
    let fb = tokio::time::timeout(Duration::from_secs(1), tr.recv())
        .await
        .expect("feedback")
        .expect("ok");
    let Feedback::Wheels { angles, .. } = fb else {
        panic!("{fb:?}")
    };
    let (left, right) = (angles[0], angles[1]);
    let tau = std::f64::consts::TAU;
    assert!(
        (left - tau).abs() < 1e-6 && (right - tau).abs() < 1e-6,
        "{left} {right}"
    );
    // A heartbeat with the watchdog bit comes through as such.
    let hb = odrive::heartbeat(
        0,
        &odrive::Heartbeat {
            axis_error: odrive::AXIS_ERROR_WATCHDOG_TIMER_EXPIRED,
            axis_state: 1,
            procedure_result: 0,
            trajectory_done: false,
        },
    )
    .expect("frame");
    axes.send(&hb).await.expect("send");
    let fb = tokio::time::timeout(Duration::from_secs(1), tr.recv())
        .await
        .expect("feedback")
        .expect("ok");
    assert!(matches!(fb, Feedback::Odrive { node: 0, heartbeat } if heartbeat.axis_state == 1));
    // ... and then as a clearable motor fault of the left wheel.
    let fb = tokio::time::timeout(Duration::from_secs(1), tr.recv())
        .await
        .expect("feedback")
        .expect("ok");
    let Feedback::MotorFault(f) = fb else {
        panic!("{fb:?}")
    };
    assert_eq!(
        (f.axis, f.node, f.code, f.class, f.active),
        (
            0,
            0,
            odrive::AXIS_ERROR_WATCHDOG_TIMER_EXPIRED,
            tubefleet_proto::FaultClass::Clearable,
            true
        )
    );
}

async fn recv_frame(port: &mut tubefleet_gateway::can::MemPort) -> CanFrame {
    tokio::time::timeout(Duration::from_secs(1), port.recv())
        .await
        .expect("frame")
        .expect("bus")
}

fn heartbeat(node: u8, axis_error: u32, axis_state: u8) -> CanFrame {
    odrive::heartbeat(
        node,
        &odrive::Heartbeat {
            axis_error,
            axis_state,
            procedure_result: 0,
            trajectory_done: false,
        },
    )
    .expect("frame")
}

#[test]
fn socketcan_open_fails_cleanly_without_an_interface() {
    // Our machines have no CAN: opening must be an error, not a panic.
    assert!(tubefleet_gateway::can::SocketCanBus::open("tubefleet-nonexistent0").is_err());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn odrive_axes_drive_disarm_on_their_watchdog_and_are_rearmed_by_a_new_gateway() {
    let cfg = common::config("[loopback]\nfirmware_timeout = 0.25\n");
    let proto = CanProtocol::Odrive {
        left_node: 0,
        right_node: 1,
        left_direction: 1,
        right_direction: -1,
    };
    let bus = MemBus::new();
    let sim = loopback::spawn_odrive(&cfg, bus.port(), (0, 1), (1, -1));
    let start = |bus: &MemBus| {
        let transport = CanTransport::new(bus.port(), proto, 4096);
        let (cmd_tx, cmd_rx) = mpsc::channel(16);
        let (odom_tx, odom_rx) = mpsc::channel(4096);
        let gcfg = cfg.clone();
        let h = tokio::spawn(async move { run::run(&gcfg, transport, cmd_rx, odom_tx).await });
        (cmd_tx, odom_rx, h)
    };
    let (tx, mut odom_rx, gw) = start(&bus);
    for seq in 1..=10 {
        tx.send(common::cmd(seq, 0.2, 0.5)).await.expect("alive");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(
        sim.snapshot.borrow().state,
        firmware_bridge::FirmwareState::Running
    );
    let mut last = None;
    while let Ok(o) = odom_rx.try_recv() {
        last = Some(o);
    }
    let o = last.expect("odometry");
    let t = sim.snapshot.borrow().pose;
    let err = ((o.pose.x - t[0]).powi(2) + (o.pose.y - t[1]).powi(2)).sqrt();
    eprintln!(
        "ODrive: odom ({:.4}, {:.4}) truth ({:.4}, {:.4}) error {:.2} mm",
        o.pose.x,
        o.pose.y,
        t[0],
        t[1],
        err * 1e3
    );
    assert!(o.pose.x > 0.1 && err < 0.01, "{o:?} vs {t:?}");
    // The gateway dies mid-motion: the axes' own watchdog disarms them.
    gw.abort();
    let died = tokio::time::Instant::now();
    loop {
        let s = *sim.snapshot.borrow();
        if s.setpoint == [0.0, 0.0] {
            break;
        }
        assert!(
            died.elapsed() < Duration::from_secs(2),
            "axes never disarmed"
        );
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let stop = died.elapsed().as_secs_f64();
    eprintln!("ODrive: axes disarmed {stop:.3} s after the gateway died (watchdog 0.25 s)");
    assert!(stop < 0.25 + 0.02 + 0.15);
    assert_eq!(
        sim.snapshot.borrow().state,
        firmware_bridge::FirmwareState::WatchdogStop
    );
    // A new gateway clears the watchdog error, re-arms and drives.
    let (tx2, _odom2, gw2) = start(&bus);
    for seq in 1..=5 {
        tx2.send(common::cmd(seq, 0.2, 0.0)).await.expect("alive");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let s = *sim.snapshot.borrow();
    assert_eq!(s.state, firmware_bridge::FirmwareState::Running, "{s:?}");
    assert!(s.setpoint[0] > 0.0 && s.setpoint[1] > 0.0, "{s:?}");
    gw2.abort();
}
