"""Benchmark of the plant backends (issue 12): the compiled plant (comanip.compiled) against the
Pinocchio plant (comanip.plant) in the same run.

Printed:

1. numba compilation: the plant's compile time (a child process with an empty numba cache
   directory: import, build a plant, one step) and the warm load time (a second child on the
   filled cache), each as wall time of the whole child and of the first step alone, and user
   CPU; then a true first run (``comanip run brahmi2013`` for 0.1 s without figures: the plant,
   the controller and the fused loop compiled), cold and warm, wall and user CPU;
2. per-step µs of one RK4 plant step (1 ms) for both backends through the public API
   (``Plant.step``), their ratio, and the compiled kernel alone
   (``_kernels.plant_advance`` over 1000 steps: no Python per step);
3. µs per step against N = 2, 4, 8, 16, 32, 64 (compiled; Pinocchio up to 8), the a + b·N least
   squares fit and its R², and the plant-only real-time factor (1 ms / µs per step);
4. the closed loop (``comanip run brahmi2013`` for 1 s, paper controller, 1 ms control and plant
   steps) on both backends: µs per control step of the whole loop, of the plant (2.), and the
   rest (controller, sensors, guards, recording: loop minus plant), and the real-time factor;
5. issue 12's acceptance 2: the brahmi2013 closed loop as ``make run`` runs it (paper, 12 s,
   every step recorded) on the Pinocchio backend (Python loop) and on the compiled backend
   (the fused loop of comanip.fused_loop, ``meta["loop"]``), and the compiled backend's Python
   loop for reference, side by side: wall time, real-time factor, the ratio, and the load
   average beside them (the fused loop: median of 5 runs, with min and max); then the fused
   loop's µs per control step against N (the four_robots scenario's circle layout with N
   robots, 0.2 s, best of 5) with the a + b·N fit and R².

N robots (the reference robot, DESIGN §3) hold a 1 kg object at grasps on a circle of radius
0.5 m, assembled by comanip.robots.assemble, with a consistent non-zero velocity. Best of 5
repeats; a loaded machine shows in the figures. Not a test: run
``python bench/bench_backend.py`` (``--acceptance``: section 5 only).
"""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import timeit
from collections.abc import Callable
from typing import Any

import numpy as np

from comanip.compiled import CompiledPlant
from comanip.compiled import _kernels as kern
from comanip.payload import Grasp, Payload, grasp_velocities
from comanip.plant import Plant, PlantState
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import assemble, li_ge_wang_2008
from comanip.scenario.run import run_on_plant

REPEATS = 5
RADIUS = 0.5
DT = 1e-3
NS = (2, 4, 8, 16, 32, 64)
PIN_MAX_N = 8
ACCEPTANCE_REPEATS = {("pinocchio", True): 1, ("compiled", False): 1, ("compiled", True): 5}
"""Runs per backend in section 5 (the median is reported): the Pinocchio run takes ~35 s; the
fused loop's 0.3 s run is the one a passing process or a timer tick can spoil."""
SCALING_REPEATS = 5
"""Timed runs per N of the fused loop's N scaling (the best is fitted: the fit is about the cost
of the work, and a run's outliers on a shared machine are interruptions, not work)."""

CHILD = """
import time
t0 = time.perf_counter()
import numpy as np
from comanip.compiled import CompiledPlant
from comanip.payload import brahmi2013_payload
from comanip.robots import li_ge_wang_2008
p = CompiledPlant((li_ge_wang_2008("a"), li_ge_wang_2008("b")), brahmi2013_payload())
s = p.initial_state(
    [[-0.5, 0.1, np.pi / 2, -np.pi / 2, 0.0], [2.5, 0.1, np.pi / 2, np.pi / 2, 0.0]],
    [1.0, 1.1, 1.0, 0.0],
)
t1 = time.perf_counter()
p.step(s, [np.zeros(4), np.zeros(4)], 1e-3)
p.project_velocities(s)
p.energy(s)
t2 = time.perf_counter()
print(t2 - t0, t2 - t1)
"""


