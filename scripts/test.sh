#!/usr/bin/env bash
# The project's test command: every unit, property and integration test (the lints are scripts/lint.sh's).
set -euo pipefail
cd "$(dirname "$0")/.."
# --times: each test's wall time, and the 15 slowest at the end (libtest's --report-time, which stable
# Rust keeps behind RUSTC_BOOTSTRAP; set only for the test binaries, through a cargo runner, so nothing rebuilds).
times=false
case "${1:-}" in
  --times) times=true ;;
  "") ;;
  *) echo "usage: scripts/test.sh [--times]" >&2; exit 2 ;;
esac
# What the tests need beyond a Rust toolchain, checked before anything is built (.ci/run installs it all).
missing=()
python3 -c 'import venv, ensurepip' 2>/dev/null || missing+=(python3-venv)
{ command -v node && command -v npm; } >/dev/null || missing+=(nodejs npm)
{ command -v ip && command -v nsenter && command -v unshare; } >/dev/null || missing+=(iproute2 util-linux)
command -v openssl >/dev/null || missing+=(openssl)
if [ ${#missing[@]} -gt 0 ]; then
  echo "test.sh: missing ${missing[*]}; on Debian/Ubuntu: apt-get install ${missing[*]}" >&2
  exit 1
fi
began=$SECONDS
took() { echo "test.sh: $1 took $((SECONDS - began)) s" >&2; began=$SECONDS; }
scripts/setup-python.sh
scripts/setup-node.sh
took "the Python and Node.js setup"
if $times; then
  host=$(rustc -vV | sed -n 's/^host: //p' | tr 'a-z-' 'A-Z_')
  export "CARGO_TARGET_${host}_RUNNER=$PWD/scripts/support/report-time.sh"
fi
# Every binary the tests launch, with the arguments tests/common's bin_dir() builds them with (so that it
# finds them built).
cargo build --release --workspace --all-features --bins --examples
cargo test --workspace --release --all-features --no-run
took "the release build"
results=$(mktemp)
trap 'rm -f "$results"' EXIT
status=0
# Four test threads: the integration tests run three processes each, and the machine has two cores.
# Tests whose assertions need CPU headroom (no miss, exact miss ticks, a latency bound) sit in modules
# named timing_sensitive: they run afterwards, alone and one at a time. --no-fail-fast: one failing
# test binary does not hide the ones after it.
cargo test --workspace --release --all-features --no-fail-fast -- --test-threads=4 --skip timing_sensitive:: 2>&1 |
  tee -a "$results" || status=1
cargo test --workspace --release --all-features --no-fail-fast -- --test-threads=1 timing_sensitive:: 2>&1 |
  tee -a "$results" || status=1
took "the tests"
# Both runs in one line (the second alone ends on a doc-test binary with nothing to run).
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "tests: %d passed, %d failed\n", p, f }' "$results"
if $times; then
  echo "the 15 slowest tests:"
  sed -nE 's/^test (.*) \.\.\. [A-Za-z]+ <([0-9.]+)s>$/\2 \1/p' "$results" | sort -rn | head -15 |
    awk '{ printf "  %7.1f s  %s\n", $1, $2 }'
  echo "time per test binary (both runs):"
  sed -nE 's/^test binary ([^:]+): ([0-9.]+) s$/\1 \2/p' "$results" |
    awk '{ t[$1] += $2 } END { for (b in t) printf "  %7.1f s  %s\n", t[b], b }' | sort -rn
  # A test's first name part is its file in tests/ (or its module in src/); its tests run four at a time.
  echo "test time summed per file (tests/<file>.rs, or a module of src/):"
  sed -nE 's/^test ([^:]+)::.* \.\.\. [A-Za-z]+ <([0-9.]+)s>$/\1 \2/p' "$results" |
    awk '{ t[$1] += $2 } END { for (f in t) printf "  %7.1f s  %s\n", t[f], f }' | sort -rn
fi
exit "$status"
