"""The command line, in-process (main(argv) with captured streams) and once as a module."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from comanip.cli import main
from comanip.plots import FIGURES
from comanip.results import FILES, load_result

DATA = Path(__file__).parent / "data"
GOOD = DATA / "good_minimal.toml"


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def test_list_shows_scenarios_and_controllers() -> None:
    code, out, err = _run("list")
    assert code == 0 and err == ""
    # Names are padded to the longest built-in name (the reconfiguration scenarios are longer).
    assert re.search(r"^  brahmi2013 +Brahmi et al\. 2013", out, re.MULTILINE)
    for name in ("three_robots_one_fails", "payload_triples", "join_midway", "six_robots"):
        assert re.search(rf"^  {name} +\S", out, re.MULTILINE), name
    for name in ("paper", "zhu", "fixed", "oracle", "pd"):
        assert re.search(rf"^  {name} +\S", out, re.MULTILINE), name


def test_validate_accepts_the_builtin_scenario() -> None:
    code, out, err = _run("validate", "brahmi2013")
    assert code == 0 and err == ""
    assert out.startswith("brahmi2013: ok (scenario 'brahmi2013': 2 robots, controller 'paper'")


def test_run_refuses_a_malformed_file_and_debug_shows_the_traceback(tmp_path: Path) -> None:
    bad = str(DATA / "bad_negative_mass.toml")
    code, _, err = _run("run", bad, "--out", str(tmp_path / "x"))
    assert code == 2 and err.count("\n") == 1 and "payload.mass" in err
    assert not (tmp_path / "x").exists()
    code, _, err = _run("--debug", "run", bad, "--out", str(tmp_path / "x"))
    assert code == 2 and "Traceback (most recent call last)" in err
    assert err.splitlines()[-1].startswith("comanip: error:")


@pytest.mark.parametrize(
    "argv",
    [[], ["frobnicate"], ["run"], ["run", "brahmi2013", "--bogus"], ["compare"]],
)
def test_usage_errors_exit_2_in_one_line(argv: list[str]) -> None:
    code, out, err = _run(*argv)
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("comanip: error: "), err


def test_help_exits_0() -> None:
    code, out, _ = _run("--help")
    assert code == 0 and "compare" in out


def test_run_writes_every_file_and_prints_the_table(tmp_path: Path) -> None:
    out_dir = tmp_path / "run"
    code, out, err = _run(
        "run",
        str(GOOD),
        "--out",
        str(out_dir),
        "--set",
        "scenario.duration=0.03",
        "--quiet",
        "--formats",
        "png",
    )
    assert code == 0, err
    assert err == ""  # --quiet: no progress bar, no notes
    for name in FILES:
        assert (out_dir / name).is_file(), name
    figures = sorted(p.name for p in (out_dir / "figures").iterdir())
    assert len(figures) == 8 and "fig3_path.png" in figures and "fig5_errors.png" in figures
    lines = out.splitlines()
    assert lines[0].split()[:2] == ["controller", "rms"]
    assert lines[2].startswith("paper") and lines[2].rstrip().endswith("ok")
    assert lines[3].startswith(f"wrote {out_dir}")
    result = load_result(out_dir)
    assert result.success and result.t[-1] == pytest.approx(0.03)
    meta = json.loads((out_dir / "meta.json").read_text())
    assert meta["command"][:2] == ["comanip", "run"] and meta["scenario"]["scenario"]["duration"]
    metrics = json.loads((out_dir / "metrics.json").read_text())
    assert metrics["success"] is True


def test_run_rerun_from_meta_json_gives_the_same_arrays(tmp_path: Path) -> None:
    first, second = tmp_path / "a", tmp_path / "b"
    args = ["--set", "scenario.duration=0.02", "--no-plots", "--quiet"]
    assert _run("run", str(GOOD), "--out", str(first), *args)[0] == 0
    assert _run("run", str(first / "meta.json"), "--out", str(second), *args)[0] == 0
    a, b = load_result(first), load_result(second)
    assert a.scenario == b.scenario
    assert np.array_equal(a.X_o, b.X_o) and np.array_equal(a.tau[1], b.tau[1])


@pytest.mark.parametrize(
    "overrides",
    [
        # far beyond what a 1 ms zero-order hold can take
        ("controller.Gamma=1e5",),
        # the paper's printed eq. 23, - Γ s: the grasp guard trips after about 0.7 s
        ("controller.feedback_sign=-1", "scenario.duration=2.0"),
    ],
)
def test_diverging_run_exits_3_and_leaves_a_loadable_partial_result(
    tmp_path: Path, overrides: tuple[str, ...]
) -> None:
    out_dir = tmp_path / "div"
    sets = [arg for o in overrides for arg in ("--set", o)]
    code, out, err = _run("run", str(GOOD), "--out", str(out_dir), *sets, "--no-plots", "--quiet")
    assert code == 3
    assert "FAILED" in out
    line = err.strip().splitlines()[-1]
    assert line.startswith("comanip: diverged: diverged at t = ")
    assert line.endswith(f"data saved in {out_dir}")
    result = load_result(out_dir)
    failure = result.meta["failure"]
    assert not result.success and failure["kind"] == "diverged"
    assert result.t[-1] == failure["time"] > 0.0
    metrics = json.loads((out_dir / "metrics.json").read_text())
    assert metrics["success"] is False and metrics["final_time"] == failure["time"]


def test_run_with_another_controller_notes_dropped_options(tmp_path: Path) -> None:
    code, out, err = _run(
        "run",
        str(GOOD),
        "--controller",
        "zhu",
        "--set",
        "controller.Gamma=300",
        "--set",
        "scenario.duration=0.01",
        "--out",
        str(tmp_path / "zhu"),
        "--no-plots",
    )
    assert code == 0, err
    assert "controller 'zhu' does not take Gamma" in err
    assert out.splitlines()[2].startswith("zhu")
    assert load_result(tmp_path / "zhu").controller == "zhu"


def test_plot_redraws_the_figures_of_a_result(tmp_path: Path) -> None:
    out_dir = tmp_path / "p"
    args = ["--set", "scenario.duration=0.01", "--no-plots", "--quiet"]
    assert _run("run", str(GOOD), "--out", str(out_dir), *args)[0] == 0
    assert not (out_dir / "figures").exists()
    code, out, _ = _run("plot", str(out_dir), "--formats", "pdf")
    assert code == 0 and out.startswith("wrote 8 figure files")
    # every figure, as PDF only (tests/test_fast_run.py checks that the default is PNG only)
    names = sorted(p.name for p in (out_dir / "figures").iterdir())
    assert names == sorted(f"{n}.pdf" for n in FIGURES)
    code, _, err = _run("plot", str(tmp_path / "nothing"))
    assert code == 2 and "not a comanip result directory" in err
    code, _, err = _run("plot", str(out_dir), "--formats", "gif")
    assert code == 2 and "--formats: unknown format 'gif'" in err


def test_compare_prints_one_table_and_writes_each_result(tmp_path: Path) -> None:
    out_dir = tmp_path / "cmp"
    code, out, err = _run(
        "compare",
        str(GOOD),
        "--controllers",
        "paper,oracle",
        "--set",
        "scenario.duration=0.02",
        "--out",
        str(out_dir),
        "--quiet",
    )
    assert code == 0, err
    rows = [ln.split()[0] for ln in out.splitlines()[2:4]]
    assert rows == ["paper", "oracle"]
    for name in ("paper", "oracle"):
        assert (out_dir / name / "metrics.json").is_file()
        assert load_result(out_dir / name).controller == name
    assert (out_dir / "compare_errors.png").is_file()
    assert not (out_dir / "compare_errors.pdf").exists()  # PDF only on request (--formats)
    both = json.loads((out_dir / "compare.json").read_text())
    assert set(both) == {"paper", "oracle"}
    code, _, err = _run("compare", str(GOOD), "--controllers", "paper,lqr")
    assert code == 2 and "--controllers: unknown controller 'lqr'" in err


def test_python_dash_m_comanip() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "comanip", "validate", str(DATA / "bad_zero_period.toml")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("comanip: error: ") and "scenario.control_period" in proc.stderr
