#!/usr/bin/env bash
# Launch one armrt run: plant, controller and supervisor as three processes over iceoryx2.
#
#   scripts/run.sh                                  scenario (i), 1 kHz, realtime, 3 s
#   scripts/run.sh --scenario ii --mode lockstep --duration 5
#   scripts/run.sh --plant "python3 my_plant.py"    another plant process (gets --run/--rate/--mode/... appended)
#   scripts/run.sh --controller target/release/examples/pd_controller   another controller process
#   scripts/run.sh --live --duration 120             watch and steer it in Foxglove at ws://127.0.0.1:8765
#   scripts/run.sh --run R --here plant,supervisor --link-listen tcp/10.0.0.1:7447   host a of two (docs/distributed.md)
#   scripts/run.sh --run R --here controller --link-connect tcp/10.0.0.1:7447         host b
#   scripts/run.sh --join R --controller target/release/examples/pd_controller   replace run R's controller
#
# No child outlives the script. On Ctrl-C or SIGTERM every child is stopped (SIGTERM, then SIGKILL after 2 s).
# A dead plant or controller stops nobody: the plant brakes in safe mode, the supervisor records and reports
# (docs/protocol.md, "When a process dies"). A supervisor that dies without ending the run (a signal, a crash)
# stops the others at once. Exit status: see docs/usage.md, "Exit status".
set -uo pipefail

usage() {
  cat <<'EOF'
usage: scripts/run.sh [options]
  --scenario i|ii        seed scenario (default i)
  --theta0 A,B           initial joint angles, rad (overrides the scenario)
  --theta-d A,B          reference joint angles, rad (overrides the scenario)
  --duration S           simulated seconds (default 3)
  --rate HZ              tick rate (default 1000)
  --mode realtime|lockstep  (default realtime)
  --deadline-us US       torque deadline after its state (default: one period)
  --fallback hold|zero   torque when the answer is late or missing (default hold)
  --max-misses N         exit 6 if the run has more than N deadline misses
  --live [HOST:PORT]     serve the run live to Foxglove (WebSocket) and take setpoints and gains from it
                         (default 127.0.0.1:8765, this host only; see docs/live.md, "Watch it live")
  --steer-from MCAP      apply the accepted changes of an earlier (steered) run's log at the same ticks
  --config FILE          TOML config with [plant], [controller], [supervisor] sections (see configs/);
                         options given here override it
  --out DIR              folder for <run>.mcap and <run>.report.json (default runs)
  --run NAME             run name (default: a fresh one)
  --plant CMD            start CMD instead of the built-in plant (gets the [plant] section of --config as options)
  --plant-args "ARGS"    more options for the plant, e.g. "--torque-limit 50,50 --payload 0.2"
  --controller CMD       start CMD instead of the built-in controller (gets the [controller] section of --config
                         as options, and --run/--scenario/--theta0/--theta-d)
  --controller-args "ARGS"  more options for the controller, e.g. "--law constrained --horizon 20 --torque-limit 50,50"
  --rt                   the recommended real-time configuration, and fail if it is not permitted: plant and
                         controller on the last CPU under SCHED_FIFO 81 (plant, the clock master) and 80 (controller) with mlock
                         and that CPU kept out of idle states beyond polling, supervisor on CPU 0. The default when the user may use
                         SCHED_FIFO and mlock (root, or CAP_SYS_NICE + CAP_IPC_LOCK) and there are 2+ CPUs
  --no-rt                a plain run: normal priority, no pinning, no mlock
  --join RUN             start a controller into running run RUN, to take the place of its controller once that
                         one has left (SIGTERM) or died (docs/usage.md, "Swap a controller"); the run's
                         --scenario/--theta0/--theta-d/--config are taken from <out>/RUN.launch unless given
  --here ROLES           the roles that run on this host (comma-separated: plant,controller,supervisor; default all
                         three); the others run on other hosts, reached through armrt-link (docs/distributed.md).
                         Needs --run (the same on every host) and one of:
  --link-listen EP       this host's link listens on the Zenoh endpoint EP (e.g. tcp/10.0.0.1:7447)
  --link-connect EP      this host's link connects to another host's link at EP
  --link-mode MODE       peer (default; two hosts), router (the host the others connect to, three or more hosts)
                         or client (the others)
  --no-build             do not run cargo build first
  --no-plot              do not render the figures (armrt plot) after the run
  -h, --help             this text
EOF
}

