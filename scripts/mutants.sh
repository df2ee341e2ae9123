#!/usr/bin/env bash
# Mutation testing of the math and timing modules (cargo-mutants): how many deliberate bugs the suite catches.
#
#   scripts/mutants.sh                       every file below (long: one to two hours on 2 cores)
#   scripts/mutants.sh src/report/timing.rs         one file
#   scripts/mutants.sh --iterate             only the mutants the last run missed, against the newest commit
#
# Not part of CI; mutates a clone of the last commit. Results per file in target/mutants/<file>/mutants.out (caught.txt, missed.txt, unviable.txt,
# timeout.txt), and a summary line per file at the end. The tests run are the in-process ones (unit tests and
# the test binary `inprocess`, the tests/ files that launch no process), built with the `mutants` profile of Cargo.toml: a mutant is
# caught when one of them fails. The plant's deadline and fallback decisions (src/node/plant.rs) are covered by
# process tests (tests/timing.rs, tests/faults.rs), too slow to run per mutant; its watchdog and the node runtime's
# tick order also run in-process (tests/node_runtime.rs, over the in-memory transport), which is in `inprocess`.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo-mutants >/dev/null || cargo install cargo-mutants --locked
iterate=()
if [ "${1:-}" = --iterate ]; then iterate=(--iterate); shift; fi
files=("$@")
[ ${#files[@]} -gt 0 ] || files=(src/report/timing.rs src/math/control.rs src/math/trajectory.rs src/math/box_qp.rs src/math/model.rs src/math/mpc.rs)
# A clone of the committed tree, mutated in place: one build cache for all files, and the work tree here is
# never touched.
out=$PWD/target/mutants
tree=$out/tree
if [ ${#iterate[@]} -gt 0 ] && [ -d "$tree/.git" ]; then
  git -C "$tree" pull --quiet "$PWD" HEAD  # keeps its build cache
else
  rm -rf "$tree" && mkdir -p "$out" && git clone --quiet . "$tree"
fi
cd "$tree"
targets=(lib inprocess)
for f in "${files[@]}"; do
  these=("${targets[@]}")
  case "$f" in src/math/mpc.rs|src/math/box_qp.rs) these+=(constrained_mpc) ;; esac
  cargo_args=()
  for t in "${these[@]}"; do
    if [ "$t" = lib ]; then cargo_args+=(--cargo-arg=--lib); else cargo_args+=(--cargo-arg=--test="$t"); fi
  done
  cargo mutants --in-place "${iterate[@]}" -f "$f" --profile mutants --timeout 120 --output "$out/$(basename "$f" .rs)" \
    "${cargo_args[@]}" \
    -- -- --skip pipeline --skip log_says --skip heap_allocation --skip options_are_checked --skip last_state || true
done
for f in "${files[@]}"; do
  d="$out/$(basename "$f" .rs)/mutants.out"
  printf '%-20s caught %4d  missed %4d  unviable %4d  timeout %4d\n' "$f" \
    "$(wc -l <"$d/caught.txt")" "$(wc -l <"$d/missed.txt")" "$(wc -l <"$d/unviable.txt")" "$(wc -l <"$d/timeout.txt")"
done