def best_us_per_call(func: Callable[[], object]) -> float:
    """Best-of-REPEATS time of one call in µs; each repeat runs >= 0.2 s (timeit.autorange)."""
    timer = timeit.Timer(func)
    number, _ = timer.autorange()
    return min(timer.repeat(repeat=REPEATS, number=number)) / number * 1e6


def circle(n: int, cls: Any) -> tuple[Any, PlantState]:
    """N reference robots around the object, assembled, with a consistent velocity."""
    robots = tuple(li_ge_wang_2008(f"robot{i + 1}") for i in range(n))
    angles = 2.0 * np.pi * np.arange(n) / n + np.pi
    grasps = tuple(
        Grasp.at([RADIUS * np.cos(a), RADIUS * np.sin(a), 0.0], a + np.pi) for a in angles
    )
    payload = Payload(RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), grasps)
    plant = cls(robots, payload)
    X_o = np.array([1.0, 1.1, 1.0, 0.0])
    q = assemble(robots, payload, X_o, [float(a + np.pi / 2) for a in angles])
    V_o = np.array([0.1, 0.2, 0.05, 0.1])
    target = grasp_velocities(payload, X_o, V_o)
    zeta = [np.linalg.solve(plant.grasp_jacobian(i, qi), target[i]) for i, qi in enumerate(q)]
    return plant, plant.initial_state(q, X_o, zeta, V_o)


