"""Short runs shared by the replay and animation tests, made once per test session.

Closed-loop runs cost about 1 s of wall time per 0.1 s simulated here, so the tests use runs of a
few tenths of a second: brahmi2013 with its trajectory squeezed into 0.4 s (the object travels
0.5 m, so the robots visibly move) and three_robots_one_fails with its release moved from 5 s to
0.15 s. Each is made on first use and kept in one temporary directory until the session ends
(the cache is module-level so that both test modules share it).
"""

from __future__ import annotations

import atexit
import io
import shutil
import tempfile
from pathlib import Path

from comanip.cli import main

RUNS: dict[str, list[str]] = {
    "brahmi2013": [
        "brahmi2013",
        "--set",
        "scenario.duration=0.4",
        "--set",
        "trajectory.duration=0.4",
        "--set",
        "trajectory.end=[1.0, 1.6, 1.1, 0.0]",
    ],
    "three_robots_one_fails": [
        "three_robots_one_fails",
        "--set",
        "scenario.duration=0.3",
        "--set",
        "events[0].time=0.15",
    ],
    # The scenario as shipped, cut short after its release at 5 s (a slow run: about a minute).
    "three_robots_one_fails_5s": [
        "three_robots_one_fails",
        "--set",
        "scenario.duration=5.3",
    ],
}
RELEASE_TIME = 0.15
RELEASED_ROBOT = 1

_root: Path | None = None
_done: dict[str, Path] = {}


def result_dir(name: str) -> Path:
    """The saved result of run ``name`` (made on first call)."""
    global _root
    if name in _done:
        return _done[name]
    if _root is None:
        _root = Path(tempfile.mkdtemp(prefix="comanip-viz-tests-"))
        atexit.register(shutil.rmtree, _root, True)
    out = _root / name
    err = io.StringIO()
    code = main(
        ["run", *RUNS[name], "--no-plots", "--quiet", "--out", str(out)],
        stdout=io.StringIO(),
        stderr=err,
    )
    assert code == 0, f"run {name} failed ({code}): {err.getvalue()}"
    _done[name] = out
    return out
