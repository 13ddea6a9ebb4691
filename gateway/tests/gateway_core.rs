//! The gateway core with a fake clock: timeout, resume, stale and foreign commands, limits.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use tubefleet_gateway::control::{GatewayCore, TimeoutEvent};

#[test]
fn stops_within_the_timeout_plus_one_period_and_resumes() {
    let cfg = common::config("");
    let (timeout, period) = (cfg.timing.command_timeout, cfg.timing.control_period);
    let mut core = GatewayCore::new(&cfg, 0.0);
    // Zero until the first command.
    assert_eq!(core.tick(0.0).twist, (0.0, 0.0));
    assert!(core.on_cmd(0.01, &common::cmd(1, 0.2, 0.5)));
    let t = core.tick(0.02);
    assert_eq!(t.event, Some(TimeoutEvent::Resumed));
    assert_eq!(t.twist, (0.2, 0.5));
    let mut k = 2;
    let mut stopped_at = None;
    while stopped_at.is_none() {
        let now = period * f64::from(k);
        let t = core.tick(now);
        if let Some(TimeoutEvent::Stopped { .. }) = t.event {
            assert_eq!(t.twist, (0.0, 0.0));
            assert_eq!(t.wheels[0], 0.0);
            stopped_at = Some(now);
        } else {
            assert_eq!(t.twist, (0.2, 0.5), "at {now}");
        }
        k += 1;
    }
    let since_cmd = stopped_at.unwrap_or(0.0) - 0.01;
    assert!(
        since_cmd >= timeout && since_cmd <= timeout + period,
        "{since_cmd}"
    );
    assert!(core.timed_out());
    assert!(core.on_cmd(1.0, &common::cmd(2, 0.1, 0.0)));
    let t = core.tick(1.0 + period);
    assert_eq!(t.event, Some(TimeoutEvent::Resumed));
    assert_eq!(t.twist, (0.1, 0.0));
}

#[test]
fn stale_foreign_and_non_finite_commands_are_ignored() {
    let cfg = common::config("");
    let mut core = GatewayCore::new(&cfg, 0.0);
    assert!(core.on_cmd(0.0, &common::cmd(10, 0.2, 0.0)));
    assert!(!core.on_cmd(0.1, &common::cmd(9, 0.4, 0.0)), "older seq");
    assert!(
        !core.on_cmd(0.1, &common::cmd(10, 0.4, 0.0)),
        "duplicate seq"
    );
    let mut other = common::cmd(11, 0.4, 0.0);
    other.robot = 2;
    assert!(!core.on_cmd(0.1, &other), "other robot");
    assert!(!core.on_cmd(0.1, &common::cmd(11, f64::NAN, 0.0)), "NaN");
    assert_eq!(core.tick(0.12).twist, (0.2, 0.0));
    // The seq wraps.
    let mut core = GatewayCore::new(&cfg, 0.0);
    assert!(core.on_cmd(0.0, &common::cmd(u32::MAX, 0.2, 0.0)));
    assert!(core.on_cmd(0.1, &common::cmd(0, 0.3, 0.0)));
}

#[test]
fn after_a_timeout_a_restarted_sender_is_heard_from_its_first_command() {
    let cfg = common::config("");
    let mut core = GatewayCore::new(&cfg, 0.0);
    assert!(core.on_cmd(0.0, &common::cmd(500, 0.2, 0.0)));
    // Within the timeout an older number is a stale or duplicated command.
    assert!(!core.on_cmd(0.3, &common::cmd(3, 0.4, 0.0)));
    // The agent died and restarted: after the timeout its seq 1 is taken, and the
    // next ones follow it.
    let late = 0.1 + cfg.timing.command_timeout;
    assert!(core.on_cmd(late, &common::cmd(1, 0.1, 0.0)));
    assert!(core.on_cmd(late + 0.2, &common::cmd(2, 0.15, 0.0)));
    assert!(!core.on_cmd(late + 0.3, &common::cmd(1, 0.4, 0.0)));
    assert_eq!(core.tick(late + 0.31).twist, (0.15, 0.0));
}

#[test]
fn commands_go_through_the_limits_but_the_timeout_stop_does_not() {
    let cfg = common::config(
        "[limits.linear]\nmin_velocity = -0.3\nmax_velocity = 0.3\nmin_acceleration = -0.5\nmax_acceleration = 0.5\n",
    );
    let mut core = GatewayCore::new(&cfg, 0.0);
    core.on_cmd(0.0, &common::cmd(1, 1.0, 0.0));
    let mut v = core.tick(0.0).twist.0;
    assert!(
        (v - 0.5 * 0.02).abs() < 1e-12,
        "the first tick is limited too: {v}"
    );
    for k in 1..=100 {
        let t = f64::from(k) * 0.02;
        if k % 10 == 0 {
            core.on_cmd(t, &common::cmd(k + 1, 1.0, 0.0));
        }
        let nv = core.tick(t).twist.0;
        assert!(
            nv - v <= 0.5 * 0.02 + 1e-12,
            "accelerated too fast at {k}: {v} → {nv}"
        );
        assert!(nv <= 0.3);
        v = nv;
    }
    assert!((v - 0.3).abs() < 1e-12);
    // Timeout: straight to zero.
    assert_eq!(core.tick(3.0).twist, (0.0, 0.0));
}