root=$(cd "$(dirname "$0")/.." && pwd)
# Empty means "not given": the binaries' defaults (or the config file) apply.
scenario="" theta0="" theta_d="" duration="" rate="" mode="" deadline="" fallback="" config=""
out=runs run="" plant_cmd="" controller_cmd="" build=1 rt=auto max_misses="" plot=1 live="" steer_from=""
extra_plant=() extra_controller=() here=plant,controller,supervisor link_listen="" link_connect="" link_mode=peer
given_run=0 join=0
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=$2; shift 2 ;;
    --theta0) theta0=$2; shift 2 ;;
    --theta-d) theta_d=$2; shift 2 ;;
    --duration) duration=$2; shift 2 ;;
    --rate) rate=$2; shift 2 ;;
    --mode) mode=$2; shift 2 ;;
    --deadline-us) deadline=$2; shift 2 ;;
    --fallback) fallback=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --config) config=$2; shift 2 ;;
    --max-misses) max_misses=$2; shift 2 ;;
    --live)
      # An optional HOST:PORT: the next word unless it is another option.
      if [ $# -gt 1 ] && [[ $2 != --* ]]; then live=$2; shift 2; else live=127.0.0.1:8765; shift; fi ;;
    --steer-from) steer_from=$2; shift 2 ;;
    --run) run=$2; given_run=1; shift 2 ;;
    --here) here=$2; shift 2 ;;
    --join) run=$2; given_run=1; join=1; here=controller; shift 2 ;;
    --link-listen) link_listen=$2; shift 2 ;;
    --link-connect) link_connect=$2; shift 2 ;;
    --link-mode) link_mode=$2; shift 2 ;;
    --plant) plant_cmd=$2; shift 2 ;;
    --controller) controller_cmd=$2; shift 2 ;;
    --plant-args) read -r -a extra_plant <<<"$2"; shift 2 ;;
    --controller-args) read -r -a extra_controller <<<"$2"; shift 2 ;;
    --no-build) build=0; shift ;;
    --no-plot) plot=0; shift ;;
    --rt) rt=1; shift ;;
    --no-rt) rt=0; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "run.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
[ -n "$run" ] || run="run-$(date +%Y%m%d-%H%M%S)-$$"
# What a controller of this run is started with, for `--join`: the run's own choices, unless given again.
launch_file="$out/$run.launch"
if [ "$join" = 1 ] && [ -f "$launch_file" ]; then
  given=(scenario="$scenario" theta0="$theta0" theta_d="$theta_d" config="$config")
  # shellcheck source=/dev/null
  . "$launch_file"
  for kept in "${given[@]}"; do [ -n "${kept#*=}" ] && printf -v "${kept%%=*}" '%s' "${kept#*=}"; done
elif [ "$join" = 1 ]; then
  echo "run.sh: no $launch_file (was run $run started by run.sh with --out $out?): the controller gets only the options given here" >&2
fi
is_here() { [[ ",$here," == *",$1,"* ]]; }
[[ $here =~ ^[a-z,]+$ ]] || { echo "run.sh: --here takes roles separated by commas, no spaces: plant,controller,supervisor" >&2; exit 2; }
for role in ${here//,/ }; do
  case "$role" in plant|controller|supervisor) ;; *) echo "run.sh: --here: unknown role $role (plant, controller, supervisor)" >&2; exit 2 ;; esac
