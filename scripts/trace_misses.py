#!/usr/bin/env python3
"""What delayed the plant: one recommended run traced on its CPU, each late wake-up explained.

Needs root (tracefs) and the project's .venv (the MCAP reader). Runs `scripts/run.sh --rt --no-build` with the
given options while tracing sched_switch, sched_wakeup, hrtimer and idle events of the real-time CPU (trace clock
"mono", the log's CLOCK_MONOTONIC), then, for every tick the plant woke for more than --late-us late, says what
the CPU did between the tick's nominal time and the wake-up:

  another task ran      tasks other than the plant held the CPU for more than half the lateness (named, with
                        how long: armrt's controller, a kernel thread, another process...)
  vCPU not running      no event at all on the CPU for more than half the lateness, not even the idle loop's
                        (which polls every ~250 µs): the hypervisor had stopped it; "on a 100 ms boundary" when the stall ended within 1 ms of one
                        (the host's CPU-quota period)
  timer fired late      the CPU was idle and running, the timer interrupt came late

Example:  .venv/bin/python scripts/trace_misses.py --duration 20
"""
import argparse
import bisect
import collections
import os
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
    cpu = os.cpu_count() - 1  # run.sh --rt puts plant and controller on the last CPU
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
        lateness = wake - nominal
        lo, hi = bisect.bisect_left(times, nominal), bisect.bisect_right(times, wake)
        window = events[lo:hi]
        # Who held the CPU, and for how long, inside the window (from the sched_switch events; the task
        # running at its start is the last one switched to before it).
        running, since = None, nominal
        for e in reversed(events[:lo]):
            if e[2] == "sched_switch":
                running = re.search(r"next_comm=(.*?) next_pid", e[3]).group(1)
                break
        held = collections.Counter()
        for e in window:
            if e[2] == "sched_switch":
                if running:
                    held[running] += e[0] - since
                running, since = re.search(r"next_comm=(.*?) next_pid", e[3]).group(1), e[0]
        if running:
            held[running] += wake - since
        others = {c: t for c, t in held.items() if not c.startswith(("armrt-plant", "swapper"))}
        # The longest stretch without any event, not even the idle loop's (which polls every ~250 µs).
        stamps = [nominal] + [e[0] for e in window] + [wake]
        gap, gap_end = max((b - a, b) for a, b in zip(stamps, stamps[1:]))
        if gap > lateness / 2:
            boundary = min(gap_end % 100_000_000, 100_000_000 - gap_end % 100_000_000) < 1_000_000
            cause = "vCPU not running" + (" (ended on a 100 ms boundary)" if boundary else "")
        elif sum(others.values()) > lateness / 2:
            cause = "another task ran: " + ", ".join(
                f"{c} {t / 1e3:.0f} µs" for c, t in sorted(others.items(), key=lambda x: -x[1]))
        else:
            cause = "timer fired late"
        causes[cause] += 1
        print(f"tick {seq}: woke {(wake - nominal) / 1e3:.0f} µs late: {cause}")
    print("\nstalls by cause:", dict(causes) or "none")
    return 0


if __name__ == "__main__":
    sys.exit(main())
