"""Memory of a run: what a long scenario costs before its first step, and per recorded sample.

Each figure comes from a fresh subprocess (peak resident set size, ``ru_maxrss``), so the runs do
not share allocations. "Before the first step": the run is asked to stop at once (a
:class:`comanip.sim.StopRequest` already set), so everything is built and allocated, the initial
sample is recorded, and no plant step is taken. Then the memory held per recorded sample of the
reference scenario, from the result arrays of a short run.

Run: ``.venv/bin/python bench/bench_memory.py``
"""

from __future__ import annotations

import subprocess
import sys

_BEFORE_FIRST_STEP = r"""
import resource, signal, sys
from comanip.scenario import build, load_scenario
from comanip.scenario.run import run_scenario
from comanip.sim import StopRequest
duration = sys.argv[1]
built = build(load_scenario("brahmi2013", [f"scenario.duration={duration}"]))
stop = StopRequest()
stop.request(signal.SIGINT)
r = run_scenario(built, stop=stop, progress=False)
assert r.n_samples == 1 and r.meta["outcome"]["status"] == "interrupted", r.message
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
"""

_PER_SAMPLE = r"""
import numpy as np
from comanip.scenario import build, load_scenario
from comanip.scenario.run import run_scenario
r = run_scenario(build(load_scenario("brahmi2013", ["scenario.duration=0.2"])), progress=False)
arrays = [r.t, r.X_d, r.V_d, r.X_o, r.V_o, r.error, *r.q, *r.zeta, *r.tau, r.grasp_wrenches,
          r.internal_wrenches, r.grasp_residual, r.theta_hat_object, *r.theta_hat_bodies,
          *[v for v in r.extras.values() if v.shape[:1] == r.t.shape]]
print(sum(a.nbytes for a in arrays) / r.n_samples)
"""


def _run(code: str, *args: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    print("peak RSS before the first step (brahmi2013, 1 ms control period, record every step):")
    base = None
    for duration in ("1.0", "600.0", "3600.0"):
        mb = _run(_BEFORE_FIRST_STEP, duration)
        base = mb if base is None else base
        print(f"  duration {float(duration):7.0f} s: {mb:7.1f} MB  (+{mb - base:5.1f} MB vs 1 s)")
    per = _run(_PER_SAMPLE)
    print(f"recorded series: {per / 1024:.2f} KB per recorded sample (grows with the run)")
    print(
        f"  a 3600 s run recording every step: {per * 3.6e6 / 2**30:.2f} GiB; "
        f"with scenario.record_every = 100: {per * 3.6e4 / 2**20:.0f} MiB"
    )


if __name__ == "__main__":
    main()