done
across=0
if [ "$join" = 0 ] && ! { is_here plant && is_here controller && is_here supervisor; }; then
  across=1
  [ "$given_run" = 1 ] || { echo "run.sh: --here needs --run NAME, the same on every host" >&2; exit 2; }
  [ -n "$link_listen$link_connect" ] || { echo "run.sh: --here needs --link-listen or --link-connect (docs/distributed.md)" >&2; exit 2; }
fi

# May this user run the recommended configuration? SCHED_FIFO at the plant's priority, enough lockable
# memory for mlockall (a process locks about 14 MB), and a CPU for the supervisor besides the real-time one.
rt_permitted() {
  [ "$(nproc)" -ge 2 ] || { why="one CPU only"; return 1; }
  chrt -f 81 true 2>/dev/null || { why="SCHED_FIFO not permitted"; return 1; }
  # CAP_IPC_LOCK (bit 14 of the effective capabilities; root has it) lifts the mlock limit.
  local caps memlock; caps=$(awk '/^CapEff/ {print $2}' /proc/self/status 2>/dev/null)
  [ -n "$caps" ] && (( (0x$caps >> 14) & 1 )) && return 0
  memlock=$(ulimit -l)
  [ "$memlock" = unlimited ] || [ "$memlock" -ge 65536 ] || { why="mlock limit ${memlock} kB"; return 1; }
}
why=""
if [ "$rt" = auto ]; then
  if rt_permitted; then rt=1; else rt=0; fi
  if [ "$rt" = 0 ]; then
    echo "run.sh: unprivileged run ($why): no SCHED_FIFO, pinning or mlock, so the OS may wake the plant late and a few deadline misses are likely (docs/timing.md); run as root (or with CAP_SYS_NICE and CAP_IPC_LOCK) for the real-time configuration" >&2
  fi
elif [ "$rt" = 1 ] && ! rt_permitted; then
  echo "run.sh: --rt is not permitted here ($why); run as root, or use --no-rt" >&2; exit 2
fi
if [ "$rt" = 1 ]; then
  echo "run.sh: real-time configuration: plant and controller on CPU $(( $(nproc) - 1 )) under SCHED_FIFO 81 (plant) / 80 (controller) with mlock and idle polling on that CPU, supervisor on CPU 0 (--no-rt for a plain run; a --plant or --controller command gets none of it unless given in --plant-args/--controller-args)" >&2
elif [ -z "$why" ]; then
  echo "run.sh: plain run (--no-rt): normal priority, no pinning, no mlock" >&2
fi

if [ "$build" = 1 ]; then
  # The link (Zenoh) only for a run across hosts: it is most of a first build.
  packages=(-p armrt-plant -p armrt-controller -p armrt-supervisor -p armrt-cli)
  [ "$across" = 1 ] && packages+=(-p armrt-link)
  # The live view (Foxglove's server) only for a run that serves it.
  [ -n "$live" ] && packages+=(--features armrt-supervisor/live)
  echo "run.sh: building the release binaries (cargo build --release ${packages[*]}; a first build takes a few minutes)" >&2
  (cd "$root" && cargo build --release "${packages[@]}") || {
    echo "run.sh: build failed (cargo's messages above); nothing was started" >&2; exit 1; }
fi
bin="${CARGO_TARGET_DIR:-$root/target}/release"

common=(--run "$run")
[ -n "$config" ] && common+=(--config "$config")
[ -n "$scenario" ] && common+=(--scenario "$scenario")
[ -n "$theta0" ] && common+=(--theta0 "$theta0")
[ -n "$theta_d" ] && common+=(--theta-d "$theta_d")
plant_args=("${common[@]}")
[ -n "$rate" ] && plant_args+=(--rate "$rate")
[ -n "$mode" ] && plant_args+=(--mode "$mode")
[ -n "$fallback" ] && plant_args+=(--fallback "$fallback")
[ -n "$deadline" ] && plant_args+=(--deadline-us "$deadline")

