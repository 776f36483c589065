"""Wall time of the fused compiled loop on the 12 s reference run (brahmi2013, ``paper``, the
compiled plant, every step recorded as ``make run`` records it), split into its parts:

* the kernel ``fused_segment`` (wall and CPU time) and the Python around it (desired-motion
  grid, noise draws, recording, result assembly, hand-overs);
* inside the kernel, per control step: the compiled plant's RK4 step (``plant_advance`` from
  the start state), the controller step (``controller_advance`` called from an ``@njit``
  loop on bench/bench_controller.py's packed system) and the rest, the loop's own work
  (kernel minus the two). Each is the least CPU µs per step over many short samples (the
  kernel: over its segments of >= 500 steps; plant and controller: over 30 short loops): on
  a machine loaded 5-15x the sums carry the load, the minima much less of it, and the loop's
  own work is a difference of them (within about ±3 µs at load 12);
* ``--scaling N ...``: the same split against N (the four_robots circle layout, 1 s runs,
  CPU time): kernel µs per step, the Python around it per run (ms), and the fits
  ``a + b·N`` of the kernel and of the loop's own work (kernel minus plant minus controller);
* ``--profile``: the Python functions around the kernel by cProfile (one 12 s run);
* ``--cold``: the first run in a child process with an empty NUMBA_CACHE_DIR (the numba
  compile of every kernel the run calls), wall and CPU seconds, and the compile's CPU seconds
  per function exclusive of its callees' (numba's ``numba:compile`` events).

``--baseline-src DIR`` measures another source tree (e.g. a worktree of main: ``--baseline-src
/work/main/src``) in the same run: child processes alternate between DIR and this tree on
PYTHONPATH (``--rounds`` each, the baseline once more at the end), every figure is the
minimum over a tree's children, and the ratios are printed. The load average is printed beside
every figure (these machines vary up to 3x).

    python bench/bench_fused_loop.py [--repeats 3] [--baseline-src DIR [--rounds 2]]
                                     [--scaling 2 8 32]
                                     [--profile] [--cold] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

BENCH = Path(__file__).resolve().parent
CONTROL_STEPS = 12000


def _timed_kernel() -> list[float]:
    """Wrap comanip.fused_loop.fused_segment to sum its wall and CPU time; returns the sums
    and (third entry) the least CPU µs per step of any segment of >= 500 steps (the quietest
    moment: on a loaded machine the sums carry the load, the minimum much less of it)."""
    from comanip import fused_loop

    kernel = fused_loop.fused_segment
    spent = [0.0, 0.0, np.inf]

    def timed(*args: Any) -> Any:
        t0, c0 = time.perf_counter(), time.process_time()
        out = kernel(*args)
        cpu = time.process_time() - c0
        spent[0] += time.perf_counter() - t0
        spent[1] += cpu
        if out[1] >= 500:
            spent[2] = min(spent[2], cpu / out[1] * 1e6)
        return out

    fused_loop.fused_segment = timed  # type: ignore[assignment]
    return spent


def plant_us(built: Any, n_steps: int = 300, rounds: int = 30) -> float:
    """Least CPU µs per plant RK4 step (plant_advance) from the run's start state over
    ``rounds`` short runs."""
    from comanip.compiled import _kernels as pk

    plant = built.plant
    y0 = plant._pack(built.initial_state)
    n = plant.n_robots
    U = np.zeros((n, int(max(plant._nd))))
    att = np.ones(n, dtype=np.int64)
    F0 = np.zeros((n, pk.K))
    best = np.inf
    for _ in range(rounds):
        y = y0.copy()
        c0 = time.process_time()
        st, done, _ = pk.plant_advance(
            plant.kernel_params, plant.kernel_workspace, y, U, att, 1e-3, n_steps, pk.RK4, F0
        )
        best = min(best, (time.process_time() - c0) / n_steps * 1e6)
        assert st == pk.OK and done == n_steps, (st, done)
    return float(best)


_LOOP: list[Any] = []  # the @njit loop around controller_advance: compiled once per process


def controller_us(n: int) -> float:
    """Least CPU µs per in-kernel controller_advance step on bench_controller's system(n)
    over 30 short loops."""
    sys.path.insert(0, str(BENCH))
    from bench_controller import advance_loop, kernel_module, packed_paper

    kernels = kernel_module(None)
    if not _LOOP:
        _LOOP.append(advance_loop(kernels))
    p, theta0, f_internal = packed_paper(kernels, n)
    best = np.inf
    steps = max(200, 2000 // n)
    for _ in range(30):
        theta = theta0.copy()
        c0 = time.process_time()
        status = _LOOP[0](steps, p.layout, p.ib, p.fb, p.frame_buffers[0], theta, f_internal)
        best = min(best, (time.process_time() - c0) / steps * 1e6)
        assert status == kernels.OK
    return float(best)


def reference(repeats: int, controller: str, overrides: list[str]) -> dict[str, Any]:
    """The 12 s run's figures (best of ``repeats``) with the comanip on sys.path."""
    from comanip.scenario import load_scenario, with_controller
    from comanip.scenario.build import build
    from comanip.scenario.run import run_on_plant

    scenario, _ = with_controller(
        load_scenario("brahmi2013", ["plant.engine=compiled", *overrides]), controller
    )
    built = build(scenario)
    spent = _timed_kernel()
    run_on_plant(built, built.plant, built.initial_state)  # compile / load the cache
    runs = []
    for _ in range(repeats):
        spent[0] = spent[1] = 0.0  # spent[2], the least µs per step, runs on
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        result = run_on_plant(built, built.plant, built.initial_state)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        assert result.meta["loop"] == "compiled", result.meta["loop_reason"]
        runs.append(
            {"wall": wall, "cpu": cpu, "kernel": spent[0], "kernel_cpu": spent[1], "load": load,
             "python": wall - spent[0], "python_cpu": cpu - spent[1], "message": result.message}
        )  # fmt: skip
    best = min(runs, key=lambda r: r["wall"])
    plant = plant_us(built)
    ctl = controller_us(2) if controller == "paper" else float("nan")
    kernel_step = spent[2]  # the quietest segment's CPU µs per step
    return {
        "runs": runs,
        "best": best,
        "python_best": min(r["python"] for r in runs),
        "python_cpu_best": min(r["python_cpu"] for r in runs),
        "kernel_us": kernel_step,
        "plant_us": plant,
        "controller_us": ctl,
        "loop_us": kernel_step - plant - ctl,
        "load": os.getloadavg()[0],
    }


