"""armrt sweeps: what a miss costs (docs/robustness.md, "Sweeps").

    python -m armrt.sweep SWEEP.toml [--out DIR] [--jobs N] [--processes] [--ray ADDRESS]

A sweep is a grid or a seeded random sample over axes (plant variants, gains, law, rate, scenario, miss model).
Each point is one lockstep run: by default in-process through armrt sim (the node runtime's in-memory transport,
armrt's own plant and law), with --processes as three real processes through scripts/run.sh (also with a
plant or controller command of your own). Every row of the table carries the scripts/run.sh command that
reproduces it as a normal lockstep run, with the same bits.

The rows go to <out>/rows.jsonl as they finish, so an interrupted sweep, started again, runs only the points
it has no row for. At the end: <out>/<name>.csv and <name>.parquet, and the figures the sweep asks for.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import hashlib
import itertools
import json
import os
import random
import shlex
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib  # type: ignore[no-redef]

ROOT = Path(__file__).resolve().parents[2]
METRICS = [
    "ticks",
    "rms_error",
    "max_error",
    "final_error",
    "settling_time",
    "overshoot_pct",
    "peak_tau",
    "misses",
    "safe_mode_ticks",
    "diverged",
]
TOP_LEVEL = {"name", "rate", "duration", "scenario", "plant", "controller", "grid", "random", "run", "figure"}


class BadSweep(Exception):
    """A sweep file or option that cannot run: named in one line, before any point runs."""


def find_armrt(given: str | None) -> str:
    """The armrt front door, whose `armrt sim` runs the points: --armrt, $ARMRT, or this checkout's release build."""
    for candidate in (given, os.environ.get("ARMRT"), str(ROOT / "target" / "release" / "armrt")):
        if candidate and Path(candidate).is_file():
            return candidate
    found = shutil.which("armrt")
    if found:
        return found
    raise BadSweep("armrt not found: build it (cargo build --release -p armrt-cli) or give --armrt PATH")


