"""SIGINT and SIGTERM during `comanip run`: the loop stops, the data so far are saved, the exit
code is 128 + the signal, no traceback. (How fast: bench/bench_interrupt.py; tests assert no
wall times.)"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from comanip.results import load_result

_INTERRUPTED = re.compile(r"interrupted by (SIG\w+) at t = ([0-9.e+-]+) s \(step (\d+)\)")


def _run_and_signal(out: Path, signum: int, after: float) -> subprocess.CompletedProcess[str]:
    # The Pinocchio backend's Python loop: a run long enough (about a minute) that the signal
    # lands in it; the compiled one's fused loop finishes the 12 s in about a second (its
    # stop handling is tested in tests/test_fused_loop.py).
    cmd = [sys.executable, "-m", "comanip", "run", "brahmi2013", "--backend", "pinocchio"]
    cmd += ["--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(after)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_run_saves_the_data_and_exits_128_plus_signal(
    tmp_path: Path, signum: int, code: int
) -> None:
    name = signal.Signals(signum).name
    after = 3.0
    for _attempt in range(4):
        out = tmp_path / f"run{_attempt}"
        p = _run_and_signal(out, signum, after)
        if p.returncode == -signum and not p.stderr:
            # Killed before the interpreter installed its handlers (a start under heavy load):
            # nothing was printed or written; try again later into the run.
            assert not out.exists()
            after *= 2.0
            continue
        assert p.returncode == code, (p.returncode, p.stderr)
        assert "Traceback" not in p.stderr and "internal error" not in p.stderr, p.stderr
        m = _INTERRUPTED.search(p.stderr)
        if m is not None and float(m.group(2)) > 0.0:
            break
        if m is not None:
            # Stopped at its very first step (start-up took the whole wait on a loaded
            # machine): a clean stop, but not one mid-run; try again later into the run.
            assert (out / "result.npz").exists(), p.stderr
            after *= 2.0
            continue
        # The signal came before the loop started (a slow start-up on a loaded machine): that
        # too must end cleanly, with nothing half-written; try again later into the run.
        assert f"interrupted by {name}" in p.stderr, p.stderr
        assert not (out / "result.npz").exists()
        after *= 2.0
    else:
        pytest.fail("the run never got past start-up before the signal")
    assert m.group(1) == name
    t_stop, step = float(m.group(2)), int(m.group(3))
    r = load_result(out)
    assert not r.success and r.meta["outcome"]["status"] == "interrupted"
    assert r.meta["outcome"]["signal"] == name
    # The last sample is the interruption time; its state was recorded, its command not made.
    assert r.t[-1] == pytest.approx(t_stop, abs=1e-6) and r.n_samples == step + 1
    assert np.all(np.isfinite(r.X_o[-1])) and np.all(np.isnan(r.tau[0][-1]))
    assert 0.0 < r.t[-1] < 12.0
    # The figures were skipped, and the message says how to draw them.
    assert not (out / "figures").exists()
    assert f"comanip plot {out}" in p.stderr
