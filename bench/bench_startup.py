"""Benchmark of start-up and of ``make run``.

1. Wall time of ``comanip --help``, ``comanip list`` and ``comanip validate brahmi2013`` as fresh
   processes (the console script next to this Python). Each command runs RUNS times after one
   warm-up run (which fills the OS file cache and Python's bytecode cache: the children run
   without PYTHONDONTWRITEBYTECODE, as an ordinary installation does; with it set every start
   compiles comanip's ~40 modules again, about 0.2 s); min and median wall times are printed,
   and which of the heavy modules (Pinocchio, matplotlib, scipy, tqdm) the command loaded, from
   ``python -X importtime``. The target is ``validate brahmi2013`` under 0.5 s on an idle
   machine.
2. The split of ``make run`` (``comanip run brahmi2013`` then ``comanip replay``, issue 12
   acceptance 4: under 10 s on a quiet machine), measured in one fresh process per stage as
   the command does it: imports, building the scenario and its plant (numba loads the cached
   kernels), the simulation, the data files, the figures (drawn here one after the other, and
   by forked workers as the command draws them) and the replay page; wall and CPU seconds, with
   the load average (the machine is shared).

Not a test: run ``python bench/bench_startup.py [RUNS]``.
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

RUNS = 9
COMMANDS = (["--help"], ["list"], ["validate", "brahmi2013"])
HEAVY = ("pinocchio", "matplotlib", "scipy", "tqdm")


def console_script() -> list[str]:
    """The installed ``comanip`` script, or ``python -m comanip``."""
    script = Path(sys.executable).parent / "comanip"
    return [str(script)] if script.exists() else [sys.executable, "-m", "comanip"]


ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def wall(argv: list[str]) -> float:
    """Wall time of one run of ``argv`` (its output discarded), s."""
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, env=ENV)
    return time.perf_counter() - t0


def heavy_imports(args: list[str]) -> list[str]:
    """Heavy top-level packages imported by the command (``python -X importtime``)."""
    code = f"import sys; from comanip.cli import main; sys.exit(main({args!r}))"
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", code],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        check=True,
        env=ENV,
    )
    names = {line.split("|")[-1].strip() for line in proc.stderr.splitlines() if "|" in line}
    return [h for h in HEAVY if h in names]


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else RUNS
    script = console_script()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs, "
        f"load average {load:.2f}; {runs} runs each after a warm-up"
    )
    print(f"{'command':<28} {'min [s]':>8} {'median [s]':>11}  heavy modules loaded")
    for args in COMMANDS:
        argv = [*script, *args]
        wall(argv)  # warm-up
        times = [wall(argv) for _ in range(runs)]
        heavy = ", ".join(heavy_imports(args)) or "none"
        label = "comanip " + " ".join(args)
        print(f"{label:<28} {min(times):>8.3f} {statistics.median(times):>11.3f}  {heavy}")


_SPLIT = r"""
import io, json, os, sys, tempfile, time
marks = [("start", time.perf_counter(), time.process_time())]
def mark(name):
    marks.append((name, time.perf_counter(), time.process_time()))
import comanip.cli
from comanip.scenario import build, load_scenario
from comanip.scenario.run import run_scenario
from comanip.results import save_result
mark("imports")
built = build(load_scenario("brahmi2013"))
_ = built.initial_state
mark("scenario and plant")
result = run_scenario(built, progress=False)
mark("simulation (12 s)")
out = tempfile.mkdtemp(prefix="bench-run-")
save_result(result, os.path.join(out, "r"))
mark("data files")
import matplotlib.figure
from comanip.plots import plot_result
mark("matplotlib import")
plot_result(result, os.path.join(out, "r"), jobs=1)
mark("figures, serial")
plot_result(result, os.path.join(out, "r"), jobs=os.cpu_count() or 1)
mark("figures, forked")
from comanip.replay import write_replay
write_replay(os.path.join(out, "r"))
mark("replay page (here)")
print(json.dumps([(n, w - marks[i][1], c - marks[i][2]) for i, (n, w, c) in enumerate(marks[1:])]))
"""


def run_split() -> None:
    """Print the split of ``make run`` (module docstring, 2.)."""
    proc = subprocess.run(
        [sys.executable, "-c", _SPLIT], capture_output=True, text=True, check=True, env=ENV
    )
    import json

    rows = json.loads(proc.stdout.strip().splitlines()[-1])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nmake run, stage by stage (one process; load average {load:.2f}):")
    print(f"{'stage':<22} {'wall [s]':>9} {'cpu [s]':>8}")
    for name, w, c in rows:
        print(f"{name:<22} {w:>9.3f} {c:>8.3f}")
    print("(cpu of the forked figures counts this process only; their workers draw in parallel)")


if __name__ == "__main__":
    main()
    run_split()
