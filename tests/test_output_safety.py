"""Output safety of ``comanip run``: the output directory is checked before the run (exit 2,
nothing simulated), the scenario name is a safe folder name, a rerun replaces the folder as a
whole, and a save that fails after the run keeps the data in a fallback folder (exit 4).

The tests run as root, where file modes do not stop writes: a read-only directory and a full
disk are made with a tiny tmpfs mounted for the test when the machine allows it (skipped
otherwise), and always also by patching the call that would fail (``os.mkdir`` raising EROFS,
the result writer raising ENOSPC/EDQUOT).
"""

from __future__ import annotations

import errno
import io
import json
import os
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import comanip.cli
import comanip.results
from comanip.cli import EXIT_SAVE_FALLBACK, main
from comanip.errors import ConfigError
from comanip.results import FILES, check_output_dir, load_result, safe_folder_name

DATA = Path(__file__).parent / "data"
GOOD = DATA / "good_minimal.toml"
SHORT = ["--set", "scenario.duration=0.01", "--quiet"]


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    def simulate(*args: object, **kwargs: object) -> None:
        raise AssertionError("the run was simulated")

    monkeypatch.setattr(comanip.cli, "_simulate", simulate)


def _refused(argv: list[str], expected: str) -> str:
    code, out, err = _run("run", str(GOOD), *argv, "--no-plots")
    assert code == 2 and out == "", err
    assert len(err.splitlines()) == 1 and err.startswith("comanip: error: "), err
    assert expected in err, err
    return err


def _tmpfs(path: Path, options: str) -> Iterator[Path]:
    path.mkdir()
    try:
        proc = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
            capture_output=True,
            check=False,
        )
    except OSError:  # pragma: no cover - no mount command
        pytest.skip("cannot mount a tmpfs here")
    if proc.returncode != 0:  # pragma: no cover - not root or no mount namespace
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=False)


@pytest.fixture
def read_only_fs(tmp_path: Path) -> Iterator[Path]:
    yield from _tmpfs(tmp_path / "ro", "ro,size=64k")


@pytest.fixture
def tiny_fs(tmp_path: Path) -> Iterator[Path]:
    """A 16 KiB file system: directories fit, a result (about 40 KB) does not."""
    yield from _tmpfs(tmp_path / "tiny", "size=16k")


# --------------------------------------------------------------------------- before the run
@pytest.mark.usefixtures("no_simulation")
def test_an_existing_file_as_out_is_refused_before_the_run(tmp_path: Path) -> None:
    target = tmp_path / "file"
    target.write_text("keep me")
    _refused(["--out", str(target)], f"--out {target}: exists and is not a directory")
    assert target.read_text() == "keep me"


@pytest.mark.usefixtures("no_simulation")
def test_a_path_under_a_file_is_refused_before_the_run(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    target = tmp_path / "file" / "sub" / "dir"
    _refused(["--out", str(target)], f"{tmp_path / 'file'} is a file, not a directory")


@pytest.mark.usefixtures("no_simulation")
def test_a_too_long_name_is_refused_before_the_run(tmp_path: Path) -> None:
    target = tmp_path / ("x" * 300)
    _refused(["--out", str(target)], "name too long (300 bytes; the file system allows 255)")
    deep = tmp_path.joinpath(*["d" * 200] * 25)  # each name fits, the path does not
    _refused(["--out", str(deep)], "path too long")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.usefixtures("no_simulation")
def test_a_folder_holding_other_files_is_not_replaced(tmp_path: Path) -> None:
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("precious")
    _refused(["--out", str(tmp_path / "mine")], "holds files that are not a comanip result")
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "precious"


@pytest.mark.usefixtures("no_simulation")
def test_a_read_only_directory_is_refused_before_the_run(read_only_fs: Path) -> None:
    _refused(["--out", str(read_only_fs / "run")], "Read-only file system")


@pytest.mark.usefixtures("no_simulation")
@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES, errno.ENOSPC])
def test_an_unwritable_directory_is_refused_before_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: int
) -> None:
    real_mkdir = os.mkdir

    def mkdir(path: Any, mode: int = 0o777, *args: Any, **kwargs: Any) -> None:
        if str(path).startswith(str(tmp_path)):
            raise OSError(code, os.strerror(code), str(path))
        real_mkdir(path, mode, *args, **kwargs)

    monkeypatch.setattr(os, "mkdir", mkdir)
    _refused(["--out", str(tmp_path / "a" / "b")], f"cannot write in {tmp_path}")
    assert list(tmp_path.iterdir()) == []


def test_check_output_dir_accepts_new_empty_and_result_folders(tmp_path: Path) -> None:
    assert check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # nothing is created by the check
    (tmp_path / "empty").mkdir()
    assert check_output_dir(tmp_path / "empty") == tmp_path / "empty"
    with pytest.raises(ConfigError, match=r"^--out "):
        check_output_dir(tmp_path / "new\x00")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x").write_text("")
    assert check_output_dir(tmp_path / "other", replace=False) == tmp_path / "other"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "other"]


