"""A fast ``make run`` (issue 12, acceptance 4): PNG figures by default and PDF on request, the
figures' layout solved once, drawn by forked workers; the CSV writer; the replay without
scipy; no matplotlib for a command that draws nothing; ``comanip warmup`` filling numba's cache.
(How fast, is measured by ``bench/bench_startup.py``.)"""

from __future__ import annotations

import csv
import dataclasses
import importlib.metadata
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import comanip
from comanip.cli import main
from comanip.plots import FIGURES, _figure_bytes, plot_result
from comanip.results import _csv_text, load_result

DATA = Path(__file__).parent / "data"
GOOD = DATA / "good_minimal.toml"
SHORT = ("--set", "scenario.duration=0.01", "--quiet")


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def short_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 10 ms run of the minimal scenario, saved without figures."""
    out = tmp_path_factory.mktemp("fast") / "run"
    code, _, err = _run("run", str(GOOD), "--out", str(out), "--no-plots", *SHORT)
    assert code == 0, err
    return out


# --------------------------------------------------------------------------- figures
def test_run_writes_png_figures_by_default_and_pdf_on_request(tmp_path: Path) -> None:
    png_only = tmp_path / "png"
    code, out, err = _run("run", str(GOOD), "--out", str(png_only), *SHORT)
    assert code == 0, err
    names = sorted(p.name for p in (png_only / "figures").iterdir())
    assert names == sorted(f"{n}.png" for n in FIGURES)
    assert f"{len(FIGURES)} figure files" in out
    both = tmp_path / "both"
    code, out, err = _run("run", str(GOOD), "--out", str(both), "--formats", "png,pdf", *SHORT)
    assert code == 0, err
    files = {p.name: p.read_bytes() for p in (both / "figures").iterdir()}
    assert sorted(files) == sorted(f"{n}.{f}" for n in FIGURES for f in ("png", "pdf"))
    for name, data in files.items():
        assert data.startswith(b"%PDF" if name.endswith(".pdf") else b"\x89PNG"), name
    assert f"{2 * len(FIGURES)} figure files" in out


def test_plot_pdf_only_on_request(short_run: Path) -> None:
    """``comanip plot`` draws PNG only by default; ``--formats pdf`` draws every figure as PDF
    only: tests/test_cli.py::test_plot_redraws_the_figures_of_a_result (drawing the same 8 PDFs
    of a 10 ms run here again would only repeat it)."""
    code, _, err = _run("plot", str(short_run), "--jobs", "1")
    assert code == 0, err
    assert {p.suffix for p in (short_run / "figures").iterdir()} == {".png"}
    assert sorted(p.stem for p in (short_run / "figures").iterdir()) == sorted(FIGURES)


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA"))


@pytest.mark.parametrize("name", ["fig3_path", "fig4_tracking", "theta_hat", "torques"])
def test_the_layout_solved_once_gives_matplotlibs_own_picture(short_run: Path, name: str) -> None:
    """The constrained layout solved directly (no disabled pre-draw) places everything where
    ``savefig``'s own layout pass does: the PNG is the same pixel for pixel."""
    result = load_result(short_run)
    reference = io.BytesIO()
    FIGURES[name](result).savefig(reference, format="png", dpi=120)  # matplotlib's own path
    ((fmt, ours),) = _figure_bytes(FIGURES[name](result), ("png",))
    assert fmt == "png"
    a, b = _pixels(reference.getvalue()), _pixels(ours)
    assert a.shape == b.shape
    assert np.array_equal(a, b)


