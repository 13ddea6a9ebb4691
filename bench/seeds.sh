#!/usr/bin/env bash
# One scenario over many disturbance (and plan-loss) seeds, in lock step:
#
#   bench/seeds.sh SCENARIO N [fleet sim options, e.g. --plan-loss 0.2]
#
# runs `fleet sim SCENARIO` with `seed = 1..=N` and prints, per seed, how many robots
# arrived, whether the run was safe (continuous check) and its fallback ticks, then the
# totals. A row of `fleet table` is one seed; the outcome of a dense fleet changes from
# seed to seed, so compare controllers on totals like these, not on one row.
# `fleet table --save-failed DIR` writes the scenarios of its rows (swap-16.toml, ...).
# FLEET_BIN=PATH runs that fleet binary (default: target/debug/fleet, built if missing).
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: bench/seeds.sh SCENARIO N [fleet sim options]" >&2
  exit 2
fi
scenario=$1
n=$2
shift 2
[ -f "$scenario" ] || { echo "bench/seeds.sh: no such scenario file: $scenario" >&2; exit 2; }
case $n in '' | *[!0-9]*) echo "bench/seeds.sh: N must be a count, got '$n'" >&2; exit 2 ;; esac
cd "$(dirname "$0")/.."
fleet=${FLEET_BIN:-target/debug/fleet}
if [ ! -x "$fleet" ]; then
  cargo build -p tubefleet-agent --bin fleet
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
arrived=0
robots=0
unsafe=0
for seed in $(seq 1 "$n"); do
  if grep -q '^seed *=' "$scenario"; then
    sed "s/^seed *=.*/seed = $seed/" "$scenario" > "$work/s.toml"
  else
    { echo "seed = $seed"; cat "$scenario"; } > "$work/s.toml"
  fi
  "$fleet" sim "$work/s.toml" --out "$work/out" "$@" > "$work/log" 2>&1 || {
    echo "seed $seed: fleet sim failed:" >&2
    tail -5 "$work/log" >&2
    exit 1
  }
  read -r a r s f < <(python3 - "$work/out/summary.json" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
r = s["robots"]
print(sum(1 for x in r if x["reached"]), len(r), int(bool(s["fleet"]["safe"])), s["fleet"]["fallback_ticks"])
for v in s.get("violations", []):
    print("  " + v, file=sys.stderr)
EOF
  )
  echo "seed $seed: $a/$r arrived, safe $([ "$s" = 1 ] && echo yes || echo NO), $f fallback ticks"
  arrived=$((arrived + a))
  robots=$((robots + r))
  [ "$s" = 1 ] || unsafe=$((unsafe + 1))
done
echo "total: $arrived/$robots robots arrived over $n seeds; $unsafe runs unsafe"
