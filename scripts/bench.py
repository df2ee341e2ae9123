#!/usr/bin/env python3
"""armrt benchmark: the pipeline against baselines measured in the same run on the same machine.

Run through scripts/bench.sh (which builds and installs cyclictest and stress-ng). Standard library only.
Prints one Markdown table (plus the target checks) and writes the same figures as JSON.

Every armrt and ping-pong row runs with mlockall and the real-time CPU kept out of idle states beyond polling
(--cpu-resume-latency 0 on that CPU only); cyclictest runs with its defaults (-m, and /dev/cpu_dma_latency held at
0, which makes every CPU poll).
Placement on a 2-CPU machine (the recommended configuration, see docs/timing.md, "The recommended configuration"):
  plant   CPU 1, SCHED_FIFO 81          controller (block) CPU 1, SCHED_FIFO 80 (below the plant, the
                                        clock master: an overrunning controller cannot delay its wake-up)
  supervisor CPU 0, normal priority     controller (spin)  CPU 0, normal priority (a FIFO spinner would
                                                            starve the logger on a 2-CPU machine)
"""
import argparse
import json
import os
import platform
import re
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release"
OUT = ROOT / "target" / "bench"

PLANT_CPU, OTHER_CPU = 1, 0
# Lockstep rows: this many runs with logging on and off each, alternated.
LOCK_REPEATS = 3
PLANT_PRIO, CTRL_PRIO = 81, 80
# --plant CMD / --controller CMD: a process of the user's in place of armrt's (split with shlex). It gets the
# run's options and is placed by taskset and chrt from outside, the way armrt's own processes place
# themselves, so it needs no real-time options of its own (it is not mlocked unless it does so itself).
CUSTOM = {"plant": None, "controller": None}
# Another build's armrt-plant, with the same options and placement (a before/after pair of a change to its tick).
BINARY = {}


def us(ns):
    return None if ns is None else round(ns / 1000.0, 1)


def percentiles_from_histogram(hist):
    """cyclictest histogram {µs: count} → percentiles in ns."""
    total = sum(hist.values())
    if total == 0:
        return {}
    keys = sorted(hist)
    out = {"count": total, "min": keys[0] * 1000, "max": keys[-1] * 1000}
    for name, q in [("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p999", 0.999)]:
        target, acc = q * total, 0
        for k in keys:
            acc += hist[k]
            if acc >= target:
                out[name] = k * 1000
                break
    return out


