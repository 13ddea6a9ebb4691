#!/usr/bin/env bash
# Starts the mTLS fleet of the netns test (four robots, a recorder, three intruders, an
# operator and an impostor, each host in its own network namespace) N times in a row
# (default 50) and prints, per start, whether every robot had joined the mesh by tick 0:
# the recorder hears its gateway and its agent, and its agent hears every other robot.
# Exits non-zero if any start missed one; the logs of such a start are kept in
# target/tmp/netns-mtls-joins-failed-<start>/.
#
#   sudo deploy/zenoh/mtls-joins.sh [N]
#
# Needs what the netns tests need (root, ip, nft, openssl; see .ci/run). Not part of CI.
set -euo pipefail
cd "$(dirname "$0")/../.."
N="${1:-50}"
TF_MTLS_STARTS="$N" CI=1 cargo test -p tubefleet-tests --test deploy_netns -- \
  --ignored --nocapture --exact netns_mtls_fleet_starts_join_every_robot 2>&1 |
  grep --line-buffered -E "mtls-joins|panicked|test result|error"
