"""The malformed-input corpus: every file of tests/data/bad_*.toml (the schema's own cases, also
read by test_scenario.py) and tests/data/malformed/ (encodings, nesting, absurd values, events,
types, JSON), and a few
made on the fly (too large, a directory, a FIFO, unreadable...), is refused by both
``comanip validate`` and ``comanip run`` with exit 2 and one line naming the file, before
anything is simulated or written.

The expected part of each message is the ``# expect:`` line of a text file (alternatives
separated by ``|``: the key a schema with physical ranges names, or the stage that refuses the
value today), or, for a file whose bytes cannot hold a readable comment (other encodings, JSON,
binary), its entry in ``tests/data/malformed/expect_binary.json``. How fast each refusal is, is
measured by ``bench/bench_refusal.py`` (not asserted here).
"""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import comanip.cli
from comanip.cli import main
from comanip.scenario import MAX_SCENARIO_BYTES

DATA = Path(__file__).parent / "data"
GOOD = DATA / "good_minimal.toml"
MALFORMED = DATA / "malformed"
EXPECT_BINARY: dict[str, str] = json.loads((MALFORMED / "expect_binary.json").read_text())
CORPUS = sorted(
    [*DATA.glob("bad_*.toml"), *MALFORMED.glob("bad_*.toml"), *MALFORMED.glob("bad_*.json")]
)


def _params() -> list[object]:
    return [pytest.param(path, id=path.name) for path in CORPUS]


def _expected(path: Path) -> list[str]:
    if path.name in EXPECT_BINARY:
        return EXPECT_BINARY[path.name].split("|")
    text = path.read_bytes().decode("utf-8", "replace")
    m = re.search(r"^# expect: (.+)$", text, re.MULTILINE)
    assert m, f"{path.name}: no '# expect:' line and no entry in expect_binary.json"
    return m.group(1).strip().split("|")


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def _assert_refused(code: int, out: str, err: str, label: str, expected: list[str]) -> None:
    assert code == 2, (code, err)
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"comanip: error: {label}"), lines[0]
    assert any(e in lines[0] for e in expected), (expected, lines[0])
    assert "Traceback" not in err and "internal error" not in err


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """Runs in an empty current directory (so a default ``results/`` would show) with the
    simulation entry point replaced by one that fails the test."""

    def simulate(*args: object, **kwargs: object) -> None:
        raise AssertionError("the run was simulated")

    monkeypatch.setattr(comanip.cli, "_simulate", simulate)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_corpus_has_at_least_80_files() -> None:
    assert len(CORPUS) >= 80
    assert set(EXPECT_BINARY) <= {p.name for p in CORPUS}
    # Committed files are small (the huge ones are made by the tests).
    assert max(p.stat().st_size for p in CORPUS) < 128 * 1024


@pytest.mark.parametrize("path", _params())
def test_validate_refuses_in_one_line(path: Path) -> None:
    _assert_refused(*_run("validate", str(path)), str(path), _expected(path))


@pytest.mark.parametrize("path", _params())
def test_run_refuses_before_simulating(path: Path, no_simulation: Path) -> None:
    out_dir = no_simulation / "out"
    code, out, err = _run("run", str(path), "--out", str(out_dir), "--no-plots")
    _assert_refused(code, out, err, str(path), _expected(path))
    assert sorted(no_simulation.iterdir()) == []  # neither --out nor results/ was created


def test_a_utf8_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + GOOD.read_bytes())
    code, out, err = _run("validate", str(bom))
    assert code == 0 and err == "" and out.startswith(f"{bom}: ok")


