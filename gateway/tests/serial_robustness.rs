//! The serial transport survives what real links do: garbage, bit errors and truncated
//! frames are dropped and counted while the good frames between them decode; a port that
//! disappears is reopened and odometry continues.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use std::os::fd::AsFd;
use std::time::Duration;

use firmware_bridge::frame::{encode, MAX_FRAME};
use firmware_bridge::{EncoderReport, FirmwareToGateway};
use tokio::sync::mpsc;
use tubefleet_gateway::loopback;
use tubefleet_gateway::run;
use tubefleet_gateway::serial::SerialTransport;
use tubefleet_gateway::transport::{Feedback, Transport};

fn frame(seq: u16, left: i32, right: i32) -> Vec<u8> {
    let m = FirmwareToGateway::Encoders(EncoderReport {
        seq,
        time_us: u32::from(seq) * 10_000,
        left,
        right,
    });
    let mut b = [0u8; MAX_FRAME];
    let n = encode(&m, &mut b).expect("fits");
    b[..n].to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_bit_errors_and_truncation_are_dropped_and_good_frames_decode() {
    use nix::sys::termios;
    let pty = nix::pty::openpty(None, None).expect("openpty");
    let mut t = termios::tcgetattr(pty.slave.as_fd()).expect("termios");
    termios::cfmakeraw(&mut t);
    termios::tcsetattr(pty.slave.as_fd(), termios::SetArg::TCSANOW, &t).expect("termios");
    let path = nix::unistd::ttyname(pty.slave.as_fd()).expect("ttyname");
    let mut tr = SerialTransport::new(path.display().to_string(), 115_200, 4096);

    let mut wire = Vec::new();
    wire.extend(frame(1, 0, 0));
    wire.extend(b"\x00\x17garbage from a noisy line\x42\x00");
    let mut flipped = frame(2, 4096, 4096);
    flipped[5] ^= 0x10;
    wire.extend(flipped);
    let good = frame(3, 4096, 2048);
    wire.extend(&good[..good.len() - 4]); // truncated: its tail is lost
    wire.extend(frame(4, 8192, 4096));
    let writer = std::thread::spawn({
        let master = pty.master.try_clone().expect("dup");
        move || {
            // Give the transport time to open the port, then write everything in one go.
            std::thread::sleep(Duration::from_millis(300));
            nix::unistd::write(&master, &wire).expect("write");
            master
        }
    });
    let mut wheels = Vec::new();
    while wheels.len() < 2 {
        match tokio::time::timeout(Duration::from_secs(5), tr.recv()).await {
            Ok(Ok(Feedback::Wheels { angles, .. })) => wheels.push((angles[0], angles[1])),
            Ok(Ok(_)) => {}
            Ok(Err(e)) => panic!("transport error: {e}"),
            Err(_) => panic!("timed out; got {wheels:?}, dropped {}", tr.dropped()),
        }
    }
    let _master = writer.join().expect("writer");
    // Frame 1 is the reference; frame 4 is two (left) and one (right) revolutions later.
    let tau = std::f64::consts::TAU;
    assert_eq!(wheels[0], (0.0, 0.0));
    assert!(
        (wheels[1].0 - 2.0 * tau).abs() < 1e-9 && (wheels[1].1 - tau).abs() < 1e-9,
        "{wheels:?}"
    );
    let s = tr.stats();
    eprintln!("serial rx stats: {s:?}");
    assert_eq!(s.frames, 2);
    assert!(s.dropped() >= 3, "{s:?}");
    assert_eq!(tr.opens(), 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_port_that_disappears_is_reopened_and_odometry_continues() {
    let cfg = common::config("");
    let dir = std::env::temp_dir().join(format!("tubefleet-reopen-{}", std::process::id()));
    let _ = std::fs::remove_file(&dir);
    let sim1 = loopback::spawn_pty(&cfg).expect("pty");
    std::os::unix::fs::symlink(sim1.path.clone().expect("path"), &dir).expect("symlink");
    let transport = SerialTransport::new(dir.display().to_string(), 115_200, 4096);
    let (cmd_tx, cmd_rx) = mpsc::channel(16);
    let (odom_tx, mut odom_rx) = mpsc::channel(4096);
    let gcfg = cfg.clone();
    let gw = tokio::spawn(async move { run::run(&gcfg, transport, cmd_rx, odom_tx).await });
    // Drive a little, then stop.
    for seq in 1..=5 {
        cmd_tx
            .send(common::cmd(seq, 0.2, 0.0))
            .await
            .expect("alive");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    cmd_tx.send(common::cmd(6, 0.0, 0.0)).await.expect("alive");
    tokio::time::sleep(Duration::from_millis(400)).await;
    let mut before = None;
    while let Ok(o) = odom_rx.try_recv() {
        before = Some(o);
    }
    let before = before.expect("odometry before the swap");
    assert!(before.pose.x > 0.05, "did not drive: {before:?}");

    // The device disappears (simulator gone) and a new one appears under the same name.
    sim1.stop();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let sim2 = loopback::spawn_pty(&cfg).expect("pty");
    let _ = std::fs::remove_file(&dir);
    std::os::unix::fs::symlink(sim2.path.clone().expect("path"), &dir).expect("symlink");
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    let mut after = None;
    while tokio::time::Instant::now() < deadline {
        if let Ok(Some(o)) = tokio::time::timeout(Duration::from_millis(200), odom_rx.recv()).await
        {
            if o.seq > before.seq + 5 {
                after = Some(o);
                break;
            }
        }
    }
    let after = after.expect("no odometry after the port came back");
    let _ = std::fs::remove_file(&dir);
    assert!(!gw.is_finished(), "the gateway exited");
    // The new firmware counts from zero; odometry continues from where it was.
    let jump =
        ((after.pose.x - before.pose.x).powi(2) + (after.pose.y - before.pose.y).powi(2)).sqrt();
    eprintln!("odometry jump across the reconnect: {:.3} mm", jump * 1e3);
    assert!(jump < 0.005, "odometry jumped {jump} m");
    // And it drives again.
    for seq in 7..=10 {
        cmd_tx
            .send(common::cmd(seq, 0.2, 0.0))
            .await
            .expect("alive");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        sim2.snapshot.borrow().pose[0] > 0.01,
        "new simulator not driven"
    );
    gw.abort();
}
