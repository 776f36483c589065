"""Benchmark of the plants: µs per dynamics evaluation and per integration step.

1. The Pinocchio plant (comanip.plant), N = 2, 4, 8: one forward_dynamics call (the KKT solve
   and the N Pinocchio passes, public API), one RK4 step (4 evaluations) and one semi-implicit
   Euler step, and the simulated-time ratio of the reference loop (1 ms RK4 steps, plant only).
2. The compiled plant's RK4 step in-kernel (``_kernels.plant_advance`` over 1000 steps of 1 ms:
   no Python per step), N = 2 ... 64, the a + b·N least-squares fit and its R². With
   ``--baseline PATH`` (a copy of another revision's ``compiled/_kernels.py``, e.g. main's) the
   same figures for that kernel, imported as a separate module and timed interleaved in the same
   run (best of 3 interleaved rounds of best-of-5), and the ratio.

N reference robots (DESIGN §3) hold a 1 kg object at grasps on a circle of radius 0.5 m around
its mass centre, each arm's tip pointing at the centre, platforms heading tangentially; the
closed chain is assembled by comanip.robots.assemble and started with a consistent non-zero
velocity. The load average is printed beside the figures (the machine is shared: compare the
ratio, not the absolute figures). Not a test: run ``python bench/bench_plant.py [--baseline
PATH] [--compiled-only] [--refcounts]``.

``--refcounts`` prints the NRT_incref call sites numba left per function in the optimized LLVM
IR of the entry points a fused loop calls every step (``step``, ``plant_advance``,
``grasp_residuals``; this kernel and the baseline's, each freshly compiled in a child with an
empty NUMBA_CACHE_DIR, ~1 min each): each is an atomic call per execution of its function (a
pair with its decref), e.g. for an array argument whose last use sits in a branch or across a
call's error path.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import platform
import sys
import tempfile
import time
import timeit
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from comanip.compiled import CompiledPlant
from comanip.compiled import _kernels as kern
from comanip.payload import Grasp, Payload, grasp_velocities
from comanip.plant import Plant, PlantState
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import assemble, li_ge_wang_2008

REPEATS = 5  # best of 5
RADIUS = 0.5
DT = 1e-3
NS = (2, 4, 8, 16, 32, 64)
KERNEL_STEPS = 1000


def best_us_per_call(func: Callable[[], object]) -> float:
    """Best-of-REPEATS time of one call in µs; each repeat runs >= 0.2 s (timeit.autorange)."""
    timer = timeit.Timer(func)
    number, _ = timer.autorange()
    return min(timer.repeat(repeat=REPEATS, number=number)) / number * 1e6


def circle_plant(n: int, cls: Any = Plant) -> tuple[Any, PlantState]:
    """N robots around the object, assembled, with a consistent velocity."""
    robots = tuple(li_ge_wang_2008(f"robot{i + 1}") for i in range(n))
    angles = 2.0 * np.pi * np.arange(n) / n + np.pi  # robot 1 at -x, as in the reference
    grasps = tuple(
        Grasp.at([RADIUS * np.cos(a), RADIUS * np.sin(a), 0.0], a + np.pi) for a in angles
    )
    payload = Payload(RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), grasps)
    plant = cls(robots, payload)
    X_o = np.array([1.0, 1.1, 1.0, 0.0])
    headings = [float(a + np.pi / 2) for a in angles]
    q = assemble(robots, payload, X_o, headings)
    V_o = np.array([0.1, 0.2, 0.05, 0.1])
    target = grasp_velocities(payload, X_o, V_o)
    zeta = [np.linalg.solve(plant.grasp_jacobian(i, qi), target[i]) for i, qi in enumerate(q)]
    return plant, plant.initial_state(q, X_o, zeta, V_o)


def pinocchio_section() -> None:
    print(
        f"{'N':>3} {'forward_dynamics µs':>20} {'RK4 step µs':>12} {'SIE step µs':>12} "
        f"{'RK4 x real time':>16}"
    )
    for n in (2, 4, 8):
        plant, state = circle_plant(n)
        tau = [np.full(r.n_dof, 0.5) for r in plant.robots]
        fd = best_us_per_call(lambda p=plant, s=state, t=tau: p.forward_dynamics(s, t))
        rk = best_us_per_call(lambda p=plant, s=state, t=tau: p.step(s, t, DT))
        se = best_us_per_call(
            lambda p=plant, s=state, t=tau: p.step(s, t, DT, "semi_implicit_euler")
        )
        print(f"{n:>3} {fd:>20.1f} {rk:>12.1f} {se:>12.1f} {DT * 1e6 / rk:>16.2f}")


def load_kernels(path: str) -> ModuleType:
    """Another revision's kernel file as its own module. It is imported from a copy named by
    its content's hash (numba's cache next to the file then belongs to this module name only,
    and a second run loads the compiled baseline instead of compiling it again)."""
    text = Path(path).read_bytes()
    home = Path(tempfile.gettempdir()) / f"comanip-bench-{hashlib.sha1(text).hexdigest()[:12]}"
    home.mkdir(exist_ok=True)
    copy = home / "baseline_kernels.py"
    if not copy.exists():
        copy.write_bytes(text)
    spec = importlib.util.spec_from_file_location("baseline_kernels", copy)
    if spec is None or spec.loader is None:
        raise SystemExit(f"--baseline: cannot import {path!r}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["baseline_kernels"] = mod
    spec.loader.exec_module(mod)
    return mod


def kernel_inputs(mod: ModuleType, plant: CompiledPlant) -> tuple[Any, Any]:
    """(Params, Workspace) of kernel module ``mod`` for the plant: the parameter arrays are
    shared; the workspace is built with the widest layout any revision used (each reads only
    its own part)."""
    P = mod.Params(*plant.kernel_params)
    w = plant.kernel_workspace
    W = mod.Workspace(*[np.zeros_like(a) for a in w])
    return P, W


def kernel_us(mod: ModuleType, P: Any, W: Any, y0: np.ndarray, N: int) -> float:
    """Best-of-REPEATS µs per RK4 step of ``mod.plant_advance`` over KERNEL_STEPS steps."""
    U = np.zeros((N, W.jac.shape[2]))
    att = np.ones(N, dtype=np.int64)
    F0 = np.zeros((N, 4))
    best = np.inf
    for _ in range(REPEATS + 1):  # the first call compiles or loads
        y = y0.copy()
        t0 = time.perf_counter()
        st, done, _ = mod.plant_advance(P, W, y, U, att, DT, KERNEL_STEPS, mod.RK4, F0)
        best = min(best, time.perf_counter() - t0)
        assert st == mod.OK and done == KERNEL_STEPS, (st, done)
    return best / KERNEL_STEPS * 1e6


def fit(ns: list[int], us: list[float]) -> tuple[float, float, float]:
    A = np.column_stack([np.ones(len(ns)), np.array(ns, dtype=float)])
    y = np.array(us)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    r2 = 1.0 - float(res @ res) / float(((y - y.mean()) ** 2).sum())
    return float(coef[0]), float(coef[1]), r2


def kernel_section(baseline: str | None) -> None:
    mods: list[tuple[str, ModuleType]] = [("this", kern)]
    if baseline is not None:
        mods.append(("baseline", load_kernels(baseline)))
    print(f"\ncompiled plant, RK4 step in-kernel (plant_advance, {KERNEL_STEPS} steps of 1 ms)")
    head = f"{'N':>3} " + " ".join(f"{label + ' µs':>12}" for label, _ in mods)
    print(head + (f" {'ratio':>6}" if baseline else "") + f" {'x real time':>12} {'load':>6}")
    series: dict[str, list[float]] = {label: [] for label, _ in mods}
    for n in NS:
        plant, state = circle_plant(n, CompiledPlant)
        y0 = plant._pack(state)
        ins = [kernel_inputs(mod, plant) for _, mod in mods]
        best = [np.inf] * len(mods)
        for _ in range(3):  # interleaved rounds: both see the same machine
            for k, (_, mod) in enumerate(mods):
                best[k] = min(best[k], kernel_us(mod, *ins[k], y0, n))
        for (label, _), b in zip(mods, best, strict=True):
            series[label].append(b)
        ratio = f" {best[1] / best[0]:6.2f}" if baseline else ""
        cols = " ".join(f"{b:12.2f}" for b in best)
        print(f"{n:3d} {cols}{ratio} {1e3 * DT * 1e3 / best[0]:12.0f} {os.getloadavg()[0]:6.2f}")
    for label, us in series.items():
        a, b, r2 = fit(list(NS), us)
        print(f"fit {label:8}: µs/step = {a:.2f} + {b:.3f}·N, R² = {r2:.5f}")


REFCOUNTS = """
import json
import numpy as np
from bench_plant import circle_plant, kernel_inputs, load_kernels
from comanip.compiled import CompiledPlant
from comanip.compiled import _kernels
mod = _kernels if {path!r} == "None" else load_kernels({path!r})
plant, state = circle_plant(2, CompiledPlant)
P, W = kernel_inputs(mod, plant)
y = plant._pack(state)
U = np.zeros((2, W.jac.shape[2]))
att = np.ones(2, dtype=np.int64)
F0 = np.zeros((2, 4))
mod.step(P, W, y, U, att, 1e-3, mod.RK4, y.copy(), F0)
mod.plant_advance(P, W, y, U, att, 1e-3, 1, mod.RK4, F0)
mod.grasp_residuals(P, W, y, att, np.zeros((2, 4)))