def cyclictest(period_us, seconds):
    loops = int(seconds * 1e6 / period_us)
    cmd = ["cyclictest", "-q", "-m", "-p", str(PLANT_PRIO), "-a", str(PLANT_CPU), "-t", "1",
           "-i", str(period_us), "-l", str(loops), "-h", "20000"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    hist = {}
    max_us = None
    for line in out.splitlines():
        m = re.match(r"^(\d{6})\s+(\d+)", line)
        if m:
            if int(m.group(2)):
                hist[int(m.group(1))] = int(m.group(2))
        m = re.match(r"^# Max Latencies:\s+(\d+)", line)
        if m:
            max_us = int(m.group(1))
    p = percentiles_from_histogram(hist)
    if max_us is not None:
        p["max"] = max_us * 1000
    return p


def cyclictest_late_loops(period_us, seconds, threshold_us):
    """cyclictest -v: the loop numbers whose latency exceeded threshold_us, and the loop count."""
    loops = int(seconds * 1e6 / period_us)
    cmd = ["cyclictest", "-q", "-m", "-v", "-p", str(PLANT_PRIO), "-a", str(PLANT_CPU), "-t", "1",
           "-i", str(period_us), "-l", str(loops)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    late = []
    for line in out.splitlines():
        m = re.match(r"^\s*\d+:\s*(\d+):\s*(\d+)\s*$", line)
        if m and int(m.group(2)) > threshold_us:
            late.append(int(m.group(1)))
    return late, loops


def bursts(ticks):
    """Start ticks of runs of consecutive ticks (a stall makes several consecutive late wake-ups)."""
    starts, prev = [], None
    for k in sorted(ticks):
        if prev is None or k > prev + 1:
            starts.append(k)
        prev = k
    return starts


def phase_share(starts, period=100, window=6):
    """Largest share of bursts whose start lies within ±window ticks of one phase (mod period ticks): 1.0 when
    every burst is locked to one phase (a periodic disturbance), about (2·window+1)/period for random ones."""
    if not starts:
        return 0.0
    best = 0
    for p in range(period):
        n = sum(1 for s in starts if min((s - p) % period, (p - s) % period) <= window)
        best = max(best, n)
    return best / len(starts)


def memory_text(m):
    def one(name, p):
        return f"{name} {p['vm_lck_kb'] / 1024:.1f}/{p['vm_rss_kb'] / 1024:.1f}" if p else f"{name} ?"
    shm = m.get("shm_kb")
    return (f"locked/resident MB: {one('plant', m.get('plant'))}, {one('controller', m.get('controller'))}, "
            f"{one('supervisor', m.get('supervisor'))}; /dev/shm {shm / 1024:.1f} MB" if shm is not None else "")


def run_procs(specs, timeout=120):
    """Start processes, wait for all; returns [(returncode, stdout, stderr, cpu_s)]."""
    procs = []
    for cmd in specs:
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        time.sleep(0.05)
    results = {}
    deadline = time.time() + timeout
    pending = {p.pid: p for p in procs}
    while pending and time.time() < deadline:
        pid, status, rusage = os.wait4(-1, os.WNOHANG)
        if pid == 0:
            time.sleep(0.01)
            continue
        if pid in pending:
            results[pid] = (os.waitstatus_to_exitcode(status), rusage.ru_utime + rusage.ru_stime)
            del pending[pid]
    for p in pending.values():
        p.kill()
        results[p.pid] = (-9, 0.0)
    out = []
    for p in procs:
        stdout, stderr = p.communicate()
        rc, cpu = results[p.pid]
        out.append((rc, stdout, stderr, cpu))
    return out


def pingpong(tag, wait, ping_cpu, pong_cpu, samples, period_us, fifo):
    run = f"bench-pp-{tag}-{os.getpid()}"
    pp = str(BIN / "examples" / "pingpong")
    pong = [pp, "--role", "pong", "--run", run, "--wait", wait, "--cpu", str(pong_cpu), "--samples", str(samples)]
    ping = [pp, "--role", "ping", "--run", run, "--wait", wait, "--cpu", str(ping_cpu), "--samples", str(samples),
            "--period-us", str(period_us), "--cpu-resume-latency", "0"]
    if pong_cpu != ping_cpu:
        pong += ["--cpu-resume-latency", "0"]
    if fifo:
        pong += ["--priority", str(CTRL_PRIO)]
        ping += ["--priority", str(PLANT_PRIO)]
    (rc1, _, e1, cpu_pong), (rc2, o2, e2, cpu_ping) = run_procs([pong, ping])
    if rc1 or rc2:
        raise RuntimeError(f"pingpong {tag} failed: {e1} {e2}")
    result = json.loads(o2.strip().splitlines()[-1])
    result["cpu_s"] = {"ping": round(cpu_ping, 3), "pong": round(cpu_pong, 3)}
    return result


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_stalled_client(port, stall_s):
    """tests/live_client/stalled_client.py once the live view listens: it subscribes to every channel and
    reads nothing for `stall_s`."""
    deadline = time.time() + 20
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.02)
    script = ROOT / "tests" / "live_client" / "stalled_client.py"
    return subprocess.Popen([sys.executable, str(script), f"ws://127.0.0.1:{port}", str(stall_s)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def armrt(tag, mode, rate, wait, seconds, record=True, load=False, plant_extra=(), controller_extra=(),
          live=None, keep_log=False):
    run = f"bench-{tag}-{os.getpid()}"
    out_dir = OUT / "runs"
    out_dir.mkdir(parents=True, exist_ok=True)
    plant = [BINARY.get("plant") or str(BIN / "armrt-plant"), "--run", run, "--mode", mode, "--rate", str(rate),
             "--cpu", str(PLANT_CPU), "--priority", str(PLANT_PRIO), "--mlock", "--wait", wait,
             "--cpu-resume-latency", "0", *plant_extra]
    if CUSTOM["plant"]:
        plant = ["taskset", "-c", str(PLANT_CPU), "chrt", "-f", str(PLANT_PRIO), *CUSTOM["plant"],
                 "--run", run, "--mode", mode, "--rate", str(rate), *plant_extra]
    controller_cpu, controller_prio = (PLANT_CPU, CTRL_PRIO) if wait == "block" else (OTHER_CPU, None)
    controller = [str(BIN / "armrt-controller"), "--run", run, "--wait", wait, "--mlock", *controller_extra,
                  "--cpu", str(controller_cpu)]
    if controller_prio:
        controller += ["--priority", str(controller_prio)]
    if CUSTOM["controller"]:
        placed = ["taskset", "-c", str(controller_cpu)]
        if controller_prio:
            placed += ["chrt", "-f", str(controller_prio)]
        controller = [*placed, *CUSTOM["controller"], "--run", run, *controller_extra]
    # Realtime: a spinning controller gets CPU 0 to itself and the logger goes to the plant's CPU, below the
    # plant's priority: sharing CPU 0 with the logger put its s2a p99 at 45-51 µs, alone 4.7-4.9 µs
    # (docs/timing.md). In lockstep the plant spins on CPU 1 itself, so the logger stays on CPU 0.
    sup_cpu = PLANT_CPU if (wait == "spin" and mode == "realtime") else OTHER_CPU
    supervisor = ["taskset", "-c", str(sup_cpu), (CUSTOM.get("supervisor") or [str(BIN / "armrt-supervisor")])[0], "--run", run,
                  "--duration", str(seconds), "--out", str(out_dir), "--quiet"]
    if not record:
        supervisor.append("--no-record")
    port = free_port() if live else None
    if live:
        supervisor += ["--live", f"127.0.0.1:{port}"]
    client, client_thread = {}, None
    if live == "stalled":
        # Started beside the run (its start waits for the port): reads nothing for the whole run.
        client_thread = threading.Thread(
            target=lambda: client.setdefault("p", start_stalled_client(port, seconds + 5)), daemon=True)
        client_thread.start()
    stress = None
    if load:
        stress = subprocess.Popen(["stress-ng", "--cpu", "2", "--timeout", f"{int(seconds) + 5}s", "--quiet"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(0.5)
    try:
        results = run_procs([supervisor, controller, plant])
    finally:
        if stress:
            stress.terminate()
            stress.wait()
    failed = [f"{name} exited {rc}: {err.strip()}" for (rc, _, err, _), name
              in zip(results, ["supervisor", "controller", "plant"]) if rc != 0]
    if failed:
        raise RuntimeError(f"{tag}: " + "; ".join(failed))
    report = json.loads((out_dir / f"{run}.report.json").read_text())
    report["cpu_s"] = {n: round(r[3], 3) for n, r in zip(["supervisor", "controller", "plant"], results)}
    if client_thread:
        client_thread.join(timeout=30)
        stdout, _ = client["p"].communicate(timeout=30)
        events = [json.loads(line) for line in stdout.splitlines()]
        stalled = next(e for e in events if e["event"] == "stalled")
        resumed = next(e for e in events if e["event"] == "resumed")
        report["live_client"] = {"channels": stalled["channels"],
                                 "joint_states_received": resumed["received"].get("/joint_state", [0])[0]}
    mcap = out_dir / f"{run}.mcap"
    if keep_log:
        report["kept_log"] = str(mcap)
    elif mcap.exists():
        mcap.unlink()
    return report


def replay_rate(ticks, repeats):
    """armrt replay's pace on the log of a lockstep run of `ticks` ticks (block, full logging), against that
    run's own: the replayer in the plant's place (CPU 1, SCHED_FIFO 80) and armrt-controller as in the run."""
    r = armrt("replay-source", "lockstep", 1000, "block", ticks / 1000, keep_log=True)
    log = Path(r["kept_log"])
    run_rate = r["ticks_recorded"] / r["wall_s"]
    controller = f"{BIN / 'armrt-controller'} --cpu {PLANT_CPU} --priority {CTRL_PRIO} --mlock"
    rates, lines = [], []
    for i in range(repeats):
        out = subprocess.run(["taskset", "-c", str(PLANT_CPU), "chrt", "-f", str(PLANT_PRIO),
                              str(BIN / "armrt"), "replay", str(log), "--controller", controller,
                              "--run", f"bench-replay-{os.getpid()}-{i}", "--out", str(OUT / "runs")],
                             capture_output=True, text=True, timeout=600)
        if out.returncode != 0:
            raise RuntimeError(f"armrt replay exited {out.returncode}: {out.stdout}{out.stderr}")
        line = next(l for l in out.stdout.splitlines() if l.startswith("replayed "))
        rates.append(float(line.split(": ")[1].split()[0]))
        lines.append(next(l for l in out.stdout.splitlines() if l.startswith("compared ")))
        for f in (OUT / "runs").glob(f"bench-replay-{os.getpid()}-{i}*"):
            f.unlink()
    log.unlink()
    rates.sort()
    return {"ticks": r["ticks_recorded"], "lockstep_ticks_per_s": run_rate, "replay_ticks_per_s": rates,
            "replay_median": rates[len(rates) // 2], "compared": lines}


def sweep_throughput(scale):
    """The sweep's pace (python -m armrt.sweep, whole commands): in-process on 1 and 2 jobs, as processes, and on a
    one-machine Ray cluster of 2 workers; beside the in-process reference loop measured in the same run."""
    python = ROOT / ".venv" / "bin" / "python"
    work = OUT / f"sweep-{os.getpid()}"
    work.mkdir(parents=True, exist_ok=True)
    ref = json.loads(subprocess.run([str(BIN / "examples" / "reference_rate")], capture_output=True, text=True,
                                    check=True).stdout)
    result = {"reference_ticks_per_s": ref["ticks_per_s"], "rows": []}

    def one(tag, points, duration, extra):
        name = f"bench-{tag}-{os.getpid()}"
        side = int(points ** 0.5)
        file = work / f"{name}.toml"
        file.write_text(f'name = "{name}"\nduration = {duration}\n[grid]\n'
                        f"payload = {{from = 0.0, to = 0.5, steps = {side}}}\n"
                        f"miss_rate = {{from = 0.0, to = 0.1, steps = {points // side}}}\n")
        began = time.monotonic()
        subprocess.run([str(python), "-m", "armrt.sweep", str(file), "--out", str(work / name), "--quiet", "--fresh",
                        "--armrt", str(BIN / "armrt"), *extra], cwd=ROOT, check=True, capture_output=True)
        wall = time.monotonic() - began
        ticks = points * round(duration * 1000)
        r = {"tag": tag, "points": points, "ticks": ticks, "wall_s": wall, "runs_per_s": points / wall,
             "ticks_per_s": ticks / wall}
        result["rows"].append(r)
        return r

    n = max(16, int(256 * scale))
    one("in-process-1-job", n, 60, ["--jobs", "1"])
    one("in-process-2-jobs", n, 60, ["--jobs", "2"])
    one("processes-1-job", max(4, int(16 * scale)), 2, ["--processes", "--jobs", "1"])
    ray = ROOT / ".venv" / "bin" / "ray"
    if ray.exists():
        port = 20000 + os.getpid() % 20000
        subprocess.run([str(ray), "start", "--head", "--node-ip-address", "127.0.0.1", "--num-cpus", "2",
                        "--include-dashboard", "false", "--disable-usage-stats", f"--port={port}",
                        f"--temp-dir=/tmp/armrt-ray-bench-{os.getpid()}"], check=True, capture_output=True)
        try:
            one("ray-2-workers", n, 60, ["--ray", f"127.0.0.1:{port}"])
        finally:
            subprocess.run([str(ray), "stop", "--force"], capture_output=True)
    for f in work.rglob("*"):
        if f.is_file():
            f.unlink()
    return result


def rss_kb(pid):
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def slope_per_min(samples):
    """Least-squares slope of [(t_s, kB)] in kB per minute."""
    n = len(samples)
    if n < 2:
        return None
    mt = sum(t for t, _ in samples) / n
    mv = sum(v for _, v in samples) / n
    var = sum((t - mt) ** 2 for t, _ in samples)
    return 60.0 * sum((t - mt) * (v - mv) for t, v in samples) / var if var else None


def rss_slope(seconds, supervisor_args=()):
    """A recommended 1 kHz run with recording, each process's VmRSS sampled every second: the slope over the
    run after its first 10 % (warm-up: the log's first chunks, the histograms' first buckets)."""
    run = f"bench-rss-{os.getpid()}"
    out_dir = OUT / "runs"
    out_dir.mkdir(parents=True, exist_ok=True)
    procs = {
        "supervisor": subprocess.Popen(["taskset", "-c", str(OTHER_CPU),
                                        (CUSTOM.get("supervisor") or [str(BIN / "armrt-supervisor")])[0], "--run", run,
                                        "--duration", str(seconds), "--out", str(out_dir), "--quiet",
                                        *supervisor_args],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    }
    time.sleep(0.05)
    procs["controller"] = subprocess.Popen([str(BIN / "armrt-controller"), "--run", run, "--cpu", str(PLANT_CPU),
                                            "--priority", str(CTRL_PRIO), "--mlock"])
    time.sleep(0.05)
    procs["plant"] = subprocess.Popen([str(BIN / "armrt-plant"), "--run", run, "--cpu", str(PLANT_CPU), "--priority",
                                       str(PLANT_PRIO), "--mlock", "--cpu-resume-latency", "0"])
    began = time.time()
    samples = {name: [] for name in procs}
    log_size = []
    while procs["plant"].poll() is None:
        t = time.time() - began
        for name, p in procs.items():
            kb = rss_kb(p.pid)
            if kb is not None:
                samples[name].append((t, kb))
        logs = list(out_dir.glob(f"{run}*.mcap"))
        if logs:
            log_size.append((t, sum(f.stat().st_size for f in logs) / 1024))
        time.sleep(1.0)
    for p in procs.values():
        p.wait()
    skip = 0.1 * seconds
    result = {"seconds": seconds}
    for name, xs in samples.items():
        kept = [(t, v) for t, v in xs if t >= skip]
        result[name] = {"rss_first_kb": kept[0][1] if kept else None, "rss_last_kb": kept[-1][1] if kept else None,
                        "slope_kb_per_min": slope_per_min(kept)}
    result["log_kb_per_s"] = (slope_per_min(log_size) or 0) / 60.0
    report = json.loads((out_dir / f"{run}.report.json").read_text())
    result["samples_lost"] = report["logger"]["samples_lost"]
    result["log_files"] = len(report.get("mcap_files", []))
    for f in out_dir.glob(f"{run}*.mcap"):
        f.unlink()
    slope = result["supervisor"]["slope_kb_per_min"]
    result["supervisor_args"] = list(supervisor_args)
    result["supervisor_bin"] = (CUSTOM.get("supervisor") or [str(BIN / "armrt-supervisor")])[0]
    result["targets"] = [{"target": "supervisor RSS slope ≤ 5 kB/min" + (" (default options)" if not supervisor_args
                                                                         else f" ({' '.join(supervisor_args)})"),
                          "measured": "?" if slope is None else f"{slope:.1f} kB/min", "limit": "5 kB/min",
                          "met": slope is not None and slope <= 5.0}]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "rss-slope.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


def log_sections(data, row, scale):
    """The logger's rows (issue 26): lockstep with logging on and off, the recorder alone against the raw mcap
    writer, and the logger's CPU per tick in a 10 kHz realtime run."""
    # The pipeline, lockstep throughput: logging on and off alternated, LOCK_REPEATS runs each, so that the
    # ratio compares runs of the same minutes and the spread is stated (one 20 000-tick run was too short:
    # a single run gave 45 810 ticks/s where the others gave 168 367–343 048).
    data["lockstep"] = {}
    lock_seconds = 200.0 * scale
    for wait in ("block", "spin"):
        runs = {True: [], False: []}
        for i in range(LOCK_REPEATS):
            for record in (True, False):
                tag = f"lock-{wait}-{'log' if record else 'nolog'}-{i}"
                r = armrt(tag, "lockstep", 1000, wait, lock_seconds, record=record)
                r["ticks_per_s"] = r["ticks_recorded"] / r["wall_s"]
                runs[record].append(r)
        for record in (True, False):
            rs = runs[record]
            rates = sorted(r["ticks_per_s"] for r in rs)
            median = rates[len(rates) // 2]
            r = next(r for r in rs if r["ticks_per_s"] == median)
            r["ticks_per_s_runs"] = [x["ticks_per_s"] for x in rs]
            r["samples_lost_runs"] = [x["logger"]["samples_lost"] for x in rs]
            tag = f"lock-{wait}-{'log' if record else 'nolog'}"
            data["lockstep"][tag] = r
            row(f"armrt lockstep, {wait}, {'full logging' if record else 'logging off'} "
                f"(median of {len(rs)} × {r['ticks_recorded']} ticks)", s2a=r["sense_to_actuate_ns"],
                misses=f"lost {sum(r['samples_lost_runs'])}", cpu=cpu_text(r["cpu_s"]),
                rate=f"{median:.0f} ticks/s", note=f"runs {min(rates):.0f}–{max(rates):.0f}")

    # The recorder alone against the mcap crate writing the same pre-encoded messages (examples/recorder_rate.rs).
    rec = json.loads(subprocess.run(["taskset", "-c", str(OTHER_CPU), str(BIN / "examples" / "recorder_rate"),
                                     "--ticks", str(int(100000 * max(scale, 0.5))), "--out", str(OUT / "recorder")],
                                    capture_output=True, text=True, check=True).stdout)
    data["recorder"] = rec
    row("recorder alone: encoding (mean of the 5 messages of a tick)",
        note=f"{rec['encode_ns_per_msg']:.0f} ns per message; /tf {rec['tf_ns_per_tick']:.0f} ns per tick; "
             f"{rec['bytes_per_tick']:.0f} B per tick")
    for r in rec["rows"]:
        kib = r["chunk_bytes"] // 1024
        ns = r["ns_per_msg"]
        row(f"recorder alone vs raw mcap writer, {r['codec']}, {kib} KiB chunks",
            rate=f"{r['recorder_msgs_per_s'] / 1e6:.2f} vs {r['raw_msgs_per_s'] / 1e6:.2f} M msg/s",
            note=f"{r['recorder_mb_per_s']:.0f} vs {r['raw_mb_per_s']:.0f} MB/s; ns/msg: recorder {ns['recorder']:.0f}, "
                 f"raw {ns['raw']:.0f}, raw into memory {ns['raw_to_memory']:.0f}; file {r['file_bytes'] / 1e6:.1f} MB")


    # The logger's CPU per tick at 10 kHz realtime (block, the recommended wait; the supervisor on CPU 0):
    # logging on and off alternated, twice each; the difference per tick is what recording costs.
    data["logger_10khz"] = {}
    seconds = max(2.0, 10.0 * scale)
    for i in range(2):
        for record in (True, False):
            tag = f"log-10k-{'log' if record else 'nolog'}-{i}"
            r = armrt(tag, "realtime", 10000, "block", seconds, record=record)
            per_tick_us = r["cpu_s"]["supervisor"] / max(r["ticks_recorded"], 1) * 1e6
            data["logger_10khz"][tag] = {"supervisor_cpu_us_per_tick": per_tick_us, "cpu_s": r["cpu_s"],
                                         "ticks": r["ticks_recorded"], "samples_lost": r["logger"]["samples_lost"],
                                         "wake_latency_ns": r["wake_latency_ns"], "sense_to_actuate_ns": r["sense_to_actuate_ns"]}
            row(f"armrt realtime 10 kHz, block, {'full logging' if record else 'logging off'} (run {i + 1} of 2)",
                wake=r["wake_latency_ns"], s2a=r["sense_to_actuate_ns"], misses=miss_text(r), cpu=cpu_text(r["cpu_s"]),
                note=f"supervisor {per_tick_us:.2f} µs CPU per tick; lost {r['logger']['samples_lost']}")
    runs = data["logger_10khz"]
    for i in range(2):
        on, off = runs[f"log-10k-log-{i}"], runs[f"log-10k-nolog-{i}"]
        on["recording_cpu_us_per_tick"] = on["supervisor_cpu_us_per_tick"] - off["supervisor_cpu_us_per_tick"]
    row("  recording's CPU per tick at 10 kHz (logging on − off, each pair)",
        note=", ".join(f"{runs[f'log-10k-log-{i}']['recording_cpu_us_per_tick']:.2f} µs" for i in range(2)))


def run_sections(args, data, row, scale, rt_seconds, long_seconds, realtime_only=False):
    """Every row but the live view's: the baselines, the pipeline realtime and lockstep, the constrained MPC.
    With realtime_only, the baselines and the short realtime rows alone: a before/after pair of a change to the
    tick in minutes, not a full run's half hour."""
    # Baselines.
    data["cyclictest"] = {}
    for rate in (1000, 5000, 10000):
        c = cyclictest(int(1e6 / rate), rt_seconds)
        data["cyclictest"][rate] = c
        row(f"baseline: cyclictest {rate // 1000} kHz (FIFO {PLANT_PRIO}, CPU {PLANT_CPU})", wake=c)
    data["pingpong"] = {}
    samples = int(3000 * scale) + 500
    for tag, wait, ping_cpu, pong_cpu, fifo in [
        ("block-same-cpu", "block", PLANT_CPU, PLANT_CPU, True),
        ("block-across-cpus", "block", PLANT_CPU, OTHER_CPU, True),
        ("spin-across-cpus", "spin", PLANT_CPU, OTHER_CPU, False),
    ]:
        p = pingpong(tag, wait, ping_cpu, pong_cpu, samples, 1000, fifo)
        data["pingpong"][tag] = p
        row(f"baseline: iceoryx2 ping-pong 1 kHz, {tag}", s2a=p["one_way_ns"], cpu=cpu_text(p["cpu_s"]),
            note="one-way latency in the sense-to-actuate columns")
    p = pingpong("spin-back-to-back", "spin", PLANT_CPU, OTHER_CPU, int(50000 * scale) + 5000, 0, False)
    data["pingpong"]["spin-back-to-back"] = p
    row("baseline: iceoryx2 ping-pong back to back, spin", s2a=p["one_way_ns"],
        rate=f"{p['round_trips_per_s']:.0f} rt/s", cpu=cpu_text(p["cpu_s"]))
    ref = json.loads(subprocess.run([str(BIN / "examples" / "reference_rate")], capture_output=True, text=True,
                                    check=True).stdout)
    data["reference_ticks_per_s"] = ref["ticks_per_s"]
    row("baseline: in-process reference loop", rate=f"{ref['ticks_per_s']:.0f} ticks/s")

    # The pipeline, realtime.
    data["realtime"] = {}
    for rate in (1000, 5000, 10000):
        for wait in ("block", "spin"):
            for load in (False, True):
                tag = f"rt-{rate}-{wait}-{'load' if load else 'idle'}"
                r = armrt(tag, "realtime", rate, wait, rt_seconds, load=load)
                data["realtime"][tag] = r
                row(f"armrt realtime {rate // 1000} kHz, {wait}{', stress-ng' if load else ''}",
                    wake=r["wake_latency_ns"], s2a=r["sense_to_actuate_ns"], misses=miss_text(r),
                    cpu=cpu_text(r["cpu_s"]))
    if realtime_only:
        return
    # Late wake-ups (> D/2 = 500 µs) of a long recommended run against cyclictest's over the same time: how
    # many stalls (runs of consecutive late ticks) and how many of them lock to one 100 ms phase.
    late, loops = cyclictest_late_loops(1000, long_seconds, 500)
    cyc = {"loops": loops, "late": len(late), "bursts": len(bursts(late)), "phase_share": phase_share(bursts(late))}
    data["cyclictest_late_1000"] = cyc
    row(f"baseline: cyclictest 1 kHz, {long_seconds:.0f} s, wake-ups > 500 µs late",
        rate=f"{cyc['late']} late in {cyc['bursts']} bursts", note=f"largest 100 ms phase share {cyc['phase_share']:.2f}")
    r = armrt("rt-long", "realtime", 1000, "block", long_seconds)
    data["realtime"]["rt-1000-block-long"] = r
    lw = r["late_wakes"]
    r["late_wake_bursts"] = len(bursts(lw["ticks"]))
    r["late_wake_phase_share"] = phase_share(bursts(lw["ticks"]))
    row(f"armrt realtime 1 kHz, block, {long_seconds:.0f} s (recommended)", wake=r["wake_latency_ns"],
        s2a=r["sense_to_actuate_ns"], misses=miss_text(r), cpu=cpu_text(r["cpu_s"]),
        rate=f"{lw['count']} late in {r['late_wake_bursts']} bursts",
        note=f"largest 100 ms phase share {r['late_wake_phase_share']:.2f}; {memory_text(r['memory'])}")

    log_sections(data, row, scale)

    # The constrained MPC in the pipeline: scenario (ii) with ±50 N·m actuators, warm start vs Clarabel alone.
    data["constrained"] = {}
    limits = ["--scenario", "ii", "--torque-limit", "50,50"]
    for n in (10, 20) if not (CUSTOM["plant"] or CUSTOM["controller"]) else ():  # armrt's own plant and law only
        for warm in (True, False):
            tag = f"mpc-n{n}-{'warm' if warm else 'clarabel'}"
            law = limits + ["--law", "constrained", "--horizon", str(n)] + ([] if warm else ["--no-warm-start"])
            r = armrt(tag, "realtime", 1000, "block", rt_seconds, plant_extra=limits,
                      controller_extra=law)
            data["constrained"][tag] = r
            c, m = r["compute_ns"], r["constrained_mpc"]
            row(f"armrt realtime 1 kHz, block, constrained MPC N = {n}, {'warm start' if warm else 'Clarabel only'}",
                wake=r["wake_latency_ns"], s2a=r["sense_to_actuate_ns"], misses=miss_text(r),
                cpu=cpu_text(r["cpu_s"]),
                note=f"compute p50/p99/max {us(c['p50'])}/{us(c['p99'])}/{us(c['max'])} µs; warm {m['active_set']}, "
                     f"Clarabel {m['solved']}, fallbacks {m['fallbacks']}")



def across_hosts(seconds, samples):
    """Two hosts (network namespaces, scripts/two-hosts.sh) joined by a veth pair: raw Zenoh's round trip
    (armrt-link pingpong, Zenoh's own z_ping/z_pong) and a 1 kHz armrt run with the controller on host b
    over armrt-link, one after the other in the same run. No RT priorities: both as they come. The two hosts
    share one CLOCK_MONOTONIC here (ARMRT_SAME_CLOCK=1), so the log also splits the round trip into its legs."""
    hosts, name = ROOT / "scripts/two-hosts.sh", f"bench{os.getpid() % 10000}"
    subprocess.run([str(hosts), "down", name], capture_output=True)
    up = subprocess.run([str(hosts), "up", name], capture_output=True, text=True, check=True,
                        env={**os.environ, "ARMRT_SAME_CLOCK": "1"})
    a_addr = up.stdout.split("(a: ")[1].split(")")[0]
    endpoint = f"tcp/{a_addr}:7447"

    def on(host, *cmd, **kw):
        return subprocess.Popen([str(hosts), "exec", name, host, *map(str, cmd)], cwd=ROOT, **kw)

    out = {}
    try:
        pong = on("b", BIN / "armrt-link", "pingpong", "pong", "--connect", endpoint)
        ping = on("a", BIN / "armrt-link", "pingpong", "ping", "--listen", endpoint, "--samples", samples,
                  stdout=subprocess.PIPE, text=True)
        line = ping.communicate(timeout=120)[0]
        pong.send_signal(signal.SIGINT)
        pong.wait(timeout=10)
        # "zenoh round trip (88 B, N samples): p50 X us, p90 X us, p99 X us, max X us"
        figures = dict(re.findall(r"(p50|p90|p99|max) ([0-9.]+) us", line))
        out["zenoh_rtt_ns"] = {k: float(v) * 1000 for k, v in figures.items()}
        # The other transport armrt's round trip crosses: raw iceoryx2 between two processes on one host,
        # placed and prioritised as the across run's (not at all), at the same 1 ms pace.
        pp, pp_run = str(BIN / "examples" / "pingpong"), f"bench-across-pp-{os.getpid()}"
        pong2 = on("a", pp, "--role", "pong", "--run", pp_run, "--samples", samples)
        ping2 = on("a", pp, "--role", "ping", "--run", pp_run, "--samples", samples, "--period-us", 1000,
                   stdout=subprocess.PIPE, text=True)
        line = ping2.communicate(timeout=120)[0]
        pong2.wait(timeout=30)
        out["iceoryx2_rtt_ns"] = json.loads(line.strip().splitlines()[-1])["round_trip_ns"]
        run = f"bench-across-{os.getpid()}"
        bench_out = OUT / "across"
        bench_out.mkdir(parents=True, exist_ok=True)
        links = [on("a", BIN / "armrt-link", "--run", run, "--here", "plant,supervisor", "--listen", endpoint),
                 on("b", BIN / "armrt-link", "--run", run, "--here", "controller", "--connect", endpoint)]
        time.sleep(0.5)
        controller = on("b", BIN / "armrt-controller", "--run", run)
        plant = on("a", BIN / "armrt-plant", "--run", run, "--rate", 1000, "--torque-clock", "arrival")
        supervisor = on("a", BIN / "armrt-supervisor", "--run", run, "--duration", seconds, "--out", bench_out,
                        "--remote", "controller", stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        out["report_text"] = supervisor.communicate(timeout=120)[0]
        for p in (plant, controller):
            p.wait(timeout=30)
        for link in links:
            link.send_signal(signal.SIGINT)
            link.wait(timeout=10)
        out["armrt"] = json.loads((bench_out / f"{run}.report.json").read_text())
        python = ROOT / ".venv/bin/python"
        if python.exists():
            legs = subprocess.run([str(python), str(ROOT / "scripts/across_legs.py"), str(bench_out / f"{run}.mcap")],
                                  capture_output=True, text=True)
            out["legs_ns"] = json.loads(legs.stdout) if legs.returncode == 0 else None
            if legs.returncode != 0:
                print(f"bench: across_legs.py: {legs.stderr.strip()}", file=sys.stderr)
    finally:
        subprocess.run([str(hosts), "down", name], capture_output=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs (for a smoke test)")
    ap.add_argument("--rss-slope", type=float, metavar="SECONDS",
                    help="only: one recommended 1 kHz run of this length, each process's RSS slope (kB/min)")
    ap.add_argument("--supervisor-args", default="", help="with --rss-slope: more supervisor options")
    ap.add_argument("--log-only", action="store_true",
                    help="only the logger's rows: lockstep logging on/off, the recorder against raw mcap, 10 kHz CPU")
    ap.add_argument("--live-only", action="store_true",
                    help="only the live-view rows (off / no client / a stalled client), in one run")
    ap.add_argument("--across-only", action="store_true",
                    help="only the across-hosts rows: raw Zenoh's round trip and armrt's over armrt-link, in one run")
    ap.add_argument("--replay-only", action="store_true",
                    help="only armrt replay's pace on a 100 000-tick lockstep log against the run that wrote it")
    ap.add_argument("--sweep-only", action="store_true",
                    help="only the sweep's pace: in-process (1 and 2 jobs), as processes, on Ray (2 workers)")
    ap.add_argument("--realtime-only", action="store_true",
                    help="only the baselines and the short realtime rows (1/5/10 kHz, block/spin, idle/stress-ng)")
    ap.add_argument("--plant", metavar="CMD", help="this plant command in place of armrt-plant in armrt's rows")
    ap.add_argument("--supervisor-bin", metavar="PATH",
                    help="this armrt-supervisor binary in armrt's rows (another build's, for a before/after comparison)")
    ap.add_argument("--plant-bin", metavar="PATH",
                    help="this armrt-plant binary in armrt's rows, same options (another build's, for a before/after pair)")
    ap.add_argument("--controller", metavar="CMD",
                    help="this controller command in place of armrt-controller in armrt's rows")
    args = ap.parse_args()
    CUSTOM["plant"] = shlex.split(args.plant) if args.plant else None
    CUSTOM["controller"] = shlex.split(args.controller) if args.controller else None
    if args.supervisor_bin:
        CUSTOM["supervisor"] = [args.supervisor_bin]
    if args.plant_bin:
        BINARY["plant"] = args.plant_bin
    if args.rss_slope:
        return rss_slope(args.rss_slope, args.supervisor_args.split())
    scale = 0.2 if args.quick else 1.0
    rt_seconds = max(1.0, 3.0 * scale)
    long_seconds = max(2.0, 60.0 * scale)
    OUT.mkdir(parents=True, exist_ok=True)
    rows, data = [], {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "machine": machine()}

    def row(name, wake=None, s2a=None, misses="", cpu="", rate="", note=""):
        rows.append([name, fmt(wake, "p50"), fmt(wake, "p99"), fmt(wake, "max"), fmt(s2a, "p50"), fmt(s2a, "p99"),
                     fmt(s2a, "max"), misses, cpu, rate, note])

    only = (args.live_only or args.across_only or args.log_only or args.replay_only or args.realtime_only
            or args.sweep_only)
    if args.log_only:
        log_sections(data, row, scale)
    elif args.realtime_only:
        run_sections(args, data, row, scale, rt_seconds, long_seconds, realtime_only=True)
    elif not only:
        run_sections(args, data, row, scale, rt_seconds, long_seconds)

    if args.sweep_only or not only:
        sw = sweep_throughput(scale)
        data["sweep"] = sw
        row("baseline: in-process reference loop (sweep rows)", rate=f"{sw['reference_ticks_per_s']:.0f} ticks/s")
        for r in sw["rows"]:
            row(f"sweep, {r['tag']} ({r['points']} points, whole command)",
                rate=f"{r['runs_per_s']:.1f} runs/s, {r['ticks_per_s']:.0f} ticks/s", note=f"{r['wall_s']:.2f} s")

    if args.replay_only or not only:
        rp = replay_rate(int(100_000 * scale), 3)
        data["replay"] = rp
        row("lockstep 1 kHz, block, full logging: the run that wrote the log", rate=f"{rp['lockstep_ticks_per_s']:.0f} ticks/s",
            note=f"{rp['ticks']} ticks")
        row("  armrt replay of that log with armrt-controller (3 runs: median, range)",
            rate=f"{rp['replay_median']:.0f} ticks/s ({rp['replay_ticks_per_s'][0]:.0f}–{rp['replay_ticks_per_s'][-1]:.0f})",
            note=rp["compared"][0])

    if args.across_only or (not only and os.geteuid() == 0):
        # Across hosts (network namespaces: root): raw Zenoh's round trip is the baseline of the link's share of armrt's (s2a − compute).
        across = across_hosts(rt_seconds, int(3000 * scale) or 200)
        data["across"] = across
        rtt, r = across["zenoh_rtt_ns"], across["armrt"]
        row("raw Zenoh ping/pong round trip, 2 hosts (veth), 88 B every 1 ms", s2a=rtt)
        iox = across["iceoryx2_rtt_ns"]
        row("raw iceoryx2 ping-pong round trip, one host, block, every 1 ms", s2a=iox)
        # Each leg of armrt's round trip crosses iceoryx2 twice (into the link, out of it) and Zenoh once.
        both = {q: rtt[q] + 2 * iox[q] for q in ("p50", "p99")}
        row("  both transports: Zenoh round trip + 2 × iceoryx2 round trip (sum of the rows' percentiles)",
            s2a=both)
        row("armrt 1 kHz across 2 hosts over armrt-link: sense-to-actuate (plant clock)",
            wake=r["wake_latency_ns"], s2a=r["sense_to_actuate_ns"], misses=miss_text(r))
        row("  of which the link (s2a − controller compute)", s2a=r["link_ns"],
            note=f"lost {r['logger']['samples_lost']}")
        legs = across.get("legs_ns")
        if legs:
            # One clock on this machine only: each leg against half of raw Zenoh's round trip.
            half = {q: rtt[q] / 2 for q in ("p50", "p99")}
            row("  out leg: state published → controller took it (one clock: same machine)", s2a=legs["out"],
                note=f"raw Zenoh one way ≈ RTT/2: {us(half['p50'])} / {us(half['p99'])} µs")
            row("  back leg: torque published → plant took it (one clock: same machine)", s2a=legs["back"])
        print(across["report_text"])

    # The live view (Foxglove WebSocket) on the supervisor's side: off, on with no client, and on with a
    # client subscribed to every channel that reads nothing (it stalls for the whole run). A stalled client
    # must cost the run nothing: the same figures as without one.
    data["live"] = {}
    for live in ((None, "idle", "stalled") if not only or args.live_only else ()):
        tag = f"live-{live or 'off'}"
        r = armrt(tag, "realtime", 1000, "block", rt_seconds, live=live)
        data["live"][tag] = r
        note = f"lost {r['logger']['samples_lost']}"
        if live == "stalled":
            c = r["live_client"]
            note += (f"; client subscribed to {c['channels']} channels, got {c['joint_states_received']} of "
                     f"{r['ticks_recorded']} states")
        row(f"armrt realtime 1 kHz, block, live view {'off' if live is None else 'on, ' + ('no client' if live == 'idle' else 'a stalled client')}",
            wake=r["wake_latency_ns"], s2a=r["sense_to_actuate_ns"], misses=miss_text(r),
            cpu=cpu_text(r["cpu_s"]), note=note)

    data["targets"] = targets(data)
    header = ["run", "wake p50 µs", "wake p99 µs", "wake max µs", "s2a p50 µs", "s2a p99 µs", "s2a max µs",
              "misses (late/missing/plant)", "CPU s (per process)", "rate", "note"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    lines.append("")
    lines.append("| target | measured | limit | met |")
    lines.append("|---|---|---|---|")
    for t in data["targets"]:
        lines.append(f"| {t['target']} | {t['measured']} | {t['limit']} | {'yes' if t['met'] else 'no'} |")
    table = "\n".join(lines)
    print(f"armrt benchmark, {data['date']}, {data['machine']}")
    if BINARY.get("plant"):
        data["plant_bin"] = BINARY["plant"]
        print(f"armrt's rows run this armrt-plant binary: {BINARY['plant']}")
    for role, cmd in CUSTOM.items():
        if cmd:
            data[f"custom_{role}"] = cmd
            print(f"armrt's rows run this {role}: {shlex.join(cmd)} (placed by taskset/chrt; `spin` rows: its own wait)")
    print()
    print(table)
    (OUT / "bench.json").write_text(json.dumps(data, indent=2) + "\n")
    (OUT / "bench.md").write_text(table + "\n")
    print(f"\nJSON: {OUT / 'bench.json'}")
    return 0


def targets(d):
    out = []
    if "pingpong" in d:
        for wait, placement in (("block", "block-same-cpu"), ("spin", "spin-across-cpus")):
            base = d["pingpong"][placement]["one_way_ns"]
            run = d["realtime"][f"rt-1000-{wait}-idle"]["sense_to_actuate_ns"]
            for q in ("p50", "p99"):
                limit = 1.2 * base[q] + 500
                out.append({"target": f"s2a {q} 1 kHz {wait} ≤ 1.2 × ping-pong one-way ({placement}) + 0.5 µs",
                            "measured": f"{us(run[q])} µs", "limit": f"{us(limit)} µs", "met": run[q] <= limit})
            limit = 1.5 * base["p99"]
            out.append({"target": f"s2a p99 1 kHz {wait} ≤ 1.5 × ping-pong one-way p99 ({placement}; issue 13's goal)",
                        "measured": f"{us(run['p99'])} µs", "limit": f"{us(limit)} µs", "met": run["p99"] <= limit})
        for rate in (1000, 5000, 10000):
            base = d["cyclictest"][rate]["p99"]
            run = d["realtime"][f"rt-{rate}-block-idle"]["wake_latency_ns"]["p99"]
            out.append({"target": f"wake p99 {rate // 1000} kHz ≤ 1.1 × cyclictest p99", "measured": f"{us(run)} µs",
                        "limit": f"{us(1.1 * base)} µs", "met": run <= 1.1 * base})
        rt_rate = d["pingpong"]["spin-back-to-back"]["round_trips_per_s"]
        lock = (d.get("lockstep") or {}).get("lock-spin-nolog", {}).get("ticks_per_s")
        if lock is not None:
            out.append({"target": "lockstep spin, logging off ≥ 50 % of ping-pong round trips/s",
                        "measured": f"{lock:.0f} ticks/s", "limit": f"{0.5 * rt_rate:.0f}", "met": lock >= 0.5 * rt_rate})
    if d.get("lockstep"):
        lost = sum(sum(d["lockstep"][k]["samples_lost_runs"]) for k in ("lock-block-log", "lock-spin-log"))
        out.append({"target": "lockstep with full logging loses no sample", "measured": str(lost), "limit": "0",
                    "met": lost == 0})
        for wait in ("spin", "block"):
            on, off = d["lockstep"][f"lock-{wait}-log"]["ticks_per_s"], d["lockstep"][f"lock-{wait}-nolog"]["ticks_per_s"]
            out.append({"target": f"lockstep {wait}, full logging ≥ 0.5 × logging off (medians, alternated runs)",
                        "measured": f"{on:.0f} ticks/s ({on / off:.2f} ×)", "limit": f"{0.5 * off:.0f}",
                        "met": on >= 0.5 * off})
    if d.get("sweep"):
        one = next(r for r in d["sweep"]["rows"] if r["tag"] == "in-process-1-job")
        limit = 0.5 * d["sweep"]["reference_ticks_per_s"]
        out.append({"target": "sweep in-process, 1 job ≥ 0.5 × the in-process reference loop's ticks/s",
                    "measured": f"{one['ticks_per_s']:.0f} ticks/s", "limit": f"{limit:.0f}",
                    "met": one["ticks_per_s"] >= limit})
    if d.get("recorder"):
        default_chunk = 4 * 1024 * 1024
        for r in d["recorder"]["rows"]:
            if r["chunk_bytes"] != default_chunk:
                continue
            limit = 0.7 * r["raw_msgs_per_s"]
            out.append({"target": f"recorder ≥ 0.7 × raw mcap writer, {r['codec']}, 4 MiB chunks (same messages)",
                        "measured": f"{r['recorder_msgs_per_s']:.0f} msg/s ({r['recorder_over_raw']:.2f} ×)",
                        "limit": f"{limit:.0f}", "met": r["recorder_msgs_per_s"] >= limit})
    for n in (10, 20) if d.get("constrained") else ():
        warm = d["constrained"][f"mpc-n{n}-warm"]
        cold = d["constrained"][f"mpc-n{n}-clarabel"]
        out.append({"target": f"constrained MPC N = {n}: warm-started compute p99 ≤ 0.5 × Clarabel alone (same run)",
                    "measured": f"{us(warm['compute_ns']['p99'])} µs",
                    "limit": f"{us(0.5 * cold['compute_ns']['p99'])} µs",
                    "met": warm["compute_ns"]["p99"] <= 0.5 * cold["compute_ns"]["p99"]})
        out.append({"target": f"constrained MPC N = {n}, warm start: no fallback within the 500 µs budget",
                    "measured": str(warm["constrained_mpc"]["fallbacks"]), "limit": "0",
                    "met": warm["constrained_mpc"]["fallbacks"] == 0})
    if "rt-1000-block-long" in d.get("realtime", {}):
        long_run, cyc = d["realtime"]["rt-1000-block-long"], d["cyclictest_late_1000"]
        limit = 1.5 * cyc["bursts"] + 3
        out.append({"target": "1 kHz recommended: late wake-up bursts ≤ 1.5 × cyclictest's + 3 (same run)",
                    "measured": str(long_run["late_wake_bursts"]), "limit": f"{limit:.0f}",
                    "met": long_run["late_wake_bursts"] <= limit})
        limit = cyc["phase_share"] + 0.25
        out.append({"target": "1 kHz recommended: largest 100 ms phase share of those bursts ≤ cyclictest's + 0.25",
                    "measured": f"{long_run['late_wake_phase_share']:.2f}", "limit": f"{limit:.2f}",
                    "met": long_run["late_wake_phase_share"] <= limit})
        memory = long_run["memory"]
        for role in ("plant", "controller"):
            locked = (memory.get(role) or {}).get("vm_lck_kb")
            out.append({"target": f"1 kHz recommended: {role} locks ≤ 16 MB (VmLck)",
                        "measured": "?" if locked is None else f"{locked / 1024:.1f} MB", "limit": "16 MB",
                        "met": locked is not None and locked <= 16 * 1024})
        shm = memory.get("shm_kb")
        out.append({"target": "1 kHz recommended: the run's /dev/shm ≤ 32 MB", "measured":
                    "?" if shm is None else f"{shm / 1024:.1f} MB", "limit": "32 MB",
                    "met": shm is not None and shm <= 32 * 1024})
        long = long_run["misses_by_cause"]
        pipeline = long["torque_late"] + long["torque_missing"]
        out.append({"target": "1 kHz recommended config: no miss caused by the pipeline",
                    "measured": f"{pipeline} (plant woke late: {long['plant_woke_late']})", "limit": "0",
                    "met": pipeline == 0})
    if d.get("across"):
        rtt, link = d["across"]["zenoh_rtt_ns"], d["across"]["armrt"]["link_ns"]
        for q in ("p50", "p99"):
            limit = 1.2 * rtt[q]
            out.append({"target": f"across hosts: armrt's link share {q} ≤ 1.2 × raw Zenoh's round trip {q} (same run)",
                        "measured": f"{us(link[q])} µs", "limit": f"{us(limit)} µs", "met": link[q] <= limit})
        iox = d["across"].get("iceoryx2_rtt_ns")
        if iox:
            for q in ("p50", "p99"):
                limit = 1.2 * (rtt[q] + 2 * iox[q])
                out.append({"target": f"across hosts: armrt's link share {q} ≤ 1.2 × (Zenoh + 2 × iceoryx2 round "
                                      f"trip) {q}, the transports it crosses (same run; not the issue's target)",
                            "measured": f"{us(link[q])} µs", "limit": f"{us(limit)} µs", "met": link[q] <= limit})
    if d.get("live"):
        off, stalled = d["live"]["live-off"], d["live"]["live-stalled"]
        out.append({"target": "live view with a stalled client: the run loses no sample", "measured":
                    str(stalled["logger"]["samples_lost"]), "limit": "0", "met": stalled["logger"]["samples_lost"] == 0})
        limit = 1.5 * off["sense_to_actuate_ns"]["p99"] + 5000
        out.append({"target": "live view with a stalled client: s2a p99 ≤ 1.5 × live view off + 5 µs (same run)",
                    "measured": f"{us(stalled['sense_to_actuate_ns']['p99'])} µs", "limit": f"{us(limit)} µs",
                    "met": stalled["sense_to_actuate_ns"]["p99"] <= limit})
    return out


def fmt(p, key):
    if not p or p.get(key) is None or p.get("count", 1) == 0:
        return ""
    return f"{p[key] / 1000:.1f}"


def miss_text(r):
    c = r["misses_by_cause"]
    return f"{r['deadline_misses']} ({c['torque_late']}/{c['torque_missing']}/{c['plant_woke_late']})"


def cpu_text(cpu):
    return " ".join(f"{k[:4]} {v:.2f}" for k, v in cpu.items())


def machine():
    try:
        model = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        model = platform.processor()
    return f"{os.cpu_count()} vCPU {model}, Linux {platform.release()}"


if __name__ == "__main__":
    sys.exit(main())