def axis_values(axis: str, spec) -> list:
    """A grid axis: a list, one value, or {from, to, steps} (evenly spaced, both ends included)."""
    if isinstance(spec, list):
        if not spec:
            raise BadSweep(f"axis {axis}: an empty list")
        return spec
    if isinstance(spec, dict):
        unknown = set(spec) - {"from", "to", "steps"}
        if unknown or not {"from", "to", "steps"} <= set(spec):
            raise BadSweep(f"axis {axis}: a range is {{from = A, to = B, steps = N}}, got {spec}")
        a, b, n = spec["from"], spec["to"], spec["steps"]
        if not isinstance(n, int) or n < 1:
            raise BadSweep(f"axis {axis}: steps = {n} must be a whole number ≥ 1")
        if n == 1:
            return [a]
        if isinstance(a, int) and isinstance(b, int) and (b - a) % (n - 1) == 0:
            return [a + (b - a) // (n - 1) * i for i in range(n)]
        return [a + (b - a) * i / (n - 1) for i in range(n)]
    return [spec]


def random_value(axis: str, spec, rng: random.Random):
    """A random axis: a list (one drawn), {min, max} (uniform), or one value."""
    if isinstance(spec, list):
        if not spec:
            raise BadSweep(f"axis {axis}: an empty list")
        return rng.choice(spec)
    if isinstance(spec, dict):
        if set(spec) != {"min", "max"} or not spec["min"] <= spec["max"]:
            raise BadSweep(f"axis {axis}: a random range is {{min = A, max = B}} with A ≤ B, got {spec}")
        if isinstance(spec["min"], int) and isinstance(spec["max"], int):
            return rng.randint(spec["min"], spec["max"])
        return rng.uniform(spec["min"], spec["max"])
    return spec


class Sweep:
    def __init__(self, path: Path):
        try:
            self.config = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise BadSweep(f"{path}: {e}") from None
        c = self.config
        unknown = set(c) - TOP_LEVEL
        if unknown:
            raise BadSweep(f"{path}: unknown key(s) {', '.join(sorted(unknown))} (known: {', '.join(sorted(TOP_LEVEL))})")
        self.name = str(c.get("name", path.stem))
        if not self.name.replace("-", "").replace("_", "").isalnum():
            raise BadSweep(f"name = {self.name!r}: letters, digits, - and _ only (it names runs and files)")
        if ("grid" in c) == ("random" in c):
            raise BadSweep(f"{path}: give exactly one of [grid] (every combination) and [random] (a seeded sample)")
        self.base = {
            "rate": c.get("rate", 1000),
            "duration": c.get("duration", 5),
            "scenario": str(c.get("scenario", "i")),
            "plant": [str(a) for a in c.get("plant", [])],
            "controller": [str(a) for a in c.get("controller", [])],
        }
        run = c.get("run", {})
        unknown = set(run) - {"plant_command", "controller_command"}
        if unknown:
            raise BadSweep(f"[run]: unknown key(s) {', '.join(sorted(unknown))} (plant_command, controller_command)")
        self.plant_command = run.get("plant_command")
        self.controller_command = run.get("controller_command")
        self.figures = c.get("figure", [])
        if "grid" in c:
            grid = c["grid"]
            if not grid:
                raise BadSweep("[grid] has no axis")
            self.axes = list(grid)
            values = [axis_values(a, grid[a]) for a in self.axes]
            self.points = [dict(zip(self.axes, combo)) for combo in itertools.product(*values)]
        else:
            sample = dict(c["random"])
            count = sample.pop("points", None)
            seed = sample.pop("seed", 0)
            if not isinstance(count, int) or count < 1:
                raise BadSweep("[random]: points = N (a whole number ≥ 1) is missing")
            if not sample:
                raise BadSweep("[random] has no axis")
            self.axes = list(sample)
            rng = random.Random(seed)
            self.points = [{a: random_value(a, sample[a], rng) for a in self.axes} for _ in range(count)]
        self.check_figures()

    def check_figures(self) -> None:
        """A figure that names no axis of the sweep, or no metric, is refused before any point runs."""
        for n, fig in enumerate(self.figures):
            kind = fig.get("kind")
            need = {"heatmap": ["x", "y"], "line": ["x"]}.get(kind)
            if need is None:
                raise BadSweep(f"[[figure]] {n + 1}: kind = {kind!r}, expected \"heatmap\" or \"line\"")
            for key in need + (["lines"] if "lines" in fig else []) + [f"where.{k}" for k in fig.get("where", {})]:
                if key.startswith("where."):
                    if key[6:] not in self.axes:
                        raise BadSweep(f"[[figure]] {n + 1}: {key} is not an axis of this sweep ({', '.join(self.axes)})")
                    continue
                if fig.get(key) not in self.axes:
                    raise BadSweep(f"[[figure]] {n + 1}: {key} = {fig.get(key)!r} is not an axis of this sweep ({', '.join(self.axes)})")
            if fig.get("metric", "rms_error") not in METRICS:
                raise BadSweep(f"[[figure]] {n + 1}: metric = {fig.get('metric')!r}, one of {', '.join(METRICS)}")

    def spec(self, index: int) -> dict:
        return {"index": index, **self.base, "axes": self.points[index]}

    def key(self, index: int) -> str:
        """What a row was computed from: a row whose key differs is stale (the sweep file changed)."""
        what = {"spec": self.spec(index), "plant": self.plant_command, "controller": self.controller_command}
        return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]

    def run_name(self, index: int) -> str:
        return f"{self.name}-{index:05d}"


def command(sweep: Sweep, point: dict, index: int, processes: bool) -> list[str]:
    """The scripts/run.sh lockstep run that reproduces a row, bit for bit."""
    argv = [
        "scripts/run.sh", "--mode", "lockstep", "--no-rt", "--no-plot",
        "--rate", fmt(point["rate"]), "--duration", fmt(point["duration"]), "--scenario", point["scenario"],
        "--run", sweep.run_name(index),
    ]
    if processes and sweep.plant_command:
        argv += ["--plant", sweep.plant_command]
    if processes and sweep.controller_command:
        argv += ["--controller", sweep.controller_command]
    if point["plant"]:
        argv += ["--plant-args", shlex.join(point["plant"])]
    if point["controller"]:
        argv += ["--controller-args", shlex.join(point["controller"])]
    return argv


def fmt(x) -> str:
    """A number as Rust prints it (1000 not 1000.0): the command reads back to the same value."""
    if isinstance(x, float) and x.is_integer():
        return str(int(x))
    return str(x)


