"""Benchmark of one control step of the controllers (comanip.control): compiled vs numpy.

Prints µs per ``step(t, measurement)`` for the reference scenario (N = 2, DESIGN §3/§6) and
N = 2..64 reference robots holding one object at grasps evenly spaced on a circle, for PaperVDC
(adapting), ZhuVDC and the grasp PD, with the compiled kernels (comanip.control._kernels) of
this tree; the cost of ``diagnostics()`` (virtual power flows, computed on demand with the
readable functions); and the first-compile and warm-load times of the kernels.

``--numpy-src DIR`` measures, in the same run, the numpy controllers of the commit before the
compiled kernels (the batched ``control/_batch.py`` step), from a source tree extracted with
e.g. ``git archive 222bd10 src | tar -x -C /tmp/pre`` (then ``--numpy-src /tmp/pre/src``), in a
subprocess with that tree first on sys.path, and prints the ratio numpy / compiled.

The measurement is a consistent state at rest on the start pose with small random velocities;
the step's cost does not depend on the values. Not a test: run
``python bench/bench_controller.py [--numpy-src DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import timeit
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPEATS = 5  # best of 5
X0 = np.array([1.0, 1.1, 1.0, 0.0])
SIZES = (2, 4, 8, 16, 32, 64)
NAMES = ("paper", "zhu", "pd")


def best_us_per_call(func: Callable[[], object]) -> float:
    """Best-of-REPEATS time of one call in µs; each repeat runs >= 0.2 s (timeit.autorange)."""
    timer = timeit.Timer(func)
    number, _ = timer.autorange()
    return min(timer.repeat(repeat=REPEATS, number=number)) / number * 1e6


def system(n: int) -> tuple[tuple[Any, ...], Any, Any]:
    from comanip.payload import Payload, brahmi2013_payload, circular_grasps
    from comanip.rigid_body import RigidBodyInertia
    from comanip.robots import assemble, li_ge_wang_2008
    from comanip.signals import Measurement

    robots = tuple(li_ge_wang_2008(name=f"robot{i}") for i in range(n))
    if n == 2:
        payload = brahmi2013_payload()
    else:
        payload = Payload(RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), circular_grasps(n, 0.5), 4)
    q = assemble(robots, payload, X0, [np.pi / 2] * n)
    rng = np.random.default_rng(0)
    m = Measurement(
        0.0,
        tuple(q),
        tuple(rng.normal(scale=1e-3, size=4) for _ in range(n)),
        X0.copy(),
        rng.normal(scale=1e-3, size=4),
    )
    return robots, payload, m


def step_times(sizes: tuple[int, ...]) -> dict[str, dict[str, float]]:
    """µs per step of every controller of NAMES at every N, with the comanip on sys.path."""
    from comanip.control import make_controller
    from comanip.trajectories import brahmi2013_trajectory

    traj = brahmi2013_trajectory()
    out: dict[str, dict[str, float]] = {}
    for n in sizes:
        robots, payload, m = system(n)
        row = {}
        for name in NAMES:
            c = make_controller(name, robots, payload, traj)
            c.reset(m)
            c.step(0.0, m)  # first call: compiled kernels loaded, buffers built
            clock = [0.0]

            def step(c: Any = c, clock: list[float] = clock, m: Any = m) -> None:
                clock[0] += 1e-3
                c.step(clock[0], m)

            row[name] = best_us_per_call(step)
        paper = make_controller("paper", robots, payload, traj)
        paper.reset(m)
        paper.step(0.0, m)

        def diagnostics(paper: Any = paper) -> None:
            paper._last.diagnostics = None
            paper.diagnostics()

        row["diagnostics"] = best_us_per_call(diagnostics)
        out[str(n)] = row
    return out


def load_times() -> dict[str, float]:
    """Seconds to import the kernels and make the first step in a fresh interpreter: with the
    cache of compiled kernels (warm load) and with an empty cache (first compile)."""
    code = (
        "import time, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from bench_controller import system\n"
        "from comanip.control import make_controller\n"
        "from comanip.trajectories import brahmi2013_trajectory\n"
        "robots, payload, m = system(2)\n"
        "t0 = time.perf_counter()\n"
        "for name in ('paper', 'pd'):\n"
        "    c = make_controller(name, robots, payload, brahmi2013_trajectory())\n"
        "    c.reset(m)\n"
        "    c.step(0.0, m)\n"
        "print(time.perf_counter() - t0)\n"
    )
    result = {}
    with tempfile.TemporaryDirectory() as empty:
        for label, env_extra in (("first compile", {"NUMBA_CACHE_DIR": empty}), ("warm", {})):
            env = dict(os.environ, **env_extra)
            if label == "warm":  # make sure the default cache is filled first
                subprocess.run(
                    [sys.executable, "-c", code], env=env, check=True, capture_output=True
                )
            proc = subprocess.run(
                [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
            )
            result[label] = float(proc.stdout.strip().splitlines()[-1])
    return result


def numpy_times(src: str, sizes: tuple[int, ...]) -> dict[str, dict[str, float]]:
    """step_times() of the comanip in ``src`` (the numpy controllers), in a subprocess."""
    env = dict(os.environ, PYTHONPATH=src)
    proc = subprocess.run(
        [sys.executable, __file__, "--json", "--sizes", *map(str, sizes)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    result: dict[str, dict[str, float]] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--numpy-src", help="src/ of the pre-compiled-kernels commit")
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SIZES))
    parser.add_argument("--json", action="store_true", help="print the step times as JSON only")
    args = parser.parse_args()
    sizes = tuple(args.sizes)
    if args.json:
        print(json.dumps(step_times(sizes)))
        return
    import comanip

    print(f"comanip.control benchmark  (numpy {np.__version__}, {platform.python_version()})")
    print(f"compiled: {Path(comanip.__file__).parent}")
    print(f"best of {REPEATS} repeats, timeit; µs per control step")
    t0 = time.perf_counter()
    compiled = step_times(sizes)
    base = numpy_times(args.numpy_src, sizes) if args.numpy_src else None
    if base is not None:
        print(f"numpy: {args.numpy_src} (the batched numpy step before the kernels)")
    header = f"{'N':>3s}" + "".join(f"{n:>10s}" for n in NAMES) + f"{'paper/N':>9s}"
    if base is not None:
        header += "".join(f"{'np ' + n:>10s}" for n in NAMES)
        header += "".join(f"{'x ' + n:>8s}" for n in NAMES)
    header += f"{'diagn.':>9s}"
    print(header)
    for n in sizes:
        row = compiled[str(n)]
        line = f"{n:3d}" + "".join(f"{row[name]:10.1f}" for name in NAMES)
        line += f"{row['paper'] / n:9.2f}"
        if base is not None:
            b = base[str(n)]
            line += "".join(f"{b[name]:10.1f}" for name in NAMES)
            line += "".join(f"{b[name] / row[name]:8.1f}" for name in NAMES)
        line += f"{row['diagnostics']:9.0f}"
        print(line)
    print("N = 2 is the reference scenario's system; x: numpy / compiled;")
    print("diagn.: µs of one diagnostics() call with power flows (readable functions)")
    loads = load_times()
    print(
        f"kernels, fresh interpreter, paper + pd first step: first compile "
        f"{loads['first compile']:.1f} s, warm load (cache=True) {loads['warm']:.2f} s"
    )
    print(f"(benchmark wall time {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