from bench_controller import incref_sites
out = {{}}
for fn in (mod.step, mod.plant_advance, mod.grasp_residuals):
    out[fn.__name__] = incref_sites(fn.inspect_llvm(fn.signatures[0]))
print(json.dumps(out))
"""


def refcounts(path: str | None) -> dict[str, dict[str, int]]:
    """NRT_incref sites per function of the entry points' LLVM IR (kernel file ``path``, or
    this tree's for None; bench_controller's :func:`incref_sites`, in its :func:`cold_child`)."""
    from bench_controller import cold_child

    counts: dict[str, dict[str, int]] = cold_child(REFCOUNTS.format(path=str(path)))
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline", help="another revision's compiled/_kernels.py")
    parser.add_argument("--compiled-only", action="store_true", help="skip the Pinocchio plant")
    parser.add_argument(
        "--refcounts", action="store_true", help="NRT_incref sites of the entry points only"
    )
    args = parser.parse_args()
    if args.refcounts:
        for label, path in [("this", None)] + ([("baseline", args.baseline)] * bool(args.baseline)):
            print(f"NRT_incref sites per function ({label}):")
            for entry, counts in refcounts(path).items():
                print(f"  {entry}: {counts}")
        return
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    if not args.compiled_only:
        pinocchio_section()
    kernel_section(args.baseline)


if __name__ == "__main__":
    main()