def sim_lines(sim: str, specs: list[dict], check: str | None = None):
    """Runs `armrt sim` on a batch of points; yields each point's line as it finishes."""
    argv = [sim, "sim", "run"] + ([check] if check else [])
    proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    feeder = threading.Thread(target=_feed, args=(proc, specs), daemon=True)
    feeder.start()
    assert proc.stdout is not None
    for line in proc.stdout:
        yield json.loads(line)
    err = proc.stderr.read() if proc.stderr else ""
    if proc.wait() != 0:
        said = err.strip().splitlines()[-1] if err.strip() else f"armrt sim exited with {proc.returncode}"
        raise BadSweep(said.removeprefix("armrt sim: error: "))


def _feed(proc, specs):
    try:
        for s in specs:
            proc.stdin.write(json.dumps(s) + "\n")
        proc.stdin.close()
    except BrokenPipeError:
        pass


def run_as_processes(sim: str, root: str, out: str, argv: list[str], index: int, keep: bool) -> dict:
    """One point as three processes (scripts/run.sh), scored from its log by the same code."""
    run = argv[argv.index("--run") + 1]
    full = argv + ["--no-build", "--out", out]
    done = subprocess.run(full, cwd=root, capture_output=True, text=True)
    log = Path(out) / f"{run}.mcap"
    if done.returncode != 0 or not log.exists():
        tail = (done.stderr or done.stdout).strip().splitlines()
        return {"index": index, "error": f"scripts/run.sh exited {done.returncode}: {tail[-1] if tail else ''}"}
    scored = subprocess.run([sim, "sim", "score", str(log)], capture_output=True, text=True)
    if not keep:
        for f in Path(out).glob(f"{run}.*"):
            f.unlink()
    if scored.returncode != 0:
        return {"index": index, "error": scored.stderr.strip()}
    return {"index": index, "score": json.loads(scored.stdout)["score"]}


class Progress:
    def __init__(self, name: str, total: int, done: int, quiet: bool):
        self.name, self.total, self.done, self.quiet = name, total, done, quiet
        self.started, self.ran, self.failed, self.ticks, self.last = time.monotonic(), 0, 0, 0, 0.0

    def row(self, row: dict):
        self.done += 1
        self.ran += 1
        self.failed += bool(row.get("error"))
        self.ticks += row.get("ticks") or 0
        now = time.monotonic()
        if now - self.last >= 1.0 or self.done == self.total:
            self.last = now
            self.print()

    def print(self):
        if self.quiet:
            return
        elapsed = max(time.monotonic() - self.started, 1e-9)
        rate = self.ran / elapsed
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        failed = f" ({self.failed} failed)" if self.failed else ""
        print(
            f"sweep {self.name}: {self.done}/{self.total} points{failed}, {rate:.1f} points/s, "
            f"{self.ticks / elapsed:.3g} ticks/s, ETA {eta:.0f} s",
            file=sys.stderr, flush=True,
        )


def flatten(value):
    return ",".join(fmt(v) for v in value) if isinstance(value, list) else value


def make_row(sweep: Sweep, line: dict, point: dict, processes: bool) -> dict:
    index = line["index"]
    row = {"index": index, "key": sweep.key(index)}
    for axis in sweep.axes:
        row[axis] = flatten(sweep.points[index][axis])
    score = line.get("score") or {}
    for m in METRICS:
        row[m] = score.get(m)
    row["error"] = line.get("error")
    row["command"] = shlex.join(command(sweep, point, index, processes)) if point else None
    return row


def load_rows(path: Path, sweep: Sweep) -> dict[int, dict]:
    """The rows of an earlier, interrupted start that still hold (same point, same options)."""
    rows = {}
    if not path.exists():
        return rows
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # the line being written when the sweep was stopped
        i = row.get("index")
        if isinstance(i, int) and 0 <= i < len(sweep.points) and row.get("key") == sweep.key(i):
            rows[i] = row
    return rows


