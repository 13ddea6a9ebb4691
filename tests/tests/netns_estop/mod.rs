//! The fleet e-stop in the netns mTLS fleet, as its operator sees it (`tf-probe estop`'s
//! report, "operator-estop"), while an impostor holding robot 2's valid certificate keeps
//! publishing engages from before tick 0 until well after the release.

use serde_json::Value;

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Asserts what the operator's report `r` must show for every robot in `ids`: the robots
/// drove until the operator's engage (the impostor's engages stopped nobody and no status
/// reported an e-stop before), then every robot's wheels went to zero and stayed there and
/// its true pose stood still until the release, and every agent reported the e-stop in its
/// status throughout the hold. That the release released is judged from the recorder's
/// report `rec` (which watches to the end): every robot arrived after the release, and its
/// last status reports no e-stop. Returns the figure line: per robot the time from the
/// publish to zero wheel speed, to its e-stopped status, and from the release to its clear
/// status as the operator saw them.
pub fn assert_estop(r: &Value, rec: &Value, ids: &[String], logs: &str) -> String {
    let released_s = (num(&r["release_unix_us"]) - num(&r["engage_unix_us"])) / 1e6
        + num(&r["engage_after_tick0_s"]);
    let robots = &r["robots"];
    let mut figures = Vec::new();
    for id in ids {
        let x = &robots[id.as_str()];
        let ctx = format!("robot {id}: {x} (logs in {logs})");
        assert!(
            num(&x["speed_before"]) > 0.0,
            "did not drive before the e-stop: {ctx}"
        );
        assert!(
            x["statuses_before_engage"].as_u64().unwrap_or(0) > 0
                && x["estop_statuses_before_engage"].as_u64() == Some(0),
            "e-stopped before the operator's engage (the impostor's got through?): {ctx}"
        );
        assert!(
            x["zero_after_ms"].as_f64().is_some(),
            "wheels not at zero until the release: {ctx}"
        );
        // Odometry kept coming while stopped, so the zero is a latch, not silence.
        assert!(
            x["odom_in_hold"].as_u64().unwrap_or(0) >= 20,
            "too little odometry in the hold: {ctx}"
        );
        // Standing: the loopback's disturbance moves a body by at most ~1.4 mm per 0.2 s
        // period (w̄ = 1e-3 per axis), 1.4 cm over the 2 s hold; driving on at 0.2 m/s
        // would be 40 cm.
        let moved = num(&x["truth_displacement_in_hold_m"]);
        assert!(moved < 0.03, "moved {moved} m while stopped: {ctx}");
        assert!(
            x["status_estop_after_ms"].as_f64().is_some()
                && x["clear_statuses_in_hold"].as_u64() == Some(0),
            "the agent did not report the e-stop throughout the hold: {ctx}"
        );
        let after = &rec["robots"][id.as_str()];
        assert!(
            num(&after["arrival_s"]) > released_s && after["last_estop"].as_bool() == Some(false),
            "not released (or stopped again by the impostor): released at {released_s:.2} s, recorder {after}; {ctx}"
        );
        figures.push(format!(
            "{id}: zero wheels {:.0} ms (first zero {:.0} ms), status {:.0} ms, cleared {:.0} ms after release",
            num(&x["zero_after_ms"]),
            num(&x["first_zero_after_ms"]),
            num(&x["status_estop_after_ms"]),
            num(&x["status_clear_after_release_ms"]),
        ));
    }
    format!(
        "netns mTLS e-stop: engage at {:.2} s after tick 0, held {:.1} s; per robot {}",
        num(&r["engage_after_tick0_s"]),
        (num(&r["release_unix_us"]) - num(&r["engage_unix_us"])) / 1e6,
        figures.join("; ")
    )
}