def four_robots(n: int, duration: float) -> Any:
    """The four_robots scenario with n robots on its circle (bench_backend's layout)."""
    import comanip.scenarios
    from comanip.scenario import build, load_scenario

    text = (Path(comanip.scenarios.__file__).parent / "four_robots.toml").read_text()
    robot = '[[robots]]\npreset = "li_ge_wang_2008"\nheading = 1.5707963267948966\n\n'
    head, rest = text.split("[[robots]]", 1)
    rest = rest[rest.index("[payload]") :]
    body = rest.replace("n = 4, radius = 0.5", f"n = {n}, radius = {0.5 * max(1.0, n / 4):g}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"n{n}.toml"
        path.write_text(head + robot * n + body)
        return build(
            load_scenario(path, [f"scenario.duration={duration}", 'plant.engine="compiled"'])
        )


def scaling(sizes: list[int], duration: float = 1.0) -> list[dict[str, float]]:
    """Kernel CPU µs per step, Python around it (CPU ms per run), plant and controller µs per
    step against N (best of 3 runs)."""
    from comanip.scenario.run import run_on_plant

    spent = _timed_kernel()
    rows = []
    for n in sizes:
        built = four_robots(n, duration)
        run_on_plant(built, built.plant, built.initial_state)
        best: tuple[float, float] | None = None
        for _ in range(3):
            spent[1], spent[2] = 0.0, np.inf
            c0 = time.process_time()
            r = run_on_plant(built, built.plant, built.initial_state)
            total = time.process_time() - c0
            steps = len(r.t) - 1
            cand = (min(spent[2], spent[1] / steps * 1e6), (total - spent[1]) * 1e3)
            best = cand if best is None or cand[0] < best[0] else best
        assert best is not None
        plant, ctl = plant_us(built), controller_us(n)
        rows.append({"N": n, "kernel_us": best[0], "python_ms": best[1], "plant_us": plant,
                     "controller_us": ctl, "loop_us": best[0] - plant - ctl,
                     "load": os.getloadavg()[0]})  # fmt: skip
    return rows


def profile(controller: str) -> None:
    """cProfile of one 12 s run: the top functions by own time (the kernel among them)."""
    import cProfile
    import pstats

    from comanip.scenario import load_scenario, with_controller
    from comanip.scenario.build import build
    from comanip.scenario.run import run_on_plant

    scenario, _ = with_controller(
        load_scenario("brahmi2013", ["plant.engine=compiled"]), controller
    )
    built = build(scenario)
    run_on_plant(built, built.plant, built.initial_state)
    prof = cProfile.Profile()
    prof.enable()
    run_on_plant(built, built.plant, built.initial_state)
    prof.disable()
    pstats.Stats(prof).sort_stats("tottime").print_stats(20)


COLD = """
import json, time
from numba.core import event

# exclusive compile CPU per function: each numba:compile event minus the compiles nested in it
marks = []


class Compiles(event.Listener):
    def on_start(self, e):
        marks.append((time.process_time(), str((e.data or {}).get("dispatcher", ""))))

    def on_end(self, e):
        marks.append((time.process_time(), None))


event.register("numba:compile", Compiles())
c0, t0 = time.process_time(), time.perf_counter()
from comanip.scenario import load_scenario, with_controller
from comanip.scenario.build import build
from comanip.scenario.run import run_on_plant
s, _ = with_controller(load_scenario("brahmi2013", ["plant.engine=compiled",
                                                    "scenario.duration=0.01"]), "paper")
b = build(s)
r = run_on_plant(b, b.plant, b.initial_state)
assert r.meta["loop"] == "compiled"
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
stack, own = [], {}
for t, name in marks:
    if name is not None:
        stack.append([name.split(" at ")[0].replace("CPUDispatcher(<function ", ""), t, 0.0])
    else:
        name, start, nested = stack.pop()
        own[name] = own.get(name, 0.0) + (t - start) - nested
        if stack:
            stack[-1][2] += t - start
print(json.dumps([wall, cpu, own]))
"""


def cold(src: str | None) -> tuple[float, float, dict[str, float]]:
    """(wall s, CPU s, exclusive compile CPU s per function) of a first short run in a child
    with an empty numba cache; a function's compile excludes the compiles nested in it (its
    callees'), so the figures add up to the compile's total."""
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = src
    with tempfile.TemporaryDirectory() as empty:
        env["NUMBA_CACHE_DIR"] = empty
        out = subprocess.run(
            [sys.executable, "-c", COLD], env=env, check=True, capture_output=True, text=True
        ).stdout
    wall, cpu, own = json.loads(out.strip().splitlines()[-1])
    return float(wall), float(cpu), {str(k): float(v) for k, v in own.items()}


def child(src: str, args: argparse.Namespace) -> dict[str, Any]:
    """This script's --json measurement of the tree ``src``, in a child process."""
    cmd = [sys.executable, __file__, "--json", "--repeats", str(args.repeats)]
    cmd += ["--controller", args.controller, *[f"--set={s}" for s in args.set]]
    if args.scaling:
        cmd += ["--scaling", *map(str, args.scaling)]
    proc = subprocess.run(
        cmd, env=dict(os.environ, PYTHONPATH=src), check=True, capture_output=True, text=True
    )
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def measure(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {"reference": reference(args.repeats, args.controller, args.set)}
    if args.scaling:
        out["scaling"] = scaling(args.scaling)
    return out


def merge(ms: list[dict[str, Any]]) -> dict[str, Any]:
    """The minimum of every figure over several children's measurements (the loop's own work
    recomputed from the minima)."""
    refs = [m["reference"] for m in ms]
    ref = dict(min(refs, key=lambda r: r["best"]["wall"]))
    for key in ("python_best", "python_cpu_best", "kernel_us", "plant_us", "controller_us"):
        ref[key] = min(r[key] for r in refs)
    ref["loop_us"] = ref["kernel_us"] - ref["plant_us"] - ref["controller_us"]
    ref["runs"] = [run for r in refs for run in r["runs"]]
    out: dict[str, Any] = {"reference": ref}
    if ms[0].get("scaling"):
        rows = []
        for j, row in enumerate(ms[0]["scaling"]):
            best = {k: min(m["scaling"][j][k] for m in ms) for k in row}
            best["loop_us"] = best["kernel_us"] - best["plant_us"] - best["controller_us"]
            rows.append(best)
        out["scaling"] = rows
    return out


def fit(ns: list[float], us: list[float]) -> tuple[float, float]:
    b, a = np.polyfit(np.asarray(ns, dtype=float), np.asarray(us), 1)
    return float(a), float(b)


def report(label: str, m: dict[str, Any]) -> None:
    r = m["reference"]
    b = r["best"]
    print(f"{label}:")
    for run in r["runs"]:
        print(
            f"  {run['wall']:.3f} s, CPU {run['cpu']:.3f} s ({run['message']}): kernel "
            f"{run['kernel']:.3f} s (CPU {run['kernel_cpu']:.3f} s), Python around it "
            f"{run['python']:.3f} s (CPU {run['python_cpu']:.3f} s); load {run['load']:.2f}"
        )
    print(
        f"  best {b['wall']:.3f} s, Python around the kernel at best {r['python_best'] * 1e3:.1f}"
        f" ms (CPU {r['python_cpu_best'] * 1e3:.1f} ms); per control step (CPU): kernel "
        f"{r['kernel_us']:.2f} µs = plant "
        f"{r['plant_us']:.2f} + controller {r['controller_us']:.2f} + the loop's own "
        f"{r['loop_us']:.2f} (load {r['load']:.2f})"
    )
    rows = m.get("scaling")
    if rows:
        print(
            f"  {'N':>3} {'kernel µs':>10} {'plant':>8} {'ctrl':>8} {'loop':>8} {'Python ms':>10}"
        )
        for row in rows:
            print(
                f"  {row['N']:3d} {row['kernel_us']:10.1f} {row['plant_us']:8.1f} "
                f"{row['controller_us']:8.1f} {row['loop_us']:8.1f} {row['python_ms']:10.1f}"
                f"   (load {row['load']:.2f})"
            )
        if len(rows) >= 2:
            ns = [row["N"] for row in rows]
            for key in ("kernel_us", "plant_us", "controller_us", "loop_us", "python_ms"):
                a, slope = fit(ns, [row[key] for row in rows])
                print(f"  fit {key}: {a:.2f} + {slope:.3f}·N")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--controller", default="paper")
    ap.add_argument("--set", action="append", default=[], help="scenario overrides")
    ap.add_argument("--baseline-src", help="another tree's src/ to measure beside this one")
    ap.add_argument("--rounds", type=int, default=2, help="children per tree (baseline: +1)")
    ap.add_argument("--scaling", type=int, nargs="*", default=[], help="N values (1 s runs)")
    ap.add_argument("--profile", action="store_true", help="cProfile of one 12 s run")
    ap.add_argument("--cold", action="store_true", help="first run with an empty numba cache")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.json:
        print(json.dumps(measure(args)))
        return
    if args.profile:
        profile(args.controller)
        return
    print(f"brahmi2013 [{args.controller}] 12 s, overrides {args.set}")
    if not args.baseline_src:
        report("this tree", measure(args))
    else:
        # children alternating baseline, this tree, baseline, ...: each figure is the minimum
        # over the rounds (the load drifts; the minima are the quietest moments of each)
        here_src = str(BENCH.parent / "src")
        rounds: dict[str, list[dict[str, Any]]] = {"baseline": [], "this tree": []}
        for _ in range(args.rounds):
            rounds["baseline"].append(child(args.baseline_src, args))
            rounds["this tree"].append(child(here_src, args))
        rounds["baseline"].append(child(args.baseline_src, args))
        merged = {label: merge(ms) for label, ms in rounds.items()}
        report(
            f"baseline {args.baseline_src} (minima of {args.rounds + 1} children)",
            merged["baseline"],
        )
        report(f"this tree (minima of {args.rounds} children)", merged["this tree"])
        rb, rh = merged["baseline"]["reference"], merged["this tree"]["reference"]
        print(
            f"ratio baseline / this tree: wall {rb['best']['wall'] / rh['best']['wall']:.2f}x, "
            f"kernel/step {rb['kernel_us'] / rh['kernel_us']:.2f}x, Python around "
            f"{rb['python_best'] / rh['python_best']:.2f}x (CPU "
            f"{rb['python_cpu_best'] / rh['python_cpu_best']:.2f}x), loop's own "
            f"{rb['loop_us']:.2f} -> {rh['loop_us']:.2f} µs, controller "
            f"{rb['controller_us']:.2f} -> {rh['controller_us']:.2f} µs"
        )
    if args.cold:
        for label, src in (("this tree", None), ("baseline", args.baseline_src)):
            if label == "baseline" and src is None:
                continue
            wall, cpu, own = cold(src)
            print(
                f"cold first run ({label}, empty NUMBA_CACHE_DIR): {wall:.1f} s wall, "
                f"{cpu:.1f} s CPU (load {os.getloadavg()[0]:.2f}); compile CPU "
                f"{sum(own.values()):.1f} s, the largest per function (exclusive of callees):"
            )
            for name, spent in sorted(own.items(), key=lambda kv: -kv[1])[:15]:
                print(f"  {spent:6.2f} s  {name}")


if __name__ == "__main__":
    main()
