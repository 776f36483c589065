"""Benchmark of one control step of the controllers (comanip.control).

Prints µs per ``step(t, measurement)`` for N = 2, 4 and 8 reference robots (DESIGN §3) holding
one object at grasps evenly spaced on a circle (N = 2: the reference scenario's grasps), for
PaperVDC (adapting), ZhuVDC and the grasp PD, plus the share of the step spent in the batched
chain kinematics and in the regressor, and the cost of ``diagnostics()`` (virtual power flows,
computed on demand). The measurement is a consistent state at rest on the start pose with small
random velocities; the step's cost does not depend on the values. Not a test: run
``python bench/bench_controller.py``.
"""

from __future__ import annotations

import platform
import timeit
from collections.abc import Callable

import numpy as np

from comanip.control import PaperVDC, make_controller
from comanip.control._batch import regressor_batch
from comanip.payload import Payload, brahmi2013_payload, circular_grasps
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import assemble, li_ge_wang_2008
from comanip.signals import Measurement
from comanip.trajectories import brahmi2013_trajectory

REPEATS = 5  # best of 5
X0 = np.array([1.0, 1.1, 1.0, 0.0])


def best_us_per_call(func: Callable[[], object]) -> float:
    """Best-of-REPEATS time of one call in µs; each repeat runs >= 0.2 s (timeit.autorange)."""
    timer = timeit.Timer(func)
    number, _ = timer.autorange()
    return min(timer.repeat(repeat=REPEATS, number=number)) / number * 1e6


def system(n: int) -> tuple[tuple[object, ...], Payload, Measurement]:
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


def row(n: int) -> str:
    """One line of the table for N = n robots."""
    traj = brahmi2013_trajectory()
    robots, payload, m = system(n)
    times = {}
    for name in ("paper", "zhu", "pd"):
        c = make_controller(name, robots, payload, traj)  # type: ignore[arg-type]
        c.reset(m)
        clock = [0.0]

        def step(c=c, clock=clock) -> None:  # type: ignore[no-untyped-def]
            clock[0] += 1e-3
            c.step(clock[0], m)

        times[name] = best_us_per_call(step)
    paper = make_controller("paper", robots, payload, traj)  # type: ignore[arg-type]
    assert isinstance(paper, PaperVDC)
    paper.step(0.0, m)
    # shares: the batched kinematics of every robot stack, and the one regressor product
    groups = paper._groups
    qs = [np.array([m.q[i] for i in g.idx]) for g in groups]
    zs = [np.array([m.zeta[i] for i in g.idx]) for g in groups]

    def kinematics() -> None:
        for g, q, z in zip(groups, qs, zs, strict=True):
            g.batch.kinematics(q, z, positions=False)

    B = paper.theta_hat.shape[0]
    rng = np.random.default_rng(1)
    dV, V, w, gv = (rng.normal(size=(B, d)) for d in (6, 6, 3, 3))
    t_kin = best_us_per_call(kinematics)
    t_reg = best_us_per_call(lambda: regressor_batch(dV, V, w, gv))

    def diagnostics() -> None:
        paper._last.diagnostics = None  # type: ignore[union-attr]
        paper.diagnostics()

    t_diag = best_us_per_call(diagnostics)
    line = f"{n:3d}{times['paper']:10.1f}{times['zhu']:10.1f}{times['pd']:10.1f}"
    line += f"{times['paper'] / n:10.1f}"
    line += f"{100 * t_kin / times['paper']:8.0f}%{100 * t_reg / times['paper']:7.0f}%"
    line += f"{t_diag:9.0f}"
    return line


def main() -> None:
    print(f"comanip.control benchmark  (numpy {np.__version__}, {platform.python_version()})")
    print(f"best of {REPEATS} repeats, timeit; µs per control step")
    header = f"{'N':>3s}{'paper':>10s}{'zhu':>10s}{'pd':>10s}{'paper/N':>10s}"
    header += f"{'kinem.':>9s}{'regr.':>8s}{'diagn.':>9s}"
    print(header)
    for n in (2, 4, 8):
        print(row(n))
    print("kinem., regr.: share of the paper step; diagn.: µs of one diagnostics() call")


if __name__ == "__main__":
    main()
