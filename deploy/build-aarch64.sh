#!/usr/bin/env bash
# Cross-compiles the robot binaries (`agent`, `gateway`) for 64-bit ARM Linux
# (Raspberry Pi 4/5 class, aarch64-unknown-linux-gnu), release profile, and prints
# their stripped sizes.
#
#   deploy/build-aarch64.sh [--debug | --profile NAME] [extra cargo args...]
#
# (`--profile cross-test` is the quick build the aarch64 tests use.)
#
# Needs: `rustup target add aarch64-unknown-linux-gnu` and Debian's cross linker
# (`apt-get install gcc-aarch64-linux-gnu`); the linker is set in .cargo/config.toml.
# Output: $CARGO_TARGET_DIR (default target/)/aarch64-unknown-linux-gnu/release/{agent,gateway}.
# The gateway is skipped (with a note) while the workspace has no `gateway` binary.
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET=aarch64-unknown-linux-gnu
PROFILE=release
ARGS=(--release)
if [[ "${1:-}" == "--debug" ]]; then PROFILE=debug; ARGS=(); shift
elif [[ "${1:-}" == "--profile" ]]; then
  [[ -n "${2:-}" ]] || { echo "build-aarch64: --profile needs a name" >&2; exit 2; }
  PROFILE="$2"; ARGS=(--profile "$2"); shift 2
fi

command -v aarch64-linux-gnu-gcc >/dev/null ||
  { echo "build-aarch64: aarch64-linux-gnu-gcc missing: apt-get install gcc-aarch64-linux-gnu" >&2; exit 1; }
if ! rustup target list --installed 2>/dev/null | grep -qx "$TARGET"; then
  echo "build-aarch64: adding rustup target $TARGET" >&2
  rustup target add "$TARGET"
fi

BINS=(--bin agent)
PKGS=(-p tubefleet-agent)
if [[ -f gateway/src/bin/gateway.rs ]]; then
  PKGS+=(-p tubefleet-gateway); BINS+=(--bin gateway)
else
  echo "build-aarch64: no gateway binary in this checkout; building the agent only" >&2
fi
# Without the agent crate's default `fleet-tools` feature: the robot needs the `agent`
# binary only, not the workstation's plots, MCAP writers and Foxglove live view.
cargo build --target "$TARGET" "${ARGS[@]}" --no-default-features "${PKGS[@]}" "${BINS[@]}" "$@"

OUT="${CARGO_TARGET_DIR:-target}/$TARGET/$PROFILE"
STRIP=aarch64-linux-gnu-strip
command -v "$STRIP" >/dev/null || STRIP="$(command -v llvm-strip || echo strip)"
printf '%-10s %12s %12s  %s\n' binary bytes stripped path
for b in agent gateway; do
  [[ -f "$OUT/$b" ]] || continue
  cp "$OUT/$b" "$OUT/$b.stripped"
  "$STRIP" "$OUT/$b.stripped"
  printf '%-10s %12d %12d  %s\n' "$b" "$(stat -c %s "$OUT/$b")" "$(stat -c %s "$OUT/$b.stripped")" "$OUT/$b"
done
file "$OUT/agent" 2>/dev/null || true
