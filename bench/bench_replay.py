"""Size and opening time of ``replay.html`` for the 12 s reference run (issue 15, acceptance 4).

Targets: under 20 MB, and open in under 3 s in headless Chromium on this machine. The run is
brahmi2013 as it ships (12 s), saved without figures, unless a result directory is given.
"Open" is measured two ways, each the median of a few fresh browsers:

* in the page: ``comanipReplay.readyMs``, ``performance.now()`` once the first full-size frame
  is finished -- from the start of the navigation, through parsing the inlined viewer and data
  and building the scene, to the first WebGL frame drawn (the page reads a pixel back, which
  waits for SwiftShader to finish it);
* from outside: wall time from the navigation command until the driver sees the page ready (adds
  the DevTools round trips of polling).

Chromium runs as in the tests (:class:`comanip.viz.chromium.Chromium`: headless, network off,
SwiftShader WebGL). The machine is shared: the load average is printed with the numbers.

Run: ``.venv/bin/python bench/bench_replay.py [RESULT_DIR]``
"""

from __future__ import annotations

import io
import os
import statistics
import sys
import tempfile
from pathlib import Path

from comanip.cli import main
from comanip.replay import write_replay
from comanip.viz.chromium import Chromium

REPEATS = 5
SIZE_LIMIT_MB = 20.0
OPEN_LIMIT_S = 3.0


def _result(argv: list[str], scratch: Path) -> Path:
    if argv:
        return Path(argv[0])
    out = scratch / "brahmi2013"
    print("running brahmi2013 (12 s simulated; about 1x real time here) ...", flush=True)
    code = main(["run", "brahmi2013", "--no-plots", "--quiet", "--out", str(out)], io.StringIO())
    if code != 0:
        raise SystemExit(f"the run failed with exit code {code}")
    return out


def main_bench(argv: list[str]) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        result = _result(argv, Path(tmp))
        page = write_replay(result, Path(tmp) / "replay.html")
        size_mb = page.stat().st_size / 1e6
        in_page, outside = [], []
        for _ in range(REPEATS):
            with Chromium(1280, 800) as browser:
                wall = browser.open(
                    page.resolve().as_uri(), "window.comanipReplay && window.comanipReplay.ready"
                )
                in_page.append(float(browser.evaluate("comanipReplay.readyMs")) / 1000.0)
                outside.append(wall)
                frames = int(browser.evaluate("comanipReplay.times.length"))
                errors = list(browser.console_errors)
        load = os.getloadavg()
    print(f"replay.html of {result}: {size_mb:.2f} MB ({frames} frames; limit {SIZE_LIMIT_MB} MB)")
    median_in_page = statistics.median(in_page)
    print(
        f"open, in the page (navigation start -> first frame): median {median_in_page:.2f} s, "
        f"min {min(in_page):.2f} s, max {max(in_page):.2f} s over {REPEATS} browsers"
    )
    print(
        f"open, seen by the driver: median {statistics.median(outside):.2f} s, "
        f"min {min(outside):.2f} s, max {max(outside):.2f} s (limit {OPEN_LIMIT_S} s)"
    )
    print(
        f"console errors: {errors or 'none'}; load average {load[0]:.1f} on {os.cpu_count()} cores"
    )
    ok = size_mb < SIZE_LIMIT_MB and median_in_page < OPEN_LIMIT_S
    # A benchmark reports; it does not fail a shared, loaded machine's bench run.
    print("within targets" if ok else "OUTSIDE the targets")
    return 0


if __name__ == "__main__":
    sys.exit(main_bench(sys.argv[1:]))
