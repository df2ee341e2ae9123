#!/usr/bin/env bash
# The README's first command: build what a run needs if it is missing or stale, then `armrt run` (the
# launcher: `armrt run --help`, docs/usage.md). Every option is armrt run's, except --no-build (do not run
# cargo first).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin="${CARGO_TARGET_DIR:-$root/target}/release"

build=1 across=0 live=0
args=()
for arg in "$@"; do
  case "$arg" in
    --no-build) build=0 ;;
    --here|--link-listen|--link-connect) across=1; args+=("$arg") ;;
    --live) live=1; args+=("$arg") ;;
    *) args+=("$arg") ;;
  esac
done

if [ "$build" = 1 ]; then
  # armrt-unify: the features the test build turns on, so that the tests reuse this build (unify/Cargo.toml).
  # The link (Zenoh) only for a run across hosts: it is most of a first build.
  packages=(-p armrt-plant -p armrt-controller -p armrt-supervisor -p armrt-cli -p armrt-unify)
  [ "$across" = 1 ] && packages+=(-p armrt-link)
  # The live view (Foxglove's server) only for a run that serves it.
  [ "$live" = 1 ] && packages+=(--features armrt-supervisor/live)
  # Cargo's lines as they come; the launcher's own line only when something is compiled.
  said=0
  set +e
  (cd "$root" && cargo build --release "${packages[@]}" 2>&1) | while IFS= read -r line; do
    if [ "$said" = 0 ] && [[ $line == *Compiling* ]]; then
      echo "run.sh: building the release binaries (cargo build --release ${packages[*]}; a first build takes a few minutes)" >&2
      said=1
    fi
    printf '%s\n' "$line" >&2
  done
  built=${PIPESTATUS[0]}
  set -e
  [ "$built" = 0 ] || { echo "run.sh: build failed (cargo's messages above); nothing was started" >&2; exit 1; }
fi
[ -x "$bin/armrt" ] || { echo "run.sh: $bin/armrt is not built (run scripts/run.sh without --no-build)" >&2; exit 1; }
exec "$bin/armrt" run "${args[@]}"
