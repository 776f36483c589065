"""Fast start: ``--help``, ``list`` and ``validate`` load neither Pinocchio nor matplotlib (nor
tqdm or scipy), ``import comanip`` loads nothing heavy, the plant of a built scenario is made
on first use, and a Ctrl-C during start-up exits 130 without a traceback. (How fast, is measured
by ``bench/bench_startup.py``.)"""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import comanip.cli
from comanip.cli import EXIT_INTERRUPTED, main

DATA = Path(__file__).parent / "data"
HEAVY = ("pinocchio", "matplotlib", "tqdm", "scipy", "comanip.plant", "comanip.sim")


def _modules_after(code: str) -> dict[str, object]:
    script = (
        "import io, json, sys\n"
        f"{code}\n"
        f"print(json.dumps({{'loaded': sorted(m for m in {HEAVY!r} if m in sys.modules), "
        "'numpy': 'numpy' in sys.modules, 'rc': rc}))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    result: dict[str, object] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["list"],
        ["validate", "brahmi2013"],
        ["validate", str(DATA / "good_minimal.toml")],
    ],
    ids=lambda a: " ".join(a)[:30],
)
def test_light_commands_load_no_heavy_module(argv: list[str]) -> None:
    got = _modules_after(
        "from comanip.cli import main\n"
        f"rc = main({argv!r}, stdout=io.StringIO(), stderr=io.StringIO())"
    )
    assert got["rc"] == 0
    assert got["loaded"] == []


def test_help_and_the_package_do_not_even_load_numpy() -> None:
    got = _modules_after(
        "import comanip\nfrom comanip.cli import main\n"
        "rc = main(['--help'], stdout=io.StringIO(), stderr=io.StringIO())"
    )
    assert got == {"loaded": [], "numpy": False, "rc": 0}


def test_validate_still_checks_the_start_pose_and_the_controller() -> None:
    out, err = io.StringIO(), io.StringIO()
    code = main(["validate", str(DATA / "bad_unreachable_start.toml")], stdout=out, stderr=err)
    assert code == 2 and "unreachable start" in err.getvalue()
    code = main(["validate", str(DATA / "bad_gamma_shape.toml")], stdout=out, stderr=err)
    assert code == 2 and "controller.Gamma" in err.getvalue()


def test_the_plant_is_built_on_first_use() -> None:
    # brahmi2013 runs on the compiled backend: its kernels (and numba) load with the plant
    got = _modules_after(
        "from comanip.scenario import build, load_scenario\n"
        "built = build(load_scenario('brahmi2013'))\n"
        "before = 'comanip.compiled._kernels' in sys.modules\n"
        "plant = built.plant\n"
        "state = built.initial_state\n"
        "assert built.plant is plant and built.initial_state is state\n"
        "assert state.attached == (True, True) and plant.n_robots == 2\n"
        "rc = 0 if (not before and 'comanip.compiled._kernels' in sys.modules) else 1"
    )
    assert got["rc"] == 0


def test_a_ctrl_c_while_parsing_or_importing_exits_130_without_a_traceback(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    for target, name in ((comanip.cli, "_parser"), (comanip.cli, "_formats")):
        with monkeypatch.context() as m:
            m.setattr(target, name, interrupted)
            out, err = io.StringIO(), io.StringIO()
            code = main(["run", "brahmi2013", "--no-plots"], stdout=out, stderr=err)
            assert code == EXIT_INTERRUPTED
            assert err.getvalue() == "comanip: interrupted by SIGINT\n"
    # An import inside a command (here the scenario loader's module).
    monkeypatch.setattr("builtins.__import__", _interrupting_import(__import__))
    out, err = io.StringIO(), io.StringIO()
    code = main(["validate", "brahmi2013"], stdout=out, stderr=err)
    assert code == EXIT_INTERRUPTED and err.getvalue() == "comanip: interrupted by SIGINT\n"


def _interrupting_import(real: object) -> object:
    def fake(name: str, *args: object, **kwargs: object) -> object:
        if name == "comanip.scenario":
            raise KeyboardInterrupt
        return real(name, *args, **kwargs)  # type: ignore[operator]

    return fake


def test_a_real_sigint_during_start_up_prints_no_traceback() -> None:
    # The child says "ready" (and waits) when main() starts importing the scenario modules, so
    # the signal lands inside main()'s start-up, not before it.
    script = (
        "import signal, sys, time\n"
        # As in a terminal (a background job inherits SIGINT ignored, and Python keeps that).
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "class Hook:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'comanip.scenario':\n"
        "            print('ready', flush=True)\n"
        "            time.sleep(2.0)\n"
        "        return None\n"
        "sys.meta_path.insert(0, Hook())\n"
        "from comanip.cli import main\n"
        "sys.exit(main(['validate', 'brahmi2013']))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_INTERRUPTED, err
    assert err == "comanip: interrupted by SIGINT\n" and out == ""
