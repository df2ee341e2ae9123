#!/usr/bin/env bash
# The project's test command: formatting, lints, then every unit, property and integration test.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-python.sh
scripts/setup-node.sh
cargo fmt --all -- --check
cargo clippy --workspace --all-targets -- -D warnings
results=$(mktemp)
trap 'rm -f "$results"' EXIT
status=0
# Four test threads: the integration tests run three processes each, and the machine has two cores.
# Tests whose assertions need CPU headroom (no miss, exact miss ticks, a latency bound) sit in modules
# named timing_sensitive: they run afterwards, alone and one at a time. --no-fail-fast: one failing
# test binary does not hide the ones after it.
cargo test --workspace --release --no-fail-fast -- --test-threads=4 --skip timing_sensitive:: 2>&1 |
  tee -a "$results" || status=1
cargo test --workspace --release --no-fail-fast -- --test-threads=1 timing_sensitive:: 2>&1 |
  tee -a "$results" || status=1
# Both runs in one line (the second alone ends on a doc-test binary with nothing to run).
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "tests: %d passed, %d failed\n", p, f }' "$results"
exit "$status"
