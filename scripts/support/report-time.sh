#!/usr/bin/env bash
# Cargo runner for `scripts/test.sh --times`: runs a test binary with libtest's per-test wall time, and
# prints the binary's own wall time after it. Doc tests do not go through it.
start=$(date +%s%N)
RUSTC_BOOTSTRAP=1 "$@" -Z unstable-options --report-time
status=$?
name=$(basename "$1")
tenths=$(( ($(date +%s%N) - start) / 100000000 ))
printf 'test binary %s: %d.%d s\n' "${name%-*}" $((tenths / 10)) $((tenths % 10))
exit "$status"
