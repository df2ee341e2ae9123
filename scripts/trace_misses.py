#!/usr/bin/env python3
"""What delayed the plant: one recommended run traced on its CPU, each late wake-up explained.

Needs root (tracefs) and the project's .venv (the MCAP reader). Runs `scripts/run.sh --rt --no-build` with the
given options while tracing sched_switch, sched_wakeup, hrtimer and idle events of the real-time CPU (trace clock
"mono", the log's CLOCK_MONOTONIC), then, for every tick the plant woke for more than --late-us late, says what
the CPU did between the tick's nominal time and the wake-up:

  another task ran      a task other than the plant held the CPU (named: armrt's controller, a kernel thread...)
  vCPU not running      no event at all on the CPU, not even the idle loop's (which polls every ~250 µs): the
                        hypervisor had stopped it; "on a 100 ms boundary" when the stall ended within 1 ms of one
                        (the host's CPU-quota period)
  timer fired late      the CPU was idle and running, the timer interrupt came late

Example:  .venv/bin/python scripts/trace_misses.py --duration 20
"""
import argparse
import bisect
import collections
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
T = Path("/sys/kernel/tracing")
EVENTS = ["sched:sched_switch", "sched:sched_wakeup", "timer:hrtimer_expire_entry", "power:cpu_idle",
          "irq_vectors:local_timer_entry"]
LINE = re.compile(r"^\s*(\S+)-(\d+)\s+\[(\d+)\]\s+\S+\s+(\d+)\.(\d+): (\w+): (.*)$")


def write(name, value):
    (T / name).write_text(value)


def trace(cpu, run, duration, out):
    if not (T / "trace").exists():
        subprocess.run(["mount", "-t", "tracefs", "nodev", str(T)], check=True)
    write("tracing_on", "0")
    write("trace_clock", "mono")
    write("tracing_cpumask", format(1 << cpu, "x"))
    write("buffer_size_kb", "131072")
    write("trace", "")
    write("set_event", "\n".join(EVENTS) + "\n")
    write("tracing_on", "1")
    try:
        subprocess.run([str(ROOT / "scripts/run.sh"), "--rt", "--no-build", "--no-plot", "--run", run, "--duration",
                        str(duration), "--out", str(out)], check=True)
    finally:
        write("tracing_on", "0")
    return (T / "trace").read_text().splitlines()


def late_ticks(mcap, late_ns):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, m in reader.iter_decoded_messages(topics=["/armrt/tick"]):
            if m.nominal_ns and m.wake_ns - m.nominal_ns > late_ns:
                yield m.seq, m.nominal_ns, m.wake_ns


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--late-us", type=float, default=500.0)
    ap.add_argument("--out", default=str(ROOT / "target" / "trace-misses"))
    args = ap.parse_args()
    cpu = len(open("/proc/cpuinfo").read().split("processor\t:")) - 2
    run = "trace-misses"
    out = Path(args.out)
    lines = trace(cpu, run, args.duration, out)
    events = []
    for line in lines:
        m = LINE.match(line)
        if m:
            comm, _, _, s, us, name, rest = m.groups()
            events.append((int(s) * 10**9 + int(us) * 1000, comm, name, rest))
    times = [e[0] for e in events]
    causes = collections.Counter()
    previous_wake = 0
    for seq, nominal, wake in late_ticks(out / f"{run}.mcap", args.late_us * 1000):
        if nominal < previous_wake:
            continue  # catching up after the same stall
        previous_wake = wake
        window = events[bisect.bisect_left(times, nominal):bisect.bisect_right(times, wake)]
        others = sorted({e[1] for e in window if not e[1].startswith(("armrt-plant", "<idle>"))})
        gap_start = nominal
        for e in window:
            if e[0] > gap_start and e[0] - gap_start > 1_000_000:
                break
            gap_start = e[0]
        if others:
            cause = "another task ran: " + ", ".join(others)
        elif not window or wake - gap_start > 0.8 * (wake - nominal):
            boundary = min(wake % 100_000_000, 100_000_000 - wake % 100_000_000) < 1_000_000
            cause = "vCPU not running" + (" (ended on a 100 ms boundary)" if boundary else "")
        else:
            cause = "timer fired late"
        causes[cause] += 1
        print(f"tick {seq}: woke {(wake - nominal) / 1e3:.0f} µs late: {cause}")
    print("\nstalls by cause:", dict(causes) or "none")
    return 0


if __name__ == "__main__":
    sys.exit(main())