supervisor_prefix=() controller_rt=() plant_rt=()
if [ "$rt" = 1 ]; then
  last_cpu=$(( $(nproc) - 1 ))
  supervisor_prefix=(taskset -c 0)
  # Only the real-time CPU polls when idle (the plant holds its resume latency at 0; the controller shares
  # the CPU): a global cpu_dma_latency 0 made both vCPUs poll, and this VM's host then stalled it for
  # 5-20 ms at every 100 ms CPU-quota period (docs/timing.md).
  # The plant, the clock master that applies the fallback and runs the watchdog, above the controller: a
  # controller that overruns is preempted at the next tick instead of keeping the plant from waking.
  controller_rt=(--cpu "$last_cpu" --priority 80 --mlock)
  plant_rt=(--cpu "$last_cpu" --priority 81 --mlock --cpu-resume-latency 0)
  # The plant writes the old value back when it exits; if it is killed, this does.
  resume_file=/sys/devices/system/cpu/cpu$last_cpu/power/pm_qos_resume_latency_us
  resume_before=""
  read -r resume_before 2>/dev/null < "$resume_file" || true
  # `read`, not $(cat): a command substitution in the EXIT trap, after `wait -n -p` had reaped the children,
  # once made bash print "wait_for: No record of process <plant pid>".
  restore_resume() {
    local now=""
    [ -n "$resume_before" ] || return 0
    read -r now 2>/dev/null < "$resume_file" || true
    [ "$now" != "$resume_before" ] && echo "$resume_before" > "$resume_file" 2>/dev/null
    return 0
  }
  trap restore_resume EXIT
fi

supervisor_args=(--run "$run" --out "$out")
[ -n "$config" ] && supervisor_args+=(--config "$config")
[ -n "$duration" ] && supervisor_args+=(--duration "$duration")
[ -n "$max_misses" ] && supervisor_args+=(--max-misses "$max_misses")
[ -n "$live" ] && supervisor_args+=(--live "$live")
[ -n "$steer_from" ] && supervisor_args+=(--steer-from "$steer_from")
if [ "$across" = 1 ]; then
  # A peer elsewhere lives while its samples come; a controller elsewhere has a clock of its own, so the plant
  # judges each torque by when it arrives (docs/timing.md, "Across hosts").
  is_here plant || supervisor_args+=(--remote plant)
  is_here controller || { supervisor_args+=(--remote controller); plant_args+=(--torque-clock arrival); }
fi

pids=() names=()
launch() {
  local name=$1; shift
  "$@" &
  pids+=($!) names+=("$name")
}

