"""Reads the run.mcap of a `fleet run` with the Python `mcap` package (an independent
reader) and checks the Stage-2 plans the recorder received: a `/robot_<id>/plan` channel
of schema foxglove.PosesInFrame per robot, in the world frame, about one plan per tick
(lossless loopback: at least 90 % of the trace's ticks, at most one per tick plus two),
each with N + 1 finite poses in the plane, logged within the trace's time range, and
starting within 0.1 m of the robot's recorded pose at the nearest tick (the plan starts
at the nominal x*[k|k], which the tube keeps near the true pose).

Usage: mcap_run_plans.py RUN_DIR SCENARIO.toml
Prints one line and exits non-zero (with the reason) on the first mismatch. Run by
tests/tests/fleet_run.rs.
"""

import csv
import json
import math
import sys
import tomllib
from collections import defaultdict

from mcap.reader import make_reader

EPOCH_NS = 946_684_800 * 1_000_000_000  # 2000-01-01T00:00:00Z, mcap_out::EPOCH_UNIX_S


def check(cond, msg):
    if not cond:
        print(f"FAIL: {msg}")
        sys.exit(1)


def main(run_dir, scenario):
    with open(scenario, "rb") as f:
        sc = tomllib.load(f)
    ids = [r["id"] for r in sc["robot"]]
    dt, horizon = sc["dt"], sc["horizon"]
    trace = defaultdict(list)
    with open(f"{run_dir}/trace.csv", newline="") as f:
        for r in csv.DictReader(f):
            trace[int(r["robot"])].append((float(r["t"]), float(r["x"]), float(r["y"])))
    check(set(trace) == set(ids), f"trace robots {sorted(trace)} != scenario {ids}")
    t_lo = min(t for rows in trace.values() for t, _, _ in rows)
    t_hi = max(t for rows in trace.values() for t, _, _ in rows)

    plans = defaultdict(list)
    with open(f"{run_dir}/run.mcap", "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if not channel.topic.endswith("/plan"):
                continue
            check(schema.name == "foxglove.PosesInFrame",
                  f"{channel.topic}: schema {schema.name}")
            check(channel.message_encoding == "json", f"{channel.topic}: encoding")
            plans[channel.topic].append((message.log_time, json.loads(message.data)))

    worst = 0.0
    counts = []
    for rid in ids:
        rows = trace[rid]
        got = plans[f"/robot_{rid}/plan"]
        n_ticks = len(rows)
        check(0.9 * n_ticks <= len(got) <= n_ticks + 2,
              f"robot {rid}: {len(got)} plans for {n_ticks} ticks")
        counts.append(len(got))
        for ns, b in got:
            t = (ns - EPOCH_NS) / 1e9
            check(t_lo - 1e-6 <= t <= t_hi + dt + 1e-6,
                  f"robot {rid}: plan at {t} s outside the trace's [{t_lo}, {t_hi}]")
            check(b["frame_id"] == "world", f"robot {rid} t={t}: frame {b['frame_id']}")
            poses = b["poses"]
            check(len(poses) == horizon + 1,
                  f"robot {rid} t={t}: {len(poses)} poses != N + 1 = {horizon + 1}")
            for p in poses:
                q, o = p["position"], p["orientation"]
                check(all(math.isfinite(v) for v in (q["x"], q["y"], o["z"], o["w"]))
                      and q["z"] == 0.0, f"robot {rid} t={t}: pose {p}")
            _, x, y = min(rows, key=lambda r: abs(r[0] - t))
            d = math.hypot(poses[0]["position"]["x"] - x, poses[0]["position"]["y"] - y)
            worst = max(worst, d)
            check(d <= 0.1, f"robot {rid} t={t}: plan starts {d:.3f} m from the trace")
    print(f"plans: {counts} for robots {ids}, {horizon + 1} finite poses each, "
          f"first pose at most {worst:.3f} m from the trace")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
