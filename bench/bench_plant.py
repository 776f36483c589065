"""Benchmark of the plant (comanip.plant): µs per dynamics evaluation and per integration step.

N = 2, 4, 8 reference robots (DESIGN §3) hold a 1 kg object at grasps on a circle of radius
0.5 m around its mass centre, each arm's tip pointing at the centre, platforms heading
tangentially; the closed chain is assembled by comanip.robots.assemble and started with a
consistent non-zero velocity. Printed per N: one forward_dynamics call (the KKT solve and the
N Pinocchio passes, public API), one RK4 step (4 evaluations) and one semi-implicit Euler step,
and the simulated-time ratio of the reference loop (1 ms RK4 steps, plant only).
Not a test: run ``python bench/bench_plant.py``.
"""

from __future__ import annotations

import platform
import timeit
from collections.abc import Callable

import numpy as np

from comanip.payload import Grasp, Payload, grasp_velocities
from comanip.plant import Plant, PlantState
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import assemble, li_ge_wang_2008

REPEATS = 5  # best of 5
RADIUS = 0.5
DT = 1e-3


def best_us_per_call(func: Callable[[], object]) -> float:
    """Best-of-REPEATS time of one call in µs; each repeat runs >= 0.2 s (timeit.autorange)."""
    timer = timeit.Timer(func)
    number, _ = timer.autorange()
    return min(timer.repeat(repeat=REPEATS, number=number)) / number * 1e6


def circle_plant(n: int) -> tuple[Plant, PlantState]:
    """N robots around the object, assembled, with a consistent velocity."""
    robots = tuple(li_ge_wang_2008(f"robot{i + 1}") for i in range(n))
    angles = 2.0 * np.pi * np.arange(n) / n + np.pi  # robot 1 at -x, as in the reference
    grasps = tuple(
        Grasp.at([RADIUS * np.cos(a), RADIUS * np.sin(a), 0.0], a + np.pi) for a in angles
    )
    payload = Payload(RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), grasps)
    plant = Plant(robots, payload)
    X_o = np.array([1.0, 1.1, 1.0, 0.0])
    headings = [float(a + np.pi / 2) for a in angles]
    q = assemble(robots, payload, X_o, headings)
    V_o = np.array([0.1, 0.2, 0.05, 0.1])
    target = grasp_velocities(payload, X_o, V_o)
    zeta = [np.linalg.solve(plant.grasp_jacobian(i, qi), target[i]) for i, qi in enumerate(q)]
    return plant, plant.initial_state(q, X_o, zeta, V_o)


def main() -> None:
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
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


if __name__ == "__main__":
    main()