declare -A rc_of=()   # exit status of each child that has been waited for
name_of() { local i; for i in "${!pids[@]}"; do [ "${pids[$i]}" = "$1" ] && echo "${names[$i]}"; done; }
# A child that has exited but not been waited for is a zombie: kill -0 still succeeds on it.
running() {
  [ -z "${rc_of[$1]:-}" ] && kill -0 "$1" 2>/dev/null || return 1
  local stat
  stat=$(cat "/proc/$1/stat" 2>/dev/null) || return 1
  stat=${stat##*) }  # the state follows the command name, which may contain spaces
  [ "${stat%% *}" != Z ]
}
describe() {  # "exit 3" or "killed by SIGKILL"
  if [ "$1" -gt 128 ]; then echo "killed by SIG$(kill -l $(($1 - 128)) 2>/dev/null || echo $(($1 - 128)))"; else echo "exit $1"; fi
}

stop_all() {
  local p
  for p in "${pids[@]}"; do running "$p" && kill -TERM "$p" 2>/dev/null; done
  local waited=0
  while [ $waited -lt 20 ]; do
    local alive=0
    for p in "${pids[@]}"; do running "$p" && alive=1; done
    [ $alive = 0 ] && return
    sleep 0.1; waited=$((waited + 1))
  done
  for p in "${pids[@]}"; do running "$p" && kill -KILL "$p" 2>/dev/null; done
}

interrupted=0
trap 'interrupted=1' INT TERM
# A closed stdout or stderr (`run.sh | head`) must not kill the script before it has stopped its children.
trap '' PIPE

link_pid=""
if [ "$across" = 1 ]; then
  link_args=(--run "$run" --here "$here" --mode "$link_mode")
  [ -n "$link_listen" ] && link_args+=(--listen "$link_listen")
  [ -n "$link_connect" ] && link_args+=(--connect "$link_connect")
  "$bin/armrt-link" "${link_args[@]}" &
  link_pid=$!
  stop_link() {  # SIGINT, then SIGKILL after 2 s, as stop_all does
    [ -n "$link_pid" ] || return 0
    kill -INT "$link_pid" 2>/dev/null
    local waited=0
    while kill -0 "$link_pid" 2>/dev/null && [ $waited -lt 20 ]; do sleep 0.1; waited=$((waited + 1)); done
    kill -KILL "$link_pid" 2>/dev/null
    wait "$link_pid" 2>/dev/null
    link_pid=""
    return 0
  }
  trap 'stop_link; restore_resume 2>/dev/null; true' EXIT
fi

if is_here supervisor; then
  mkdir -p "$out" && printf 'scenario=%q theta0=%q theta_d=%q config=%q\n' "$scenario" "$theta0" "$theta_d" "$config" \
    > "$launch_file" 2>/dev/null || true
fi
is_here supervisor && launch supervisor "${supervisor_prefix[@]}" "$bin/armrt-supervisor" "${supervisor_args[@]}"
# Another plant or controller gets every choice spelled out, defaults included, so it needs no armrt defaults of
# its own: the defaults, then the config's section (checked against the built-in process's options), then the
# command line's choices; where an option repeats, the last one counts. Real-time options are not added: give
# them with --plant-args/--controller-args if the process takes them (the Rust kit's processes do).
spelled_out() {  # role: fills `custom` for armrt-<role>
  custom=(--run "$run" --scenario i)
  [ "$1" = plant ] && custom+=(--rate 1000 --mode realtime --fallback hold)
  if [ -n "$config" ]; then
    local from_config
    from_config=$("$bin/armrt-$1" --run "$run" --config "$config" --config-as-args) || {
      echo "run.sh: cannot read [$1] of $config" >&2; stop_all; exit 2; }
    [ -n "$from_config" ] && mapfile -t -O "${#custom[@]}" custom <<<"$from_config"
  fi
  [ -n "$scenario" ] && custom+=(--scenario "$scenario")
  [ -n "$theta0" ] && custom+=(--theta0 "$theta0")
  [ -n "$theta_d" ] && custom+=(--theta-d "$theta_d")
  if [ "$1" = plant ]; then
    [ -n "$rate" ] && custom+=(--rate "$rate")
    [ -n "$mode" ] && custom+=(--mode "$mode")
    [ -n "$fallback" ] && custom+=(--fallback "$fallback")
    [ -n "$deadline" ] && custom+=(--deadline-us "$deadline")
    # The controller's clock is another host's: the plant judges by arrival (the Python kit does).
    [ "$across" = 1 ] && ! is_here controller && custom+=(--torque-clock arrival)
  fi
  return 0
}
if ! is_here controller; then
  :
elif [ -n "$controller_cmd" ]; then
  spelled_out controller
  launch controller bash -c "exec $controller_cmd \"\$@\"" controller "${custom[@]}" "${extra_controller[@]}"
else
  launch controller "$bin/armrt-controller" "${common[@]}" "${controller_rt[@]}" "${extra_controller[@]}"
fi
if ! is_here plant; then
  :
elif [ -n "$plant_cmd" ]; then
  spelled_out plant
  launch plant bash -c "exec $plant_cmd \"\$@\"" plant "${custom[@]}" "${extra_plant[@]}"
else
  launch plant "$bin/armrt-plant" "${plant_args[@]}" "${plant_rt[@]}" "${extra_plant[@]}"
fi
started=""
for i in "${!pids[@]}"; do started+="${started:+, }${names[$i]} pid ${pids[$i]}"; done
echo "run.sh: run $run: $started${link_pid:+, link pid $link_pid}" >&2

# The processes keep the safety design themselves (docs/protocol.md, "When a process dies"): a dead controller
# leaves the plant braking in safe mode and the supervisor recording, a dead plant ends the run through the
# supervisor. So a child's death stops nobody, except the supervisor's: without it nothing records or ends
# the run. After the supervisor has ended, the others get GRACE_S to finish (it sent them Stop).
GRACE_S=6
timer=""
while :; do
  if [ "$interrupted" = 1 ]; then
    stop_all
    break
  fi
  waiting=()
  for p in "${pids[@]}"; do [ -z "${rc_of[$p]:-}" ] && waiting+=("$p"); done
  [ ${#waiting[@]} -gt 0 ] || break
  finished=""
  wait -n -p finished "${waiting[@]}" ${timer:+"$timer"} 2>/dev/null
  rc=$?
  if [ "$interrupted" = 1 ]; then
    stop_all
    break
  fi
  if [ -z "${finished:-}" ]; then
    # No child reported: a signal (handled above) or none of them is ours any more.
    [ "$rc" = 127 ] && { stop_all; break; }
    continue
  fi
  if [ "$finished" = "$timer" ]; then
    echo "run.sh: still running ${GRACE_S} s after the supervisor ended: stopping them" >&2
    timer=""
    stop_all
    break
  fi
  rc_of[$finished]=$rc
  name=$(name_of "$finished")
  [ "$rc" -ne 0 ] && echo "run.sh: the $name ended: $(describe "$rc")" >&2
  if [ "$rc" = 2 ] || [ "$rc" = 126 ] || [ "$rc" = 127 ]; then
    # Bad input, or a --plant command that cannot be run: the run cannot happen; nobody need wait for it.
    stop_all
    break
  fi
  if [ "$name" = supervisor ]; then
    # It sends Stop when it ends a run (0) and after a dead peer (3), a full disk (4) or a blown budget (6);
    # after anything else (killed, transport failure, crash) the others are on their own.
    if ! [[ " 0 3 4 6 " == *" $rc "* ]]; then
      echo "run.sh: nothing records or ends run $run without the supervisor: stopping the plant and the controller" >&2
      stop_all
      break
    fi
    sleep "$GRACE_S" &
    timer=$!
  fi
done
[ -n "$timer" ] && kill "$timer" 2>/dev/null
# Collect the exit codes of whatever was stopped.
for p in "${pids[@]}"; do
  [ -n "${rc_of[$p]:-}" ] && continue
  wait "$p" 2>/dev/null
  rc_of[$p]=$?
done

# Exit status: 2 if any process refused its input (nothing ran); otherwise the supervisor's, which names the run's outcome (a dead controller is 3 there too); a supervisor
# killed by a signal is a dead peer (3); after a supervisor that succeeded, the first failure of the others
# (a signal death again counts as 3).
status=0 failed=""
[ -n "$link_pid" ] && stop_link
for i in "${!pids[@]}"; do [[ " 2 126 127 " == *" ${rc_of[${pids[$i]}]} "* ]] && status=2; done
for i in "${!pids[@]}"; do
  rc=${rc_of[${pids[$i]}]}
  [ "$rc" -eq 0 ] && continue
  failed+="${failed:+, }${names[$i]} ($(describe "$rc"))"
  if [ "$status" = 0 ]; then
    if [ "$rc" -gt 128 ]; then status=3; else status=$rc; fi
  fi
done

if [ "$plot" = 1 ] && [ -f "$out/$run.mcap" ]; then
  "$bin/armrt" plot "$out/$run.mcap" --out "$out/$run-figures" || echo "run.sh: figures could not be rendered" >&2
fi
if [ "$status" -ne 0 ]; then
  echo "run.sh: run $run failed: $failed" >&2
  exit "$status"
fi
[ "$interrupted" = 1 ] && echo "run.sh: run $run stopped by signal; log and report are complete up to the stop" >&2
exit 0
