#!/usr/bin/env bash
# Mutation testing of the math and timing modules (cargo-mutants): how many deliberate bugs the suite catches.
#
#   scripts/mutants.sh                       every file below (long: about an hour or more on 2 cores)
#   scripts/mutants.sh src/timing.rs         one file
#
# Not part of CI. Results per file in target/mutants/<file>/mutants.out (caught.txt, missed.txt, unviable.txt,
# timeout.txt), and a summary line per file at the end.
# The tests run are the in-process ones (unit tests and the tests/ files that launch no process), in the
# debug profile: a mutant is caught when one of them fails.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo-mutants >/dev/null || cargo install cargo-mutants --locked
files=("$@")
[ ${#files[@]} -gt 0 ] || files=(src/model.rs src/control.rs src/timing.rs src/trajectory.rs src/box_qp.rs src/mpc.rs)
fast_tests=(--lib --test model --test control --test reference --test trajectory --test plant_model --test parsing_props
  --test mpc_prediction)
for f in "${files[@]}"; do
  tests=("${fast_tests[@]}")
  # The constrained MPC's in-process tests take about 25 s in the debug profile: only for its own files.
  case "$f" in src/mpc.rs|src/box_qp.rs) tests+=(--test constrained_mpc) ;; esac
  cargo mutants -f "$f" -j 1 --timeout 240 --output "target/mutants/$(basename "$f" .rs)" \
    -- -p armrt "${tests[@]}" \
    -- --skip pipeline --skip log_says --skip heap_allocation --skip options_are_checked --skip last_state || true
done
for f in "${files[@]}"; do
  d="target/mutants/$(basename "$f" .rs)/mutants.out"
  printf '%-20s caught %4d  missed %4d  unviable %4d  timeout %4d\n' "$f" \
    "$(wc -l <"$d/caught.txt")" "$(wc -l <"$d/missed.txt")" "$(wc -l <"$d/unviable.txt")" "$(wc -l <"$d/timeout.txt")"
done