#[test]
fn an_estop_or_a_motor_fault_stops_at_once_holds_against_commands_and_resumes_from_zero() {
    use tubefleet_gateway::estop::{EstopInput, EstopOutcome};
    use tubefleet_proto::{fleet_tag, DecodeError, Estop, EstopAction};
    let cfg = common::config(
        "[limits.linear]\nmin_velocity = -0.3\nmax_velocity = 0.3\nmin_acceleration = -0.5\nmax_acceleration = 0.5\n",
    );
    let estop = |seq, action| {
        EstopInput::Msg(Estop {
            fleet: fleet_tag(&cfg.fleet),
            seq,
            action,
            stamp_us: 0,
        })
    };
    let mut core = GatewayCore::new(&cfg, 0.0);
    let mut k = 0u32;
    // Ticks every 20 ms up to tick `until`, a fresh (0.3, 0) command before each; the last tick.
    let mut run_to = |core: &mut GatewayCore, until: u32| {
        let mut last = None;
        while k < until {
            k += 1;
            let t = f64::from(k) * 0.02;
            core.on_cmd(t, &common::cmd(k, 0.3, 0.0));
            last = Some(core.tick(t));
        }
        last.expect("at least one tick")
    };
    let cruising = run_to(&mut core, 60);
    assert_eq!(cruising.twist.0, 0.3);
    // Engage: the very next tick is zero although decelerating at 0.5 m/s² would take 0.6 s.
    assert_eq!(
        core.on_estop(&estop(7, EstopAction::Engage)),
        EstopOutcome::Engaged
    );
    let held = run_to(&mut core, 61);
    assert_eq!(
        (held.twist, held.wheels[0], held.wheels[1]),
        ((0.0, 0.0), 0.0, 0.0)
    );
    assert!(held.held && core.estopped());
    // Commands keep coming; a stale release changes nothing.
    assert!(matches!(
        core.on_estop(&estop(7, EstopAction::Release)),
        EstopOutcome::StaleRelease { .. }
    ));
    assert_eq!(run_to(&mut core, 120).twist, (0.0, 0.0));
    // Release: back to the commands through the limiter, from zero.
    assert_eq!(
        core.on_estop(&estop(8, EstopAction::Release)),
        EstopOutcome::Released
    );
    let resumed = run_to(&mut core, 121);
    assert!(!resumed.held);
    assert!((resumed.twist.0 - 0.5 * 0.02).abs() < 1e-12, "{resumed:?}");
    // A motor fault on either wheel holds the same way; an undecodable e-stop engages.
    run_to(&mut core, 200);
    core.on_motor_fault(1, true);
    assert_eq!(run_to(&mut core, 201).twist, (0.0, 0.0));
    core.on_motor_fault(1, false);
    assert!(run_to(&mut core, 202).twist.0 > 0.0);
    assert_eq!(
        core.on_estop(&EstopInput::Undecodable(DecodeError::Malformed)),
        EstopOutcome::Engaged
    );
    assert_eq!(run_to(&mut core, 203).twist, (0.0, 0.0));
}

/// A gateway whose agent is never heard says so, at 5 s since start and each time the
/// wait has doubled, with the wheels at zero; once a command has come, never.
#[test]
fn a_gateway_that_never_hears_its_agent_warns_at_5_10_and_20_s_and_not_after_a_command() {
    let cfg = common::config("");
    let period = cfg.timing.control_period;
    let mut core = GatewayCore::new(&cfg, 100.0);
    let mut warned = Vec::new();
    let mut k = 0u32;
    while period * f64::from(k) <= 25.0 {
        let t = core.tick(100.0 + period * f64::from(k));
        assert_eq!(t.twist, (0.0, 0.0));
        assert_eq!(t.wheels[0], 0.0);
        if let Some(TimeoutEvent::NeverCommanded { after }) = t.event {
            warned.push(after);
        }
        k += 1;
    }
    assert_eq!(warned.len(), 3, "{warned:?}");
    for (w, at) in warned.iter().zip([5.0, 10.0, 20.0]) {
        assert!(*w >= at - 1e-9 && *w < at + period, "{warned:?}");
    }
    let mut core = GatewayCore::new(&cfg, 0.0);
    assert!(core.on_cmd(0.1, &common::cmd(1, 0.1, 0.0)));
    for k in 1..2000u32 {
        let t = core.tick(period * f64::from(k));
        assert!(
            !matches!(t.event, Some(TimeoutEvent::NeverCommanded { .. })),
            "at {}",
            period * f64::from(k)
        );
    }
}