# --------------------------------------------------------------------------- the name
@pytest.mark.parametrize(
    ("name", "folder"),
    [
        ("../../x", "x"),
        ("/etc/passwd", "etc_passwd"),
        ("..", "scenario"),
        ("", "scenario"),
        ("a/../b", "a_b"),
        ("line\nbreak\x00nul", "line_break_nul"),
        ("C:\\Windows", "C_Windows"),
        (".hidden", "hidden"),
        ("brahmi2013", "brahmi2013"),
        ("ünïcödé-1.5", "ünïcödé-1.5"),
        ("x" * 300, "x" * 100),
    ],
)
def test_safe_folder_name(name: str, folder: str) -> None:
    got = safe_folder_name(name, "scenario")
    assert got == folder
    assert "/" not in got and "\\" not in got and ".." not in got and got.isprintable()


def test_a_hostile_scenario_name_stays_inside_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    for name in ("../../x", "/tmp/abs", ".."):
        code, _, err = _run(
            "run", str(GOOD), *SHORT, "--no-plots", "--set", f"scenario.name={json.dumps(name)}"
        )
        assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]
    assert sorted(p.name for p in work.iterdir()) == ["results"]
    assert sorted(p.name for p in (work / "results").iterdir()) == ["scenario", "tmp_abs", "x"]
    assert load_result(work / "results" / "x").name == "../../x"


# --------------------------------------------------------------------------- the save
def test_a_rerun_replaces_the_folder_as_a_whole(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code, _, err = _run("run", str(GOOD), *SHORT, "--out", str(out), "--formats", "png")
    assert code == 0, err
    assert len(list((out / "figures").iterdir())) == 8
    code, _, err = _run("run", str(GOOD), *SHORT, "--out", str(out), "--no-plots")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)  # no stale figures
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no staging folder left


@pytest.fixture
def fallback_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "systemp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    monkeypatch.chdir(tmp_path)
    return root


def _saved_in_fallback(err: str, fallback_root: Path, out: Path, reason: str) -> Path:
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"comanip: error: could not save the result in {out}: {reason}")
    (folder,) = list(fallback_root.iterdir())
    assert line.endswith(f"the run is kept in {folder}")
    assert load_result(folder).t[-1] == pytest.approx(0.01)
    assert "Traceback" not in err
    return folder


def test_a_full_disk_keeps_the_run_in_a_fallback_folder(tiny_fs: Path, fallback_root: Path) -> None:
    out = tiny_fs / "run"
    code, stdout, err = _run("run", str(GOOD), *SHORT, "--out", str(out), "--no-plots")
    assert code == EXIT_SAVE_FALLBACK, err
    folder = _saved_in_fallback(err, fallback_root, out, "No space left on device")
    assert f"wrote {folder}" in stdout
    assert list(tiny_fs.iterdir()) == []  # the staging folder was removed


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EIO])
def test_a_failed_save_keeps_the_run_in_a_fallback_folder(
    tmp_path: Path, fallback_root: Path, monkeypatch: pytest.MonkeyPatch, code: int
) -> None:
    out = tmp_path / "run"
    real = comanip.results._atomic_write

    def atomic_write(path: Path, write: Any) -> None:
        if str(path).startswith(str(tmp_path / ".comanip-tmp-")):
            raise OSError(code, os.strerror(code), str(path))
        real(path, write)

    monkeypatch.setattr(comanip.results, "_atomic_write", atomic_write)
    # The errno reaches only the message (comanip.results does not branch on it), so the
    # figures' way into the fallback folder is one path: drawn (8 figures) for one errno, not
    # three times.
    figures = ["--formats", "png"] if code == errno.ENOSPC else ["--no-plots"]
    exit_code, _, err = _run("run", str(GOOD), *SHORT, "--out", str(out), *figures)
    assert exit_code == EXIT_SAVE_FALLBACK, err
    folder = _saved_in_fallback(err, fallback_root, out, os.strerror(code))
    if code == errno.ENOSPC:
        assert len(list((folder / "figures").iterdir())) == 8  # the figures went with the data
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["systemp"]


def test_when_no_fallback_works_either_the_message_says_so(
    tmp_path: Path, fallback_root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_space(path: Path, write: Any) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(comanip.results, "_atomic_write", no_space)
    code, _, err = _run("run", str(GOOD), *SHORT, "--out", str(tmp_path / "run"), "--no-plots")
    assert code == EXIT_SAVE_FALLBACK
    assert err.strip().endswith("no fallback folder could be written either: the run is lost")
    assert list(fallback_root.iterdir()) == []
    leftovers = [p for p in tmp_path.rglob("*") if p.name.startswith(".comanip-")]
    assert leftovers == []


def test_figures_that_cannot_be_written_exit_4_with_the_data_saved(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import comanip.plots

    def full(*args: object, **kwargs: object) -> list[Path]:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(comanip.plots, "_write_figure", full)
    out = tmp_path / "run"
    code, _, err = _run("run", str(GOOD), *SHORT, "--out", str(out), "--formats", "png")
    assert code == EXIT_SAVE_FALLBACK
    assert f"draw them later with 'comanip plot {out}'" in err
    assert load_result(out).n_samples > 0
