"""Wall time and runs per second of a study, serially and on a 2-worker Dask LocalCluster.

    python bench/bench_study.py [STUDY] [--limit N] [--duration S] [--workers 0,2] [--keep DIR]
                                [--phases N] [--compare-to DIR] [--worker-overhead]
                                [--baseline-src DIR [--rounds 2]]

Each backend runs the same runs into a fresh output folder (nothing from a cache); the tables
are compared without their wall-time column (they must be identical). Default study:
bench/studies/robustness_today.toml (robustness_brahmi2013 without the fault axes).

With a short ``--duration`` (0.01 s: 10 control steps, well under a millisecond of kernel) the
time per run is the fixed cost of a run: expansion, build, controller, the loop's set-up,
metrics, the cache, Dask. ``--phases N`` also times the phases of N serial runs in this
process (CPU ms per run: on a loaded machine the figure that carries over to a quiet one).
``--metrics`` times the metrics of one completed 12 s run of brahmi2013 (12001 samples: what
a completed run of the study costs after its loop). ``--compare-to DIR`` compares the last
table with ``DIR/runs.parquet`` (e.g. the same command on another branch, ``--keep DIR``):
identical or not, and which columns differ. ``--worker-overhead`` times the 12 s reference run
(brahmi2013, ``paper``) in this process and in a 1-worker LocalCluster, with Dask's default
worker configuration and with comanip's (``comanip.study.execute.QUIET_WORKERS``): wall time,
the process's CPU and the task thread's CPU per run, alternating the two configurations.

The script runs on older comanip versions too (without the build cache: its phase is then
timed without it), so that the same command times both sides of a change. ``--baseline-src DIR``
does that in one run: child processes alternate between DIR (e.g. ``/work/main/src``) and this
tree on PYTHONPATH (``--rounds`` each, the baseline once more at the end), each running this
command; the minima over each tree's children (CPU ms per run of this process, runs/s, the
phases' total) and their ratios are printed beside the load average.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from comanip.study import sweep
from comanip.study.table import TIMING_COLUMNS, read_parquet

HERE = Path(__file__).parent


def phases(study: str, sets: list[str], n: int) -> dict[str, float]:
    """CPU ms per run of each phase of ``n`` serial runs (after one warm-up run); returns
    them (and their ``total``)."""
    from comanip.scenario import build, parse_scenario
    from comanip.scenario.run import run_scenario
    from comanip.study import execute as ex
    from comanip.study import plan_study, subset

    t0 = time.process_time()
    plan = plan_study(study, sets)
    expansion = time.process_time() - t0
    runs = subset(plan, n)
    cached = "cache" in inspect.signature(build).parameters
    cache: Any = getattr(ex, "_build_cache")() if cached else None  # noqa: B009 (older)
    ex.execute_run(runs[0])  # imports, numba caches
    spent: dict[str, float] = {}

    def lap(name: str, since: float) -> float:
        now = time.process_time()
        spent[name] = spent.get(name, 0.0) + now - since
        return now

    store = ex.RunCache(tempfile.mkdtemp(prefix="bench-phases-"))
    rows = []
    for run in runs:
        t = time.process_time()
        resolved = getattr(run, "resolved", None)
        sc = resolved if resolved is not None else parse_scenario(run.scenario)
        t = lap("parse (0 when the expansion's is reused)", t)
        built = build(sc, cache) if cached else build(sc)
        t = lap("build (with the controller it checks)", t)
        controller = built.make_controller()
        t = lap("make_controller", t)
        result = run_scenario(built, controller, progress=False)
        t = lap("run_scenario (loop set-up, loop, result)", t)
        row = {"index": run.index, "run_key": run.key, "seed": run.seed}
        row.update(ex.flatten_metrics(result.metrics()))
        t = lap("metrics", t)
        rows.append(row)
        if hasattr(store, "put_many"):
            if len(rows) % 8 == 0:
                store.put_many(rows[-8:])
        else:
            store.put(row)
        lap("cache write (CPU; one file per 8 rows where batched)", t)
    shutil.rmtree(store.directory)
    total = sum(spent.values())
    print(f"phases of {len(runs)} serial runs (CPU ms per run):")
    print(f"  {'expansion of the whole study':<55} {1e3 * expansion / len(plan.runs):7.2f}")
    for name, s in spent.items():
        print(f"  {name:<55} {1e3 * s / len(runs):7.2f}")
    print(f"  {'total per run':<55} {1e3 * total / len(runs):7.2f}")
    out = {name: 1e3 * s / len(runs) for name, s in spent.items()}
    out["total"] = 1e3 * total / len(runs)
    return out


def children(args: list[str], baseline: str, rounds: int) -> None:
    """This command (``args``, without --baseline-src/--rounds) in children alternating the
    baseline tree and this one; the minima of each and their ratios."""
    here = str(HERE.parent / "src")
    got: dict[str, list[dict[str, Any]]] = {"baseline": [], "this tree": []}
    order = [("baseline", baseline), ("this tree", here)] * rounds + [("baseline", baseline)]
    for label, src in order:
        proc = subprocess.run(
            [sys.executable, __file__, *args, "--json"],
            env=dict(os.environ, PYTHONPATH=src),
            check=True,
            capture_output=True,
            text=True,
        )
        lines = proc.stdout.strip().splitlines()
        print(f"--- {label} ({src}):")
        print("\n".join("  " + line for line in lines[:-1]))
        got[label].append(json.loads(lines[-1]))
    best: dict[str, dict[str, float]] = {}
    for label, ms in got.items():
        b: dict[str, float] = {}
        for key in ms[0]:
            values = [m[key] for m in ms if key in m]
            b[key] = max(values) if key.startswith("runs_per_s") else min(values)
        best[label] = b
    print(f"minima over the children (load average now {os.getloadavg()[0]:.2f}):")
    for key in best["baseline"]:
        old, new = best["baseline"][key], best["this tree"].get(key, float("nan"))
        ratio = old / new if not key.startswith("runs_per_s") else new / old
        print(f"  {key:<45} baseline {old:9.2f}  this tree {new:9.2f}  ({ratio:.2f}x better)")


def metrics_time() -> None:
    """ms of ``compute_metrics`` + ``flatten_metrics`` of a completed 12 s brahmi2013 run."""
    import timeit

    from comanip.results import compute_metrics
    from comanip.scenario import build, load_scenario
    from comanip.scenario.run import run_scenario
    from comanip.study.execute import flatten_metrics

    result = run_scenario(build(load_scenario("brahmi2013")), progress=False)
    best = min(timeit.repeat(lambda: flatten_metrics(compute_metrics(result)), number=10, repeat=5))
    print(
        f"metrics of a completed brahmi2013 run ({result.n_samples} samples): "
        f"{100 * best:.2f} ms (best of 5 x 10; load {os.getloadavg()[0]:.2f})"
    )


def _reference_runs(n: int) -> tuple[float, float, float]:
    """Wall, process CPU and thread CPU ms per run of ``n`` 12 s reference runs (in a worker)."""
    from comanip.scenario import build, load_scenario
    from comanip.scenario.run import run_scenario

    sc = load_scenario("brahmi2013")
    w0, p0, t0 = time.perf_counter(), time.process_time(), time.thread_time()
    for _ in range(n):
        run_scenario(build(sc), progress=False)
    return (
        1e3 * (time.perf_counter() - w0) / n,
        1e3 * (time.process_time() - p0) / n,
        1e3 * (time.thread_time() - t0) / n,
    )


def worker_overhead(rounds: int = 3, n: int = 5) -> None:
    """The reference run in this process and in a 1-worker LocalCluster under Dask's default
    worker configuration and comanip's QUIET_WORKERS (module docstring); the least of each
    over ``rounds`` alternating clusters."""
    import logging

    import dask
    import distributed

    from comanip.study.execute import QUIET_WORKERS

    _reference_runs(1)
    best: dict[str, tuple[float, float, float]] = {"this process": _reference_runs(n)}
    for _ in range(rounds):
        best["this process"] = min(best["this process"], _reference_runs(n))
        for label, config in (
            ("worker, Dask's defaults", {}),
            ("worker, QUIET_WORKERS", QUIET_WORKERS),
        ):
            with dask.config.set(config):
                cluster = distributed.LocalCluster(
                    n_workers=1, threads_per_worker=1, processes=True,
                    dashboard_address=None, silence_logs=logging.ERROR,
                )  # fmt: skip
            with cluster, distributed.Client(cluster, set_as_default=False) as client:
                client.submit(_reference_runs, 1, pure=False).result()  # imports, numba caches
                got = client.submit(_reference_runs, n, pure=False).result()
            best[label] = min(best.get(label, got), got)
    print(f"the 12 s reference run, least of {rounds} x {n} runs (load {os.getloadavg()[0]:.2f}):")
    for label, (wall, cpu, thread) in best.items():
        print(
            f"  {label:<26} wall {wall:6.1f} ms, process CPU {cpu:6.1f} ms, task thread CPU "
            f"{thread:6.1f} ms (wall above the thread: {wall - thread:5.1f} ms)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", nargs="?", default=str(HERE / "studies" / "robustness_today.toml"))
    ap.add_argument("--limit", type=int, default=None, help="a seeded subset of N runs")
    ap.add_argument("--duration", type=float, default=None, help="scenario.duration override")
    ap.add_argument("--workers", default="0,2", help="backends: 0 = serial, N = LocalCluster(N)")
    ap.add_argument("--keep", default=None, help="keep the last backend's output folder here")
    ap.add_argument("--phases", type=int, default=0, help="time the phases of N serial runs")
    ap.add_argument("--compare-to", default=None, help="a study folder to compare the table to")
    ap.add_argument("--metrics", action="store_true", help="time the metrics of a 12 s run")
    ap.add_argument("--baseline-src", default=None, help="another tree's src/ beside this one")
    ap.add_argument("--rounds", type=int, default=2, help="children per tree (baseline: +1)")
    ap.add_argument("--worker-overhead", action="store_true", help="the run in a Dask worker")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker_overhead:
        worker_overhead()
        return
    if a.baseline_src:
        argv = sys.argv[1:]
        rest = []
        skip = False
        for arg in argv:
            if skip:
                skip = False
            elif arg in ("--baseline-src", "--rounds"):
                skip = True
            elif not arg.startswith(("--baseline-src=", "--rounds=")):
                rest.append(arg)
        children(rest, a.baseline_src, a.rounds)
        return
    figures: dict[str, float] = {}
    if a.metrics:
        metrics_time()
    sets = [f"scenario.duration={a.duration!r}"] if a.duration is not None else []
    tables = {}
    print(
        f"study {a.study}, limit {a.limit}, duration override {a.duration}, "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    for w in (int(x) for x in a.workers.split(",")):
        out = Path(tempfile.mkdtemp(prefix="bench-study-"))
        t0 = time.perf_counter()
        cpu0 = time.process_time()
        report = sweep(a.study, overrides=sets, out=out, workers=w, limit=a.limit, plots=False)
        total = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        st = report.stats
        # the CPU time of this process (all of a serial study; the client's share of a Dask
        # one): on a loaded machine the figure that carries over to a quiet one
        print(
            f"{st.backend:>10}: {st.n_executed} runs in {st.wall_time_s:.1f} s "
            f"({st.n_executed / st.wall_time_s:.3f} runs/s, "
            f"{1e3 * st.wall_time_s / st.n_executed:.1f} ms/run; {total:.1f} s with expansion "
            f"and writing; CPU of this process {cpu:.1f} s"
            f" = {1e3 * cpu / st.n_executed:.1f} ms/run; statuses {report.statuses}; "
            f"load average now {os.getloadavg()[0]:.2f})"
        )
        figures[f"runs_per_s (workers {w})"] = st.n_executed / st.wall_time_s
        figures[f"CPU ms per run of this process (workers {w})"] = 1e3 * cpu / st.n_executed
        table = read_parquet(out / "runs.parquet")
        tables[w] = table.drop_columns([c for c in TIMING_COLUMNS if c in table.column_names])
        if a.keep:
            shutil.rmtree(a.keep, ignore_errors=True)
            shutil.copytree(out, a.keep)
        shutil.rmtree(out)
    first = next(iter(tables.values()))
    same = all(t.equals(first) for t in tables.values())
    print(f"tables identical across backends (wall_time_s left out): {same}")
    if a.compare_to:
        other = read_parquet(Path(a.compare_to) / "runs.parquet")
        other = other.drop_columns([c for c in TIMING_COLUMNS if c in other.column_names])
        last = tables[w]
        differ = [
            c
            for c in last.column_names
            if c not in other.column_names or not last[c].equals(other[c])
        ]
        print(
            f"table identical to {a.compare_to}'s: {last.equals(other)}"
            + (f" (columns that differ: {differ})" if differ else "")
        )
    if a.phases:
        spent = phases(a.study, sets, a.phases)
        figures.update({f"phase: {name}"[:45]: ms for name, ms in spent.items()})
    if a.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
