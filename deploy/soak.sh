#!/usr/bin/env bash
# The soak: the paper fleet on network namespaces (one host per robot, as
# tests/tests/deploy_netns.rs sets them up), 20 % of each robot host's incoming packets
# dropped, every goal changed every 30 s, one agent killed (SIGKILL) and restarted every
# 10 minutes, for an hour. Prints a table at the end: each process's RSS at the start,
# every 5 minutes and at the end; the robot-robot and robot-obstacle minima (sampled, see
# tests/src/bin/tf-probe/soak.rs) overall and per 5 minutes; goals sent and reached,
# restarts and lost robots per robot. Exits non-zero on a violation, a robot lost at the
# end, or a kill not restarted. Logs: target/tmp/soak-netns/.
#
#   sudo deploy/soak.sh [--minutes M] [--kill-every-min K] [--loss P] [--goal-period-s S]
#                       [--rss-every-min R]
#
# Needs root, ip and nft (what the netns tests need). Not part of CI. Builds the debug
# binaries first (the dev profile optimises). It costs what the fleet costs: in a 2-minute
# try each agent, gateway and the recorder used 3-7 % of one core.
set -euo pipefail
usage() { sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
MINUTES=60; KILL=10; LOSS=20; GOAL=30; RSS=5
while [[ $# -gt 0 ]]; do
  case "$1" in
    --minutes) MINUTES=$2; shift 2 ;;
    --kill-every-min) KILL=$2; shift 2 ;;
    --loss) LOSS=$2; shift 2 ;;
    --goal-period-s) GOAL=$2; shift 2 ;;
    --rss-every-min) RSS=$2; shift 2 ;;
    -h|--help) usage ;;
    *) echo "soak: unknown option '$1'" >&2; usage ;;
  esac
done
for v in "$MINUTES" "$KILL" "$LOSS" "$GOAL" "$RSS"; do
  [[ "$v" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "soak: '$v' is not a number" >&2; exit 2; }
done
[[ $(id -u) -eq 0 ]] || { echo "soak: network namespaces need root (sudo)" >&2; exit 1; }
cd "$(dirname "$0")/.."
cargo build -q -p tubefleet-agent -p tubefleet-gateway --bins
echo "soak: $MINUTES min, kill every $KILL min, $LOSS % loss, goals every $GOAL s (started $(date -u +%H:%M:%S) UTC)"
TF_SOAK_MINUTES=$MINUTES TF_SOAK_KILL_EVERY_MIN=$KILL TF_SOAK_LOSS=$LOSS \
  TF_SOAK_GOAL_PERIOD_S=$GOAL TF_SOAK_RSS_EVERY_MIN=$RSS CI=1 \
  cargo test -q -p tubefleet-tests --test soak_netns -- \
  --ignored --nocapture --exact netns_soak_with_loss_goal_changes_and_agent_restarts
