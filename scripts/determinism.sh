#!/usr/bin/env bash
# Is a plant or controller of your own deterministic, and does it agree with armrt's reference?
#
#   scripts/determinism.sh --plant target/release/examples/euler_plant --scenario ii
#   scripts/determinism.sh --controller "python3 my_controller.py" --tolerance 1e-9
#
# Runs the pipeline in lockstep three times through scripts/run.sh with the options given (any run.sh option;
# --mode lockstep is added): twice as given, which must agree bit for bit, and once with armrt's own plant and
# controller in place of yours, the in-process reference's bits (tests/pipeline.rs shows that run equals
# armrt::study::sim::run bit for bit), which yours must match within --tolerance (default 0: bit for bit).
# --plant-args/--controller-args go to your process only (the reference runs armrt's with the other options).
# armrt diff prints where the logs part. Exit status: 0 deterministic and agreeing, 1 not, 2 bad options,
# 3 a run or a comparison failed (its output is printed).
set -uo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
tolerance=0 build=1 args=() reference_args=()
value() {  # option, remaining argument count: an option that takes a value needs one
  [ "$2" -ge 2 ] || { echo "determinism.sh: $1 needs a value" >&2; exit 2; }
}
while [ $# -gt 0 ]; do
  case "$1" in
    --tolerance) value "$1" $#; tolerance=$2; shift 2 ;;
    --plant|--controller|--plant-args|--controller-args) value "$1" $#; args+=("$1" "$2"); shift 2 ;;
    --mode) echo "determinism.sh: runs are lockstep; drop --mode" >&2; exit 2 ;;
    --run|--out) echo "determinism.sh: it names its runs itself; drop $1" >&2; exit 2 ;;
    --no-build) build=0; shift ;;
    -h|--help) sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) args+=("$1"); reference_args+=("$1"); shift ;;
  esac
done
if [ "$build" = 1 ]; then
  (cd "$here" && cargo build --release --quiet -p armrt-plant -p armrt-controller -p armrt-supervisor -p armrt-cli) || exit 3
fi
bin="${CARGO_TARGET_DIR:-$here/target}/release"
out=$(mktemp -d "${TMPDIR:-/tmp}/armrt-determinism.XXXXXX")
name="det$$"
run() {  # tag, run.sh options...
  local tag=$1; shift
  "$here/scripts/run.sh" --no-build --no-plot --no-rt --mode lockstep --run "$name-$tag" --out "$out" "$@" \
    >"$out/$tag.log" 2>&1
  local rc=$?
  if [ $rc -ne 0 ]; then
    echo "determinism.sh: run $tag failed (run.sh exit $rc); its output:" >&2
    cat "$out/$tag.log" >&2
    exit 3
  fi
}
run first "${args[@]}"
run second "${args[@]}"
run reference "${reference_args[@]}"
echo "two lockstep runs, bit for bit:"
"$bin/armrt" diff "$out/$name-first.mcap" "$out/$name-second.mcap" | sed 's/^/  /'
deterministic=${PIPESTATUS[0]}
[ "$deterministic" -le 1 ] || { echo "determinism.sh: armrt diff could not compare the logs" >&2; exit 3; }
echo "against the reference (armrt's plant and controller), tolerance $tolerance:"
"$bin/armrt" diff --tolerance "$tolerance" "$out/$name-first.mcap" "$out/$name-reference.mcap" | sed 's/^/  /'
agrees=${PIPESTATUS[0]}
[ "$agrees" -eq 2 ] && exit 2
[ "$agrees" -le 1 ] || { echo "determinism.sh: armrt diff could not compare the logs" >&2; exit 3; }
said() { [ "$1" -eq 0 ] && echo "$2" || echo "$3"; }
echo "determinism.sh: $(said "$deterministic" deterministic "NOT deterministic"), \
$(said "$agrees" "agrees with the reference" "differs from the reference") (logs in $out)"
[ "$deterministic" -eq 0 ] && [ "$agrees" -eq 0 ]