def _timed_child(args: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """Run a child process; its wall time, its user CPU time (with its own children's) and its
    stdout."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
    t0 = time.perf_counter()
    out = subprocess.run(args, env=env, capture_output=True, text=True, check=True).stdout
    wall = time.perf_counter() - t0
    return wall, resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - before, out


def compile_times() -> None:
    """Issue 12's first-run compile time: (a) the plant alone (a child importing, building a
    plant, one step, project_velocities, energy) and (b) a true first run, ``comanip run
    brahmi2013`` for 0.1 s without figures (plant, controller, fused loop and everything the
    command line compiles), each on an empty NUMBA_CACHE_DIR and then again on the cache it
    filled (warm): process wall time and user CPU time."""
    env = dict(os.environ)
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache  # the child's own empty cache: a true first run
        for label in ("first run (compile)", "warm (cached)"):
            wall, user, out = _timed_child([sys.executable, "-c", CHILD], env)
            inner, first = (float(v) for v in out.split())
            rows.append((label, wall, user, inner, first))
    print(
        "\nnumba compilation, plant alone (child process, 2 reference robots; "
        f"load {os.getloadavg()[0]:.2f})"
    )
    print(
        f"{'':22} {'process s':>10} {'user CPU s':>11} {'import+build+step s':>20} "
        f"{'first step s':>13}"
    )
    for label, wall, user, inner, first in rows:
        print(f"{label:22} {wall:10.2f} {user:11.2f} {inner:20.2f} {first:13.2f}")
    runs = []
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out_dir:
        env["NUMBA_CACHE_DIR"] = cache
        run = [sys.executable, "-m", "comanip", "run", "brahmi2013", "--quiet", "--no-plots",
               "--set", "scenario.duration=0.1", "--out", out_dir]  # fmt: skip
        for label in ("first run (compile)", "warm (cached)"):
            wall, user, _ = _timed_child(run, env)
            runs.append((label, wall, user))
    print(
        f"\nfirst `comanip run brahmi2013` (0.1 s, --no-plots, empty numba cache, then warm; "
        f"load {os.getloadavg()[0]:.2f})"
    )
    print(f"{'':22} {'process s':>10} {'user CPU s':>11}")
    for label, wall, user in runs:
        print(f"{label:22} {wall:10.2f} {user:11.2f}")


def step_us(plant: Any, state: PlantState) -> float:
    tau = [np.zeros(r.n_dof) for r in plant.robots]
    return best_us_per_call(lambda: plant.step(state, tau, DT))


def kernel_us(plant: CompiledPlant, state: PlantState, n_steps: int = 1000) -> float:
    """µs per step of plant_advance (the fused-loop entry: no Python per step)."""
    y0 = plant._pack(state)
    U = np.zeros_like(plant._U)
    att = np.ones(plant.n_robots, dtype=np.int64)
    F0 = np.zeros((plant.n_robots, 4))
    P, W = plant.kernel_params, plant.kernel_workspace

    def go() -> None:
        y = y0.copy()
        st, done, _ = kern.plant_advance(P, W, y, U, att, DT, n_steps, kern.RK4, F0)
        assert st == kern.OK and done == n_steps, (st, done)

    go()
    return best_us_per_call(go) / n_steps


def fit(ns: list[int], us: list[float]) -> tuple[float, float, float]:
    A = np.column_stack([np.ones(len(ns)), np.array(ns, dtype=float)])
    y = np.array(us)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    r2 = 1.0 - float(res @ res) / float(((y - y.mean()) ** 2).sum())
    return float(coef[0]), float(coef[1]), r2


def scaling() -> tuple[float, float]:
    print("\nµs per RK4 step (1 ms) against N")
    print(
        f"{'N':>3} {'pinocchio step':>15} {'compiled step':>14} {'ratio':>7} "
        f"{'kernel only':>12} {'x real time (kernel)':>21}"
    )
    ns, api, ker = [], [], []
    first = (0.0, 0.0)
    for n in NS:
        cp, cs = circle(n, CompiledPlant)
        c_us = step_us(cp, cs)
        k_us = kernel_us(cp, cs)
        p_txt, r_txt = "-", "-"
        if n <= PIN_MAX_N:
            pp, ps = circle(n, Plant)
            p_us = step_us(pp, ps)
            p_txt, r_txt = f"{p_us:15.1f}", f"{p_us / c_us:7.1f}"
            if n == 2:
                first = (p_us, c_us)
        ns.append(n)
        api.append(c_us)
        ker.append(k_us)
        print(
            f"{n:3d} {p_txt:>15} {c_us:14.1f} {r_txt:>7} {k_us:12.2f} {1e3 * DT * 1e3 / k_us:21.0f}"
        )
    for label, us in (("compiled step (API)", api), ("kernel only", ker)):
        a, b, r2 = fit(ns, us)
        print(f"fit {label:20}: µs/step = {a:.2f} + {b:.3f}·N, R² = {r2:.5f}")
    return first


def closed_loop(plant_us: tuple[float, float]) -> None:
    from comanip.scenario import build, load_scenario
    from comanip.scenario.run import run_scenario

    print("\nclosed loop: brahmi2013, paper controller, 1 s (1000 control steps of 1 ms)")
    print(
        f"{'backend':>10} {'loop µs/step':>13} {'plant µs':>9} {'rest µs':>8} {'x real time':>12}"
    )
    for engine, p_us in zip(("pinocchio", "compiled"), plant_us, strict=True):
        sc = load_scenario("brahmi2013", ["scenario.duration=1.0", f'plant.engine="{engine}"'])
        built = build(sc)
        run_scenario(build(load_scenario("brahmi2013", ["scenario.duration=0.01"])))  # warm-up
        best = np.inf
        for _ in range(2):
            t0 = time.perf_counter()
            r = run_scenario(built, progress=False)
            best = min(best, time.perf_counter() - t0)
            assert r.success, r.message
        n = len(r.t) - 1
        loop = best / n * 1e6
        rtf = 1e3 * DT * 1e3 / loop
        print(f"{engine:>10} {loop:13.0f} {p_us:9.0f} {loop - p_us:8.0f} {rtf:12.2f}")


def acceptance_loop() -> None:
    """Section 5: the 12 s reference run on both backends, in this run."""
    from comanip.scenario import build, load_scenario
    from comanip.scenario.run import run_scenario

    print("\nclosed loop as `make run`: brahmi2013, paper, 12 s, every step recorded")
    print(f"{'backend':>10} {'loop':>9} {'wall s':>8} {'x real time':>12} {'load 1 min':>11}")
    walls: dict[str, float] = {}
    for engine, fused in (("pinocchio", True), ("compiled", False), ("compiled", True)):
        built = build(load_scenario("brahmi2013", [f'plant.engine="{engine}"']))
        if engine == "compiled":  # compile or load the kernels outside the timing
            short = build(
                load_scenario("brahmi2013", ["scenario.duration=0.01", 'plant.engine="compiled"'])
            )
            run_on_plant(short, short.plant, short.initial_state, fused=fused)
        times = []
        for _ in range(ACCEPTANCE_REPEATS[engine, fused]):
            t0 = time.perf_counter()
            r = run_on_plant(built, built.plant, built.initial_state, fused=fused)
            times.append(time.perf_counter() - t0)
            assert r.success, r.message
        wall = float(np.median(times))
        loop = r.meta["loop"]
        walls[f"{engine}/{loop}"] = wall
        load = os.getloadavg()[0]
        spread = f"  (min {min(times):.3f}, max {max(times):.3f}, {len(times)} runs)"
        print(f"{engine:>10} {loop:>9} {wall:8.3f} {12.0 / wall:12.1f} {load:11.2f}", end="")
        print(spread if len(times) > 1 else "")
    ratio = walls["pinocchio/python"] / walls["compiled/compiled"]
    print(f"ratio pinocchio / compiled fused: {ratio:.1f}x (acceptance: >= 150x, <= 0.060 s)")
    del run_scenario


def fused_scaling() -> None:
    """Section 5, second part: the fused closed loop's cost against N."""
    from pathlib import Path

    import comanip.scenarios
    from comanip.scenario import build, load_scenario

    text = (Path(comanip.scenarios.__file__).parent / "four_robots.toml").read_text()
    robot = '[[robots]]\npreset = "li_ge_wang_2008"\nheading = 1.5707963267948966\n\n'
    head, rest = text.split("[[robots]]", 1)
    rest = rest[rest.index("[payload]") :]
    print(
        "\nfused closed loop (paper controller, compiled plant) against N: 0.2 s runs, "
        f"best of {SCALING_REPEATS}"
    )
    print(f"{'N':>3} {'µs/control step':>16} {'x real time':>12}")
    ns, us = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for n in NS:
            body = rest.replace(
                "n = 4, radius = 0.5", f"n = {n}, radius = {0.5 * max(1.0, n / 4):g}"
            )
            path = Path(tmp) / f"n{n}.toml"
            path.write_text(head + robot * n + body)
            try:
                built = build(
                    load_scenario(path, ["scenario.duration=0.2", 'plant.engine="compiled"'])
                )
                run_on_plant(built, built.plant, built.initial_state)  # warm-up
                wall = np.inf
                for _ in range(SCALING_REPEATS):
                    t0 = time.perf_counter()
                    r = run_on_plant(built, built.plant, built.initial_state)
                    wall = min(wall, time.perf_counter() - t0)
            except Exception as exc:  # a layout the assembly refuses: say so, go on
                print(f"{n:3d} failed: {exc}")
                continue
            assert r.meta["loop"] == "compiled", r.meta["loop_reason"]
            per = wall / (len(r.t) - 1) * 1e6
            ns.append(n)
            us.append(per)
            print(f"{n:3d} {per:16.1f} {1e3 * DT * 1e3 / per:12.1f}")
    if len(ns) >= 3:
        a, b, r2 = fit(ns, us)
        print(f"fit fused loop: µs/control step = {a:.2f} + {b:.3f}·N, R² = {r2:.5f}")


def main() -> None:
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    compile_times()
    if "--acceptance" not in sys.argv:
        first = scaling()
        closed_loop(first)
    acceptance_loop()
    fused_scaling()


if __name__ == "__main__":
    main()