def test_forked_workers_write_the_files_drawn_here(short_run: Path, tmp_path: Path) -> None:
    """Figures drawn by forked workers (no saved result needed) are byte for byte the ones
    drawn in this process, in figure order."""
    result = load_result(short_run)
    here = plot_result(result, tmp_path / "here", jobs=1)
    there = plot_result(result, tmp_path / "there", jobs=2)
    assert [p.name for p in here] == [f"{n}.png" for n in FIGURES]
    assert [p.name for p in there] == [p.name for p in here]
    for a, b in zip(here, there, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_a_figure_that_fails_in_a_worker_raises_here(
    short_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def boom(result: object) -> None:
        raise RuntimeError("boom in the worker")

    monkeypatch.setitem(FIGURES, "errors_log", boom)  # inherited by the forked workers
    result = load_result(short_run)
    with pytest.raises(RuntimeError, match="boom in the worker"):
        plot_result(result, tmp_path / "broken", names=["fig4_tracking", "errors_log"], jobs=2)


# --------------------------------------------------------------------------- data files
def _reference_csv(result: object) -> str:
    """The CSV as csv.writer writes it, one repr(float) per value (the former writer)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    header = _csv_text(result).splitlines()[0]  # type: ignore[arg-type]
    writer.writerow(next(csv.reader([header])))
    r = result
    cols = [r.t[:, None], r.X_d, r.X_o, r.error, *r.tau]  # type: ignore[attr-defined]
    for row in np.concatenate(cols, axis=1):
        writer.writerow([repr(float(v)) for v in row])
    return buf.getvalue()


def test_csv_writer_writes_what_csv_writer_writes(short_run: Path) -> None:
    """Special values (NaN, ±inf, -0.0, tiny and huge numbers) and a robot name that needs
    quoting come out as csv.writer with repr(float) writes them, and read back exactly."""
    result = load_result(short_run)
    X_o = result.X_o.copy()
    X_o[1, 0], X_o[2, 1], X_o[3, 2], X_o[4, 3] = np.nan, np.inf, -np.inf, -0.0
    X_o[5, 0], X_o[6, 1] = 5e-324, 1.7976931348623157e308
    odd = dataclasses.replace(result, X_o=X_o, robot_names=('a,"b"', "c"))
    text = _csv_text(odd)
    assert text == _reference_csv(odd)
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0][-1].startswith("c.tau_") and any(h.startswith('a,"b".') for h in rows[0])
    table = np.array(rows[1:], dtype=float)
    np.testing.assert_array_equal(table[:, 5:9], X_o)  # NaN in the same places


# --------------------------------------------------------------------------- replay
def test_replay_quaternions_are_scipys() -> None:
    """The replay's own matrix-to-quaternion conversion gives scipy's numbers (same sign
    choice) to the last bit, on random rotations and on the branch edges (identity, half
    turns about each axis, turns about z through ±π)."""
    from scipy.spatial.transform import Rotation

    from comanip.replay import _quat

    R = Rotation.random(5000, random_state=3).as_matrix()
    edges = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])]
    edges.append(np.diag([-1.0, -1.0, 1.0]))
    turns = Rotation.from_euler("z", np.linspace(-np.pi, np.pi, 41)[:, None]).as_matrix()
    R = np.concatenate([R, np.array(edges), turns])
    np.testing.assert_array_equal(_quat(R), Rotation.from_matrix(R).as_quat())


# --------------------------------------------------------------------------- imports
def _modules_after(argv: list[str], heavy: tuple[str, ...]) -> list[str]:
    script = (
        "import io, json, sys\n"
        "from comanip.cli import main\n"
        f"rc = main({argv!r}, stdout=io.StringIO(), stderr=io.StringIO())\n"
        f"print(json.dumps([rc, sorted(m for m in {heavy!r} if m in sys.modules)]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rc, loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rc == 0
    return list(loaded)


def test_run_without_figures_does_not_import_matplotlib(tmp_path: Path) -> None:
    argv = ["run", str(GOOD), "--out", str(tmp_path / "r"), "--no-plots", *SHORT]
    assert _modules_after(argv, ("matplotlib", "mujoco", "dask", "distributed")) == []


def test_run_on_the_compiled_backend_does_not_import_pinocchio(tmp_path: Path) -> None:
    # the plant's data types live in comanip.plant_types, meta.json reads pin's version from
    # its distribution: only the Pinocchio backend (and URDF robots) load Pinocchio
    argv = ["run", str(GOOD), "--out", str(tmp_path / "r"), "--no-plots", "--backend", "compiled"]
    assert _modules_after([*argv, *SHORT], ("pinocchio", "comanip.plant")) == []
    meta = json.loads((tmp_path / "r" / "meta.json").read_text())
    assert meta["versions"]["pinocchio"] == importlib.metadata.version("pin")


def test_replay_imports_neither_matplotlib_nor_scipy(short_run: Path, tmp_path: Path) -> None:
    argv = ["replay", str(short_run), "--out", str(tmp_path / "replay.html")]
    assert _modules_after(argv, ("matplotlib", "scipy", "pinocchio", "numba")) == []
    assert (tmp_path / "replay.html").stat().st_size > 100_000


# --------------------------------------------------------------------------- warm-up
def test_warmup_refuses_bad_arguments() -> None:
    from comanip.warmup import warm_up

    with pytest.raises(ValueError, match="jobs"):
        warm_up(jobs=0)
    with pytest.raises(ValueError, match="unknown group 'gpu'"):
        warm_up(groups=["gpu"])
    code, _, err = _run("warmup", "--jobs", "0")
    assert code == 2 and err.startswith("comanip: error: --jobs")


def test_warmup_runs_cover_every_kernel_module() -> None:
    """Every kernel module of the warm-up holds numba functions (a renamed or moved kernel
    module would otherwise be skipped silently)."""
    from comanip.warmup import KERNEL_MODULES, kernel_dispatchers

    found = {name.rsplit(".", 1)[0] for name, _ in kernel_dispatchers()}
    assert found == set(KERNEL_MODULES)


def _numba_cache_files() -> dict[Path, int]:
    """Every numba cache data file of comanip's kernels, with its modification time (ns)."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    where = Path(root) if root else Path(comanip.__file__).parent
    return {p: p.stat().st_mtime_ns for p in where.rglob("*.nbc")}


@pytest.mark.slow
def test_warmup_fills_the_cache_and_a_second_call_compiles_nothing() -> None:
    """``comanip warmup`` leaves a cache file for every kernel signature its runs use: called
    again it loads them all and compiles nothing, and writes no cache file.

    The warm-up from an empty cache is the install step's (the Makefile runs it on the fresh
    clone before the tests, so a failing one fails ``make test``; bench/bench_backend.py times
    a cold compile): here the first call compiles only what is missing from the cache the tests
    run on (nothing after the install step), instead of compiling every kernel a second time
    in a temporary cache (minutes of CPU on both cores, a quarter of the suite)."""
    cmd = [sys.executable, "-m", "comanip", "warmup", "--jobs", "2"]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=3000)
    assert first.returncode == 0, first.stderr
    files = _numba_cache_files()
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=3000)
    assert second.returncode == 0, second.stderr
    assert second.stdout.startswith("warm-up: 0 kernel signatures compiled"), second.stdout
    loaded = int(second.stdout.split("compiled, ")[1].split()[0])
    assert 10 <= loaded <= len(files)  # one data file per signature it loaded
    assert _numba_cache_files() == files  # nothing new written, nothing rewritten
