#!/usr/bin/env bash
# The CasADi+IPOPT peer benchmark (docs/benchmarks.md), one command:
#
#   bench/peer.sh [SCENARIO] [--ticks T] [--solver clarabel|ipm]
#
# builds `fleet` in release, runs `fleet bench SCENARIO --threads 1` and then
# bench/casadi_peer.py on the same scenario file in the same run, and prints both sets of
# per-robot per-tick solve times (Stage 1, Stage 2, both) and the ratio of the medians.
# Default SCENARIO: deploy/scenarios/paper-sim.toml. Python: $TF_PYTHON, else
# /opt/tf-venv/bin/python (needs casadi and numpy). Raw reports stay in $PEER_OUT
# (default: a new temporary directory), as fleet.json and casadi.json. FLEET_BIN=PATH
# runs that fleet binary instead of building one.
set -euo pipefail
cd "$(dirname "$0")/.."

scenario=deploy/scenarios/paper-sim.toml
ticks=()
solver=()
while [ $# -gt 0 ]; do
    case "$1" in
        --ticks) ticks=(--ticks "$2"); shift 2 ;;
        --solver) solver=(--solver "$2"); shift 2 ;;
        -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
        *) scenario=$1; shift ;;
    esac
done

py=${TF_PYTHON:-/opt/tf-venv/bin/python}
if ! "$py" -c 'import casadi, numpy' 2>/dev/null; then
    echo "peer.sh: $py cannot import casadi and numpy; install them with" >&2
    echo "  python3 -m venv /opt/tf-venv && /opt/tf-venv/bin/pip install casadi numpy" >&2
    exit 2
fi

if [ -n "${FLEET_BIN:-}" ]; then
    fleet=$FLEET_BIN
else
    cargo build --release -p tubefleet-agent --bin fleet
    fleet="${CARGO_TARGET_DIR:-target}/release/fleet"
fi
out=${PEER_OUT:-$(mktemp -d)}
mkdir -p "$out"

echo "== machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores; $(date -u +%FT%TZ)"
echo "== fleet bench $scenario ${ticks[*]:+${ticks[*]} }${solver[*]:+${solver[*]} }--threads 1"
"$fleet" bench "$scenario" "${ticks[@]}" "${solver[@]}" --threads 1 --json > "$out/fleet.json"
"$py" - "$out/fleet.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"{r['scenario']} ({r['solver']} QP solver): {r['robots']} robots, N = {r['horizon']}, {r['ticks']} ticks, "
      f"{r['samples']} samples per stage, {r['threads']} thread(s), fallback ticks {r['fallback_ticks']}")
for name, key in [("stage 1", "stage1"), ("stage 2", "stage2"), ("stage 1 + stage 2", "total")]:
    q = r["solve_ms"][key]
    print(f"{name:<18} median {q['median']:8.3f}  p99 {q['p99']:8.3f}  max {q['max']:8.3f} ms")
PY
echo "== bench/casadi_peer.py $scenario${ticks[*]:+ ${ticks[*]}}"
OMP_NUM_THREADS=1 "$py" bench/casadi_peer.py "$scenario" "${ticks[@]}" \
    --compare "$out/fleet.json" --json "$out/casadi.json"
echo "(raw reports: $out)"
