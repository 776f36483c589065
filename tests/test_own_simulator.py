"""docs/own_simulator.md's script runs as printed, with Pinocchio made unimportable (issue 14,
acceptance items 3 and 5): a controller is built and stepped from the descriptions alone."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

DOC = Path(__file__).resolve().parents[1] / "docs" / "own_simulator.md"


def script() -> str:
    text = DOC.read_text(encoding="utf-8")
    match = re.search(r"^## The script\n.*?^```python\n(.*?)^```", text, re.S | re.M)
    assert match is not None, "docs/own_simulator.md has no python block under '## The script'"
    return match.group(1)


def test_script_is_about_40_lines():
    assert 30 <= len(script().splitlines()) <= 50


def test_script_runs_without_pinocchio(tmp_path):
    path = tmp_path / "own_simulator.py"
    path.write_text(script(), encoding="utf-8")
    # None in sys.modules makes `import pinocchio` raise ImportError, as if it were not installed.
    runner = f"import sys; sys.modules['pinocchio'] = None; exec(open({str(path)!r}).read())"
    done = subprocess.run(
        [sys.executable, "-c", runner], capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr
    assert "largest |X_d - X_o| over 0.25 s" in done.stdout
    assert "pinocchio" not in done.stderr.lower()


SCENARIO_WITHOUT_PINOCCHIO = """
import sys
sys.modules["pinocchio"] = None  # `import pinocchio` now raises ImportError
import numpy as np
from comanip.scenario import build, load_scenario
from comanip.signals import Measurement

built = build(load_scenario("brahmi2013"))
controller = built.make_controller()
X0 = np.array(built.scenario.payload.initial_pose)
q = built.start_configurations
m = Measurement(0.0, q, tuple(np.zeros(len(qi) - 1) for qi in q), X0, np.zeros(4))
controller.reset(m)
tau = controller.step(0.0, m).tau
assert all(np.all(np.isfinite(t)) for t in tau) and any(np.any(t != 0) for t in tau)
from comanip.scenario.run import run_scenario
mj = build(load_scenario("brahmi2013", ['plant.engine="mujoco"', "scenario.duration=0.02"]))
result = run_scenario(mj, progress=False)
assert result.success and result.meta["plant"] == "mujoco", result.message
assert sys.modules["pinocchio"] is None
print("ok", type(controller).__name__, result.n_samples)
"""


def test_controller_from_a_scenario_file_without_pinocchio():
    """``comanip.control`` builds and steps a controller from a scenario (issue 14, acceptance
    item 3), and a scenario with ``plant.engine = "mujoco"`` runs, with Pinocchio unimportable."""
    done = subprocess.run(
        [sys.executable, "-c", SCENARIO_WITHOUT_PINOCCHIO],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("ok PaperVDC 21")
