"""Benchmark of the 6-DoF path: the plants (the Pinocchio comanip.plant.SixDofPlant and the
compiled comanip.compiled.CompiledSixDofPlant, side by side) and the 6-DoF VDC step, on the URDF
built-ins (ur5_pair, tiago_pair, panda_quad), next to the 4-DoF plants on the reference pair.

Plant: each built-in's robots and payload are assembled by inverse kinematics at the start of
its trajectory and started at rest. Printed per scenario and plant: N, the robots' n_dof, one
forward_dynamics call, one RK4 step (4 evaluations), the simulated-time ratio at 1 ms steps and
the compiled plant's speed-up over the Pinocchio one (RK4 step).

Controller and loop (``--loop``): the scenario's default controller, the median ms per control
step over the first 0.1 s of the closed loop (measurements from the plant, torques through the
actuators' limits), then the wall time per step of a 0.2 s ``run_scenario`` (controller,
plant, guards, recording; best of REPEATS runs), on each plant engine. The load average is
printed beside: on the shared machine only figures taken at the same load compare. To
compare with another checkout, run this file with its ``src`` first on PYTHONPATH.

Not a test: run ``python bench/bench_plant_sixdof.py [--loop]`` (needs the ``robots`` extra,
example-robot-data).
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
import timeit
from collections.abc import Callable

import numpy as np

from comanip.compiled import CompiledPlant
from comanip.payload import grasp_poses
from comanip.plant import Plant, PlantState
from comanip.robots.assembly import assemble_robot
from comanip.scenario import load_scenario
from comanip.scenario.build import _posture, build_payload, build_robot, build_trajectory

REPEATS = 3
DT = 1e-3


def best_us_per_call(func: Callable[[], object]) -> float:
    """Best-of-REPEATS time of one call in µs (timeit.autorange per repeat)."""
    timer = timeit.Timer(func)
    number, _ = timer.autorange()
    return min(timer.repeat(repeat=REPEATS, number=number)) / number * 1e6


def builtin_plant(name: str) -> tuple[Plant, PlantState]:
    """The built-in's plant at the start of its trajectory, at rest."""
    sc = load_scenario(name)
    robots = tuple(build_robot(r, i) for i, r in enumerate(sc.robots))
    payload = build_payload(sc.payload)
    X, _, _ = build_trajectory(sc.trajectory).evaluate(0.0)
    R = np.asarray(X[3:]).reshape(3, 3)
    yaw = math.atan2(R[1, 0], R[0, 0])
    targets = grasp_poses(payload, X)
    q = [
        assemble_robot(rb, targets[i], spec.heading + yaw, i, q_arm0=_posture(rb, spec, i))
        for i, (rb, spec) in enumerate(zip(robots, sc.robots, strict=True))
    ]
    plant = Plant(robots, payload, gravity=sc.plant.gravity)
    return plant, plant.initial_state(q, X)


def report(name: str, plant: Plant, state: PlantState) -> None:
    """Print one row per plant (Pinocchio, compiled): µs per forward_dynamics and per RK4 step
    at rest, zero torques, and the compiled plant's speed-up."""
    tau = [np.zeros(r.n_dof) for r in plant.robots]
    compiled = CompiledPlant(
        plant.robots,
        plant.payload,
        gravity=plant.gravity,
        baumgarte=plant.baumgarte,
        singularity_tolerance=plant.singularity_tolerance,
    )
    compiled.step(state, tau, DT)  # compile or load the kernels outside the timing
    dofs = ",".join(str(r.n_dof) for r in plant.robots)
    rk4_ref = 0.0
    for engine, p in (("pinocchio", plant), ("compiled", compiled)):
        fd = best_us_per_call(lambda p=p: p.forward_dynamics(state, tau))
        rk4 = best_us_per_call(lambda p=p: p.step(state, tau, DT))
        rk4_ref = rk4_ref or rk4
        print(
            f"{name:>12} {engine:>9} {plant.n_robots:>2} {dofs:>12} {fd:>20.1f} {rk4:>12.1f} "
            f"{DT * 1e6 / rk4:>16.2f} {rk4_ref / rk4:>8.1f} {os.getloadavg()[0]:>6.2f}"
        )


def loop_report(name: str, engine: str, n_steps: int = 100) -> None:
    """Print ms per controller step (default controller) and per closed-loop step."""
    from comanip.scenario.build import build
    from comanip.scenario.run import run_actuators, run_scenario

    engine_set = f'plant.engine="{engine}"'
    sc = load_scenario(name, [engine_set])
    built = build(sc)
    plant, state = built.plant, built.initial_state
    ctrl = built.make_controller()
    actuators = run_actuators(built)  # the torque limits, as in the run loop
    dt = sc.scenario.control_period
    m = plant.measure(state)
    ctrl.reset(m)
    ctrl.step(0.0, m)  # first step: kernel compilation or cache load
    ctrl.reset(m)
    spent = []
    for k in range(n_steps):
        m = plant.measure(state)
        t0 = time.perf_counter()
        cmd = ctrl.step(k * dt, m)
        spent.append(time.perf_counter() - t0)
        state = plant.step(state, actuators.apply(cmd, state), dt)
    loops = []
    for _ in range(REPEATS):
        short = build(load_scenario(name, ["scenario.duration=0.2", engine_set]))
        t0 = time.perf_counter()
        result = run_scenario(short, progress=False)
        loops.append((time.perf_counter() - t0) / (len(result.t) - 1))
    # the median step and the best run: robust to other processes preempting this one
    print(
        f"{name:>12} {engine:>9} {float(np.median(spent)) * 1e3:>14.2f} "
        f"{min(loops) * 1e3:>14.2f} {os.getloadavg()[0]:>6.2f}"
    )


def main() -> None:
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    import comanip

    print(f"comanip from {os.path.dirname(comanip.__file__)}, load {os.getloadavg()[0]:.2f}")
    print(
        f"{'scenario':>12} {'plant':>9} {'N':>2} {'n_dof':>12} {'forward_dynamics µs':>20} "
        f"{'RK4 step µs':>12} {'RK4 x real time':>16} {'speed-up':>8} {'load':>6}"
    )
    for name in ("brahmi2013", "ur5_pair", "tiago_pair", "panda_quad"):
        if name == "brahmi2013":
            from comanip.payload import brahmi2013_payload
            from comanip.robots import assemble, li_ge_wang_2008

            robots = (li_ge_wang_2008("robot1"), li_ge_wang_2008("robot2"))
            payload = brahmi2013_payload()
            X4 = np.array([1.0, 1.1, 1.0, 0.0])
            plant = Plant(robots, payload)
            state = plant.initial_state(assemble(robots, payload, X4, [np.pi / 2] * 2), X4)
        else:
            plant, state = builtin_plant(name)
        report(name, plant, state)
    if "--loop" in sys.argv[1:]:
        print(
            f"{'scenario':>12} {'plant':>9} {'controller ms':>14} {'loop ms/step':>14} {'load':>6}"
        )
        for name in ("ur5_pair", "tiago_pair", "panda_quad"):
            for engine in ("pinocchio", "compiled"):
                loop_report(name, engine)


if __name__ == "__main__":
    main()
