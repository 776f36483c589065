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

In-kernel figures (issue 12; a Python call of a kernel with many array arguments costs ~10 µs,
so single calls from Python say little): µs per VDC step of ``controller_advance`` called 5000
times from an ``@njit`` loop on the paper controller's packed buffers, wall and CPU time (CPU
time is the steadier figure on a shared machine), N = 2..64, with the ``a + b·N`` least-squares
fit and its R²; and the controller kernels' cold compile (a child process with an empty
NUMBA_CACHE_DIR: the first ``controller_advance`` call), wall and CPU seconds; and the ms of
one ``pack_vdc`` (the compiled step's per-run set-up) at N = 2.
``--baseline-kernels FILE`` times another version of ``comanip/control/_kernels.py`` (e.g.
main's, copied to /tmp: ``git show main:src/comanip/control/_kernels.py > /tmp/k/old_k.py``)
side by side in the same run, imported from that file as a module, with its own packing.
``--kernel-only`` prints the in-kernel figures alone; ``--refcounts`` the NRT_incref call
sites left per kernel function (this tree and the baseline), from inspect_llvm. With a
baseline, both versions are also timed interleaved (the minimum over rounds that alternate
them: CPU time, the figure to compare on a loaded machine).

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
from types import ModuleType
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


def kernel_module(path: str | None) -> ModuleType:
    """This tree's comanip.control._kernels, or the kernel file ``path`` as its own module."""
    if path is None:
        from comanip.control import _kernels

        return _kernels
    import importlib.util

    spec = importlib.util.spec_from_file_location("baseline_control_kernels", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def packed_paper(kernels: ModuleType, n: int) -> tuple[Any, Any, Any]:
    """``kernels.pack_vdc`` of the paper controller on system(n), its frame filled with the
    measurement and the desired motion at t = 0.5 s (as vdc._Fast and _VDCBase.step do), the
    estimates and the internal-wrench state."""
    from comanip.control import make_controller
    from comanip.trajectories import brahmi2013_trajectory

    robots, payload, m = system(n)
    c: Any = make_controller("paper", robots, payload, brahmi2013_trajectory())
    p = kernels.pack_vdc(
        c.robots, p_grasp=c._p_grasp, grasp_yaw=c._grasp_yaw, alpha=c._alpha,
        theta_row=np.array(c._offsets, dtype=np.int64), lam=c.lam, gravity=c.gravity,
        max_condition=c.max_condition, period=c._period, adapt=c.adapt, gamma=c._Gamma,
        K_diag=c._K_diag, damping=None, f_int=c.f_int, internal_gain=c._internal_force_gain,
        rho=c._rho, lower=c._bounds.lower, upper=c._bounds.upper,
    )  # fmt: skip
    frame = p.frames[0]
    frame["q"][:], frame["zeta"][:] = np.concatenate(m.q), np.concatenate(m.zeta)
    X_d, V_d, A_d = c.trajectory.evaluate(0.5)
    for name, value in (("X_o", m.X_o), ("V_o", m.V_o), ("X_d", X_d), ("V_d", V_d), ("A_d", A_d)):
        p.f[name][:] = value
    p.i["flags"][kernels.FLAG_NOMINAL] = 1
    return p, c._theta_hat.copy(), np.zeros((n, 4))


def pack_ms(kernels: ModuleType, n: int) -> float:
    """Best-of-REPEATS ms of one ``kernels.pack_vdc`` of the paper controller on system(n) (the
    controller's per-run set-up of its compiled step)."""
    from comanip.control import make_controller
    from comanip.trajectories import brahmi2013_trajectory

    robots, payload, _ = system(n)
    c: Any = make_controller("paper", robots, payload, brahmi2013_trajectory())

    def pack() -> None:
        kernels.pack_vdc(
            c.robots, p_grasp=c._p_grasp, grasp_yaw=c._grasp_yaw, alpha=c._alpha,
            theta_row=np.array(c._offsets, dtype=np.int64), lam=c.lam, gravity=c.gravity,
            max_condition=c.max_condition, period=c._period, adapt=c.adapt, gamma=c._Gamma,
            K_diag=c._K_diag, damping=None, f_int=c.f_int,
            internal_gain=c._internal_force_gain, rho=c._rho, lower=c._bounds.lower,
            upper=c._bounds.upper,
        )  # fmt: skip

    return best_us_per_call(pack) / 1e3


def advance_loop(kernels: ModuleType) -> Any:
    """An ``@njit`` loop calling ``kernels.controller_advance`` n times."""
    from numba import njit

    advance = kernels.controller_advance

    @njit
    def loop(n, lay, ib, fb, fr, theta, f_internal):  # type: ignore[no-untyped-def]
        status = 0
        for _ in range(n):
            status |= advance(lay, ib, fb, fr, theta, f_internal)
        return status

    return loop


def in_kernel_us(kernels: ModuleType, loop: Any, n: int, steps: int = 5000) -> tuple[float, float]:
    """Best-of-REPEATS (wall, CPU) µs per in-kernel controller_advance step on system(n)."""
    p, theta0, f_internal = packed_paper(kernels, n)
    fr = p.frame_buffers[0]
    assert loop(1, p.layout, p.ib, p.fb, fr, theta0.copy(), f_internal) == kernels.OK
    wall = cpu = np.inf
    for _ in range(REPEATS):
        theta = theta0.copy()
        t0, c0 = time.perf_counter(), time.process_time()
        status = loop(steps, p.layout, p.ib, p.fb, fr, theta, f_internal)
        t1, c1 = time.perf_counter(), time.process_time()
        assert status == kernels.OK
        wall, cpu = min(wall, (t1 - t0) / steps * 1e6), min(cpu, (c1 - c0) / steps * 1e6)
    return wall, cpu


def linear_fit(ns: tuple[int, ...], us: list[float]) -> tuple[float, float, float]:
    """Least squares ``us ≈ a + b N``: (a, b, R²)."""
    x, y = np.asarray(ns, dtype=float), np.asarray(us)
    b, a = np.polyfit(x, y, 1)
    resid = y - (a + b * x)
    return float(a), float(b), float(1.0 - resid @ resid / ((y - y.mean()) @ (y - y.mean())))


COLD = """
import sys, time
sys.path.insert(0, {bench!r})
from bench_controller import advance_loop, kernel_module, packed_paper
kernels = kernel_module({path!r})
p, theta, f_internal = packed_paper(kernels, 2)
t0, c0 = time.perf_counter(), time.process_time()
kernels.controller_advance(p.layout, p.ib, p.fb, p.frame_buffers[0], theta, f_internal)
print(time.perf_counter() - t0, time.process_time() - c0)
"""


def cold_compile(path: str | None) -> tuple[float, float]:
    """(wall, CPU) s of the first controller_advance call in a child with an empty cache."""
    code = COLD.format(bench=str(Path(__file__).parent), path=path)
    with tempfile.TemporaryDirectory() as empty:
        proc = subprocess.run(
            [sys.executable, "-c", code], env=dict(os.environ, NUMBA_CACHE_DIR=empty),
            check=True, capture_output=True, text=True,
        )  # fmt: skip
    wall, cpu = proc.stdout.split()[-2:]
    return float(wall), float(cpu)


def interleaved(
    sizes: tuple[int, ...], versions: list[tuple[str, str | None]], rounds: int = 30
) -> None:
    """CPU µs per in-kernel step of each version, the minimum over ``rounds`` rounds that
    alternate the versions (on a loaded machine the separate best-of-5 figures drift with the
    load between them; the minimum of interleaved short runs compares like with like)."""
    setups = []
    for _, path in versions:
        kernels = kernel_module(path)
        loop = advance_loop(kernels)
        setups.append([(kernels, loop, *packed_paper(kernels, n)) for n in sizes])
    best = np.full((len(versions), len(sizes)), np.inf)
    for _ in range(rounds):
        for j, n in enumerate(sizes):
            for v, per_size in enumerate(setups):
                kernels, loop, p, theta0, f_internal = per_size[j]
                steps = max(200, 4000 // n)
                theta = theta0.copy()
                c0 = time.thread_time()
                status = loop(steps, p.layout, p.ib, p.fb, p.frame_buffers[0], theta, f_internal)
                best[v, j] = min(best[v, j], (time.thread_time() - c0) / steps * 1e6)
                assert status == kernels.OK
    print(f"interleaved, CPU µs per step, min of {rounds} rounds (load {os.getloadavg()[0]:.2f}):")
    print(f"{'N':>4s}" + "".join(f"{label[:28]:>30s}" for label, _ in versions))
    for j, n in enumerate(sizes):
        print(f"{n:4d}" + "".join(f"{best[v, j]:30.2f}" for v in range(len(versions))))
    if len(sizes) >= 2:
        for v, (label, _) in enumerate(versions):
            a, b, _ = linear_fit(sizes, list(best[v]))
            print(f"  {label}: a + b N with a = {a:.2f} µs, b = {b:.3f} µs")


def kernel_report(sizes: tuple[int, ...], baseline: str | None) -> None:
    """The in-kernel step times against N (this tree, and ``baseline`` beside it), their fits,
    and the cold compile times, with the load average beside each."""
    versions: list[tuple[str, str | None]] = [("this tree", None)]
    if baseline is not None:
        versions.append((f"baseline {baseline}", baseline))
    print("\nin-kernel controller_advance (paper, adapting), µs per step, best of", REPEATS)
    for label, path in versions:
        kernels = kernel_module(path)
        loop = advance_loop(kernels)
        rows = [(n, *in_kernel_us(kernels, loop, n)) for n in sizes]
        print(f"{label}: (load average {os.getloadavg()[0]:.2f})")
        print(f"{'N':>4s} {'wall':>9s} {'CPU':>9s} {'CPU/N':>7s}")
        for n, wall, cpu in rows:
            print(f"{n:4d} {wall:9.2f} {cpu:9.2f} {cpu / n:7.2f}")
        if len(sizes) >= 3:
            for what, col in (("wall", 1), ("CPU", 2)):
                a, b, r2 = linear_fit(sizes, [row[col] for row in rows])
                print(f"  {what}: a + b N with a = {a:.2f} µs, b = {b:.3f} µs, R² = {r2:.4f}")
    if baseline is not None:
        interleaved(sizes, versions)
    print("pack_vdc (paper, N = 2), ms, best of", REPEATS)
    for label, path in versions:
        ms = pack_ms(kernel_module(path), 2)
        print(f"  {label}: {ms:.3f} ms (load average {os.getloadavg()[0]:.2f})")
    print("controller kernels' cold compile (child, empty NUMBA_CACHE_DIR, first call):")
    for label, path in versions:
        wall, cpu = cold_compile(path)
        print(
            f"  {label}: {wall:.1f} s wall, {cpu:.1f} s CPU (load average {os.getloadavg()[0]:.2f})"
        )


def incref_sites(ir: str) -> dict[str, int]:
    """NRT_incref call sites per function (the last part of its mangled numba name) in numba's
    LLVM IR ``ir``. Each is an atomic call per execution of the function (a pair with its
    decref): what numba's refcount pruning left, e.g. for an array argument whose last use is
    inside a branch. Shared with bench_plant.py."""
    import collections
    import re

    def name(symbol: str) -> str:  # the last length-prefixed part of a mangled numba name
        parts, i = [], 3
        while i < len(symbol) and symbol[i].isdigit():
            j = i
            while symbol[j].isdigit():
                j += 1
            parts.append(symbol[j : j + int(symbol[i:j])])
            i = j + int(symbol[i:j])
        return parts[-1] if parts else symbol

    count: collections.Counter[str] = collections.Counter()
    current = None
    for line in ir.splitlines():
        m = re.match(r'define .*@"?(_ZN[^"( ]+)', line)
        if m:
            current = name(m.group(1))
        elif line.startswith("}"):
            current = None
        elif current and "@NRT_incref" in line:
            count[current] += 1
    return dict(count)


def cold_child(code: str) -> Any:
    """Run ``code`` in a child Python with an empty NUMBA_CACHE_DIR (numba inspects freshly
    compiled code only) and this folder on sys.path; the last line it prints, as JSON."""
    code = f"import sys\nsys.path.insert(0, {str(Path(__file__).parent)!r})\n" + code
    with tempfile.TemporaryDirectory() as empty:
        proc = subprocess.run(
            [sys.executable, "-c", code], env=dict(os.environ, NUMBA_CACHE_DIR=empty),
            check=True, capture_output=True, text=True,
        )  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


REFCOUNTS = """
import json
from bench_controller import incref_sites, kernel_module, packed_paper
kernels = kernel_module({path!r})
p, theta, f_internal = packed_paper(kernels, 2)
kernels.controller_advance(p.layout, p.ib, p.fb, p.frame_buffers[0], theta, f_internal)
ir = kernels.controller_advance.inspect_llvm(kernels.controller_advance.signatures[0])
print(json.dumps(incref_sites(ir)))
"""


def refcounts(path: str | None) -> dict[str, int]:
    """NRT_incref call sites per function of controller_advance's optimized LLVM IR
    (:func:`incref_sites`, in a :func:`cold_child`)."""
    counts: dict[str, int] = cold_child(REFCOUNTS.format(path=path))
    return counts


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
    parser.add_argument("--baseline-kernels", help="another control/_kernels.py to time beside")
    parser.add_argument("--kernel-only", action="store_true", help="the in-kernel figures only")
    parser.add_argument(
        "--refcounts", action="store_true", help="NRT_incref sites per kernel function only"
    )
    args = parser.parse_args()
    sizes = tuple(args.sizes)
    if args.refcounts:
        for label, path in [("this tree", None), ("baseline", args.baseline_kernels)]:
            if label == "this tree" or path is not None:
                print(f"{label}: NRT_incref call sites per function: {refcounts(path)}")
        return
    if args.json:
        print(json.dumps(step_times(sizes)))
        return
    if args.kernel_only:
        kernel_report(sizes, args.baseline_kernels)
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
    kernel_report(sizes, args.baseline_kernels)
    print(f"(benchmark wall time {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