def write_table(rows: list[dict], out: Path, name: str, columns: list[str]) -> list[Path]:
    written = []
    csv_path = out / f"{name}.csv"
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else repr(r[k]) if isinstance(r[k], float) else r[k]) for k in columns})
    written.append(csv_path)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ModuleNotFoundError:
        print("sweep: pyarrow is not installed: no Parquet table (pip install pyarrow)", file=sys.stderr)
        return written
    table = pa.Table.from_pylist([{k: r.get(k) for k in columns} for r in rows])
    parquet_path = out / f"{name}.parquet"
    pq.write_table(table, parquet_path)
    written.append(parquet_path)
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m armrt.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="the sweep file (TOML): see docs/robustness.md")
    p.add_argument("--out", type=Path, help="folder of the table, rows and figures (default runs/sweeps/<name>)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="points run at once (default: all CPUs)")
    p.add_argument("--processes", action="store_true", help="run each point as three processes (scripts/run.sh)")
    p.add_argument("--ray", metavar="ADDRESS", help="run the points as Ray tasks on this cluster (or 'auto')")
    p.add_argument("--batch", type=int, default=0, help="points per in-process task (default: the sweep split evenly)")
    p.add_argument("--armrt", help="the armrt executable (default: this checkout's target/release/armrt)")
    p.add_argument("--keep-logs", action="store_true", help="--processes: keep each run's log and report")
    p.add_argument("--fresh", action="store_true", help="forget the rows of an earlier start")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    args = p.parse_args(argv)
    try:
        return run(args)
    except BadSweep as e:
        print(f"sweep: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sweep: interrupted; the finished rows are kept, start it again to run the rest", file=sys.stderr)
        return 130


def run(args) -> int:
    sweep = Sweep(args.sweep)
    if args.jobs < 1:
        raise BadSweep(f"--jobs {args.jobs} must be at least 1")
    if args.processes and args.ray:
        raise BadSweep("--ray runs points in-process; --processes runs them here")
    sim = find_armrt(args.armrt)
    out = args.out or ROOT / "runs" / "sweeps" / sweep.name
    out.mkdir(parents=True, exist_ok=True)
    # Every point's options checked before any runs: an unknown axis or a value a process would refuse.
    custom = args.processes and (sweep.plant_command or sweep.controller_command)
    specs = [sweep.spec(i) for i in range(len(sweep.points))]
    points = {}
    for line in sim_lines(sim, specs, "--resolve-only" if custom else "--check"):
        points[line["index"]] = line["point"]
    rows_path = out / "rows.jsonl"
    if args.fresh and rows_path.exists():
        rows_path.unlink()
    rows = load_rows(rows_path, sweep)
    todo = [i for i in range(len(sweep.points)) if i not in rows]
    progress = Progress(sweep.name, len(sweep.points), len(rows), args.quiet)
    if rows and todo and not args.quiet:
        print(f"sweep {sweep.name}: {len(rows)} rows from an earlier start kept, {len(todo)} points to run", file=sys.stderr)
    with rows_path.open("a") as store:

        def keep(line: dict):
            i = line["index"]
            row = make_row(sweep, line, points.get(i), args.processes)
            store.write(json.dumps(row) + "\n")
            store.flush()
            rows[i] = row
            progress.row(row)

        if todo:
            if args.ray:
                run_on_ray(args.ray, sim, [specs[i] for i in todo], args.batch or 8, keep)
            elif args.processes:
                run_processes(sim, sweep, points, todo, out, args, keep)
            else:
                run_pool(sim, [specs[i] for i in todo], args.jobs, args.batch, keep)
    ordered = [rows[i] for i in sorted(rows)]
    columns = ["index", *sweep.axes, *METRICS, "error", "command"]
    written = write_table(ordered, out, sweep.name, columns)
    written += draw_figures(sweep, ordered, out)
    failed = sum(1 for r in ordered if r.get("error"))
    print(f"sweep {sweep.name}: {len(ordered)} rows ({failed} failed): " + ", ".join(str(w) for w in written))
    return 0


def run_pool(sim: str, specs: list[dict], jobs: int, batch: int, keep) -> None:
    """In-process points on this machine: `jobs` armrt sim processes at a time, rows kept as each point ends."""
    size = batch or max(1, -(-len(specs) // (jobs * 4)))
    batches = [specs[i : i + size] for i in range(0, len(specs), size)]
    lock = threading.Lock()

    def one(batch_specs):
        for line in sim_lines(sim, batch_specs):
            with lock:
                keep(line)

    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
        futures = [pool.submit(one, b) for b in batches]
        try:
            for f in concurrent.futures.as_completed(futures):
                f.result()
        except KeyboardInterrupt:
            for f in futures:
                f.cancel()
            raise


def run_processes(sim: str, sweep: Sweep, points: dict, todo: list[int], out: Path, args, keep) -> None:
    logs = out / "runs"
    logs.mkdir(exist_ok=True)
    lock = threading.Lock()

    def one(i):
        line = run_as_processes(sim, str(ROOT), str(logs), command(sweep, points[i], i, True), i, args.keep_logs)
        with lock:
            keep(line)

    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        for f in concurrent.futures.as_completed([pool.submit(one, i) for i in todo]):
            f.result()


def run_on_ray(address: str, sim: str, specs: list[dict], size: int, keep) -> None:
    """Each batch of points is a Ray task; the workers run `armrt sim` at the same path (docs/robustness.md)."""
    os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
    try:
        import ray
    except ModuleNotFoundError:
        raise BadSweep("--ray needs Ray: pip install 'ray[default]'") from None
    ray.init(address=address, log_to_driver=False, logging_level="ERROR")

    # Defined here, so that Ray ships it by value: a worker needs Ray and armrt, not this package.
    def batch(sim: str, specs: list[dict]) -> list[dict]:
        import json
        import os
        import subprocess

        lines = "".join(json.dumps(s) + "\n" for s in specs)
        done = subprocess.run([sim, "sim", "run"], input=lines, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"armrt sim on {os.uname().nodename}: {done.stderr.strip()}")
        return [json.loads(line) for line in done.stdout.splitlines()]

    task = ray.remote(batch)
    pending = [task.remote(sim, specs[i : i + size]) for i in range(0, len(specs), size)]
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for line in ray.get(ready[0]):
                keep(line)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        ray.shutdown()


def draw_figures(sweep: Sweep, rows: list[dict], out: Path) -> list[Path]:
    if not sweep.figures:
        return []
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ModuleNotFoundError:
        print("sweep: matplotlib is not installed: no figures (pip install matplotlib)", file=sys.stderr)
        return []
    written = []
    for n, fig in enumerate(sweep.figures):
        # `where`: only the rows with these axis values (e.g. one fallback of two).
        where = fig.get("where", {})
        good = [r for r in rows if not r.get("error") and all(r.get(k) == v for k, v in where.items())]
        kind, metric = fig.get("kind"), fig.get("metric", "rms_error")
        path = out / fig.get("file", f"{sweep.name}-{n}-{kind}.png")
        title = fig.get("title", f"{sweep.name}: {metric}")
        if kind == "heatmap":
            x, y = fig["x"], fig["y"]
            xs = sorted({r[x] for r in good})
            ys = sorted({r[y] for r in good})
            cells = {}
            for r in good:
                if r[metric] is not None:
                    cells.setdefault((r[x], r[y]), []).append(float(r[metric]))
            grid = [[mean(cells.get((xv, yv))) for xv in xs] for yv in ys]
            f, ax = plt.subplots(figsize=(7, 5))
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else v for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" if isinstance(v, float) else v for v in ys])
            for j, row in enumerate(grid):
                for i, v in enumerate(row):
                    if v == v:
                        ax.text(i, j, f"{v:.3g}", ha="center", va="center", color="w", fontsize=8)
            ax.set_xlabel(fig.get("xlabel", x))
            ax.set_ylabel(fig.get("ylabel", y))
            f.colorbar(im, ax=ax, label=metric)
        elif kind == "line":
            x, by = fig["x"], fig.get("lines")
            groups = {}
            for r in good:
                if r[metric] is not None:
                    groups.setdefault(r[by] if by else None, {}).setdefault(r[x], []).append(float(r[metric]))
            f, ax = plt.subplots(figsize=(7, 4))
            for line_value in sorted(groups, key=lambda v: (v is None, v)):
                series = groups[line_value]
                xs = sorted(series)
                label = f"{by} = {line_value}" if by else f"mean over {fig.get('band', 'the other axes')}"
                (drawn,) = ax.plot(xs, [mean(series[v]) for v in xs], marker="o", label=label)
                ax.fill_between(
                    xs, [min(series[v]) for v in xs], [max(series[v]) for v in xs], alpha=0.25, color=drawn.get_color()
                )
            ax.set_xlabel(fig.get("xlabel", x))
            ax.set_ylabel(metric)
            ax.legend(title=f"band: min–max over {fig.get('band', 'the other axes')}")
            ax.grid(alpha=0.3)
        else:
            raise BadSweep(f"[[figure]] {n}: kind = {kind!r}, expected \"heatmap\" or \"line\"")
        ax.set_title(title)
        f.tight_layout()
        f.savefig(path, dpi=100)
        plt.close(f)
        written.append(path)
    return written


def mean(values):
    return sum(values) / len(values) if values else float("nan")


if __name__ == "__main__":
    sys.exit(main())
