"""How fast `comanip run brahmi2013` ends after SIGINT / SIGTERM at 3 s into the command.

For each signal, a few runs: the wall time from the signal to the process's exit (the loop
stops at the next control step, result.npz / meta.json / metrics.json / timeseries.csv are
written, the figures skipped), the exit code and the simulated time reached.

Run: ``.venv/bin/python bench/bench_interrupt.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_STOP = re.compile(r"interrupted by (SIG\w+) at t = ([0-9.e+-]+) s")


def once(signum: int, after: float, out: Path) -> tuple[float, int, str]:
    cmd = [sys.executable, "-m", "comanip", "run", "brahmi2013", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(after)
    t0 = time.perf_counter()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    dt = time.perf_counter() - t0
    m = _STOP.search(err)
    return dt, proc.returncode, (m.group(2) + " s") if m else "before the loop"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--after", type=float, default=3.0, help="seconds before the signal")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for signum in (signal.SIGINT, signal.SIGTERM):
            times = []
            after = a.after
            for j in range(a.repeat):
                # On a loaded machine start-up can take longer than `after`; a signal before the
                # loop is reported, then the next try waits longer.
                dt, code, reached = once(signum, after, Path(tmp) / f"{signum}-{j}")
                print(
                    f"{signal.Signals(signum).name} at {after:g} s: exit {code} after "
                    f"{dt * 1e3:6.0f} ms (simulated time reached: {reached})"
                )
                if reached == "before the loop":
                    after += 2.0
                else:
                    times.append(dt)
            if not times:
                print("  no signal reached the loop")
                continue
            print(
                f"  {signal.Signals(signum).name}: signal → exit min {min(times) * 1e3:.0f} ms, "
                f"median {statistics.median(times) * 1e3:.0f} ms, max {max(times) * 1e3:.0f} ms"
            )


if __name__ == "__main__":
    main()
