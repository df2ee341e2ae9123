#!/usr/bin/env bash
# The benchmark: builds, installs its baselines' tools (cyclictest, stress-ng) if missing, then runs
# scripts/bench.py. Needs root for SCHED_FIFO, pinning and mlock. About 5 minutes on 2 vCPUs before the logger's rows, which alone take 1.5 (`--log-only`, 2026-12-22).
#   scripts/bench.sh            full run (table + target/bench/bench.json)
#   scripts/bench.sh --quick    shorter runs, for a smoke test
#   scripts/bench.sh --plant CMD / --controller CMD   your plant or controller in armrt's rows, same baselines
#   scripts/bench.sh --log-only   only the logger's rows: lockstep logging on/off, the recorder vs raw mcap, 10 kHz CPU
#   scripts/bench.sh --live-only  only the live-view rows: off, on without a client, on with a stalled client
#   scripts/bench.sh --across-only  only the across-hosts rows: raw Zenoh round trip vs armrt over armrt-link
#   scripts/bench.sh --replay-only  only armrt replay's pace on a 100 000-tick lockstep log vs the run that wrote it
#   scripts/bench.sh --sweep-only   only the sweep's pace: in-process, as processes, on Ray with 2 workers
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v cyclictest >/dev/null || ! command -v stress-ng >/dev/null; then
  apt-get update -qq && apt-get install -y -qq rt-tests stress-ng >/dev/null
fi
cargo build --release --quiet --workspace --all-features --bins --examples
# The MCAP reader, for the across-hosts rows' legs (scripts/across_legs.py).
scripts/setup-python.sh >/dev/null || echo "bench.sh: no .venv: the across rows' legs are left out" >&2
exec python3 scripts/bench.py "$@"
