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