# --------------------------------------------------------------------------- made on the fly
def test_a_file_over_the_size_limit_is_refused_before_it_is_read(
    no_simulation: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A sparse 20 GB file: refused from its size, without reading it.
    huge = no_simulation / "huge.toml"
    with huge.open("wb") as fh:
        fh.truncate(20 * 1024**3)
    reads: list[Path] = []
    real_open = Path.open

    def watched_open(self: Path, *args: object, **kwargs: object) -> object:
        reads.append(self)
        return real_open(self, *args, **kwargs)  # type: ignore[call-overload]

    monkeypatch.setattr(Path, "open", watched_open)
    for cmd in ("validate", "run"):
        code, out, err = _run(cmd, str(huge))
        _assert_refused(code, out, err, str(huge), ["file too large"])
        assert str(20 * 1024**3) in err and str(MAX_SCENARIO_BYTES) in err
    assert huge not in reads
    huge.unlink()
    assert sorted(no_simulation.iterdir()) == []


def test_a_real_file_just_over_the_limit_and_one_over_1_mb(no_simulation: Path) -> None:
    for name, size in (("over.toml", MAX_SCENARIO_BYTES + 1), ("big.toml", 1_500_000)):
        path = no_simulation / name
        text = GOOD.read_text()
        path.write_text(text + "#" * (size - len(text) - 1) + "\n")
        assert path.stat().st_size == size
        for cmd in ("validate", "run"):
            code, out, err = _run(cmd, str(path))
            _assert_refused(code, out, err, str(path), [f"({size} bytes"])
        path.unlink()
    assert sorted(no_simulation.iterdir()) == []


def test_a_large_file_under_the_limit_is_read(tmp_path: Path) -> None:
    path = tmp_path / "long.toml"
    text = GOOD.read_text()
    path.write_text(text + "# padding\n" * ((MAX_SCENARIO_BYTES - len(text)) // 10))
    assert path.stat().st_size <= MAX_SCENARIO_BYTES
    code, out, _ = _run("validate", str(path))
    assert code == 0 and out.startswith(f"{path}: ok")


@pytest.mark.parametrize("kind", ["directory", "missing", "fifo", "too_long", "nul", "unreadable"])
def test_unusable_paths_are_refused(
    kind: str, no_simulation: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = no_simulation / "in"
    root.mkdir()
    path = root / "scenario.toml"
    expected = {
        "directory": "is a directory",
        "missing": "no such scenario file",
        "fifo": "not a regular file",
        "too_long": "name too long",
        "nul": "NUL character",
        "unreadable": "permission denied",
    }[kind]
    label = str(path)
    if kind == "directory":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "too_long":
        path = root / ("x" * 300 + ".toml")
        label = str(path)
    elif kind == "nul":
        path = Path(f"{path}\x00x")
        label = repr(str(path))
    elif kind == "unreadable":
        path.write_bytes(GOOD.read_bytes())
        if os.geteuid() == 0:  # root reads a mode-000 file: make the open fail instead
            real_open = Path.open

            def denied(self: Path, *args: object, **kwargs: object) -> object:
                if self == path:
                    raise PermissionError(13, "Permission denied", str(self))
                return real_open(self, *args, **kwargs)  # type: ignore[call-overload]

            monkeypatch.setattr(Path, "open", denied)
        else:  # pragma: no cover - the test machine runs as root
            path.chmod(0)
    for cmd in ("validate", "run"):
        code, out, err = _run(cmd, str(path))
        _assert_refused(code, out, err, label, [expected])
    assert sorted(p.name for p in no_simulation.iterdir()) == ["in"]


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("controller.Gamma=" + "[" * 3000 + "1" + "]" * 3000, "nested too deeply"),
        ("controller.Gamma=" + "[" * 40 + "1" + "]" * 40, "nested more than"),
        ("scenario.seed=" + "7" * 5000, "4300 digits"),
        ("robots[" + "9" * 5000 + "].heading=1", "bad key path segment"),
        ("robots[7].heading=1", "index 7 out of range"),
        ("scenario.duration=1e308", "scenario.duration"),
        ("scenario.control_period=1e-300", "scenario.control_period"),
        ("payload.inertia=[1e308, 1e308, 1e308]", "payload"),
    ],
    ids=lambda v: v[:30],
)
def test_bad_overrides_are_refused_in_one_line(
    override: str, expected: str, no_simulation: Path
) -> None:
    for cmd in ("validate", "run"):
        code, out, err = _run(cmd, str(GOOD), "--set", override)
        assert code == 2 and out == "" and len(err.splitlines()) == 1, err
        assert err.startswith("comanip: error: ") and expected in err, err
        assert "Traceback" not in err and "internal error" not in err
    assert sorted(no_simulation.iterdir()) == []


# --------------------------------------------------------------------------- real process
@pytest.mark.parametrize(
    "name",
    ["malformed/bad_utf16_bom.toml", "malformed/bad_deep_arrays.toml", "bad_negative_mass.toml"],
)
def test_the_console_script_refuses_without_a_traceback(name: str, tmp_path: Path) -> None:
    script = Path(sys.executable).parent / "comanip"
    argv = [str(script)] if script.exists() else [sys.executable, "-m", "comanip"]
    for cmd in ("validate", "run"):
        proc = subprocess.run(
            [*argv, cmd, str(DATA / name)],
            capture_output=True,
            text=True,
            check=False,
            cwd=tmp_path,
        )
        assert proc.returncode == 2, proc.stderr
        assert proc.stdout == ""
        assert len(proc.stderr.splitlines()) == 1, proc.stderr
        assert proc.stderr.startswith(f"comanip: error: {DATA / name}: ")
        assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []
