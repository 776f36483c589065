"""Damaged result folders: ``load_result`` raises a one-line ResultError naming the file and the
problem, and ``comanip plot`` exits 2 with that line (and draws nothing); nothing is unpickled."""

from __future__ import annotations

import io
import json
import pickle
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from comanip.cli import main
from comanip.errors import ResultError
from comanip.results import load_result

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def good_result(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("good") / "run"
    args = ["run", str(DATA / "good_minimal.toml"), "--out", str(out), "--no-plots", "--quiet"]
    code = main([*args, "--set", "scenario.duration=0.01"], stdout=io.StringIO())
    assert code == 0
    return out


def _arrays(d: Path) -> dict[str, Any]:
    with np.load(d / "result.npz") as npz:
        return {k: npz[k] for k in npz.files}


def _rewrite_arrays(d: Path, change: Callable[[dict[str, Any]], None]) -> None:
    arrays = _arrays(d)
    change(arrays)
    np.savez(d / "result.npz", **arrays)


def _rewrite_meta(d: Path, change: Callable[[dict[str, Any]], None]) -> None:
    meta = json.loads((d / "meta.json").read_text())
    change(meta)
    (d / "meta.json").write_text(json.dumps(meta))


def _truncate(d: Path) -> None:
    data = (d / "result.npz").read_bytes()
    (d / "result.npz").write_bytes(data[: len(data) // 2])


def _set(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def change(m: dict[str, Any]) -> None:
        m[key] = value

    return change


def _drop(key: str) -> Callable[[dict[str, Any]], None]:
    def change(m: dict[str, Any]) -> None:
        del m[key]

    return change


def _object_array(a: dict[str, Any]) -> None:
    a["extra__evil"] = np.array([{"x": 1}, None], dtype=object)


def _single_npy(d: Path) -> None:
    with (d / "result.npz").open("wb") as fh:
        np.save(fh, np.zeros(3))


def _times(values: list[float]) -> Callable[[dict[str, Any]], None]:
    def change(a: dict[str, Any]) -> None:
        n = a["t"].shape[0]
        a["t"] = np.resize(np.array(values, dtype=float), n)

    return change


CORRUPTIONS: dict[str, tuple[Callable[[Path], None], str, str]] = {
    # name: (damage, file named, problem)
    "truncated_npz": (_truncate, "result.npz", "damaged or truncated .npz archive"),
    "npz_not_a_zip": (
        lambda d: (d / "result.npz").write_text("not a zip"),
        "result.npz",
        "cannot be read",
    ),
    "empty_npz": (lambda d: (d / "result.npz").write_bytes(b""), "result.npz", "empty file"),
    "missing_npz": (lambda d: (d / "result.npz").unlink(), "", "missing result.npz"),
    "npz_is_a_directory": (
        lambda d: ((d / "result.npz").unlink(), (d / "result.npz").mkdir()),
        "",
        "missing result.npz",
    ),
    "single_npy": (
        _single_npy,
        "result.npz",
        "not an .npz archive",
    ),
    "pickle_file": (
        lambda d: (d / "result.npz").write_bytes(pickle.dumps({"t": [0.0]})),
        "result.npz",
        "pickled data, refused",
    ),
    "object_array": (
        lambda d: _rewrite_arrays(d, _object_array),
        "result.npz",
        "holds Python objects",
    ),
    "missing_array": (
        lambda d: _rewrite_arrays(d, _drop("error")),
        "result.npz",
        "missing array 'error'",
    ),
    "missing_robot_array": (
        lambda d: _rewrite_arrays(d, _drop("tau_1")),
        "result.npz",
        "missing array 'tau_1'",
    ),
    "wrong_shape": (
        lambda d: _rewrite_arrays(d, lambda a: a.update(X_o=a["X_o"][:, :3])),
        "result.npz",
        "array 'X_o' has shape",
    ),
    "wrong_length": (
        lambda d: _rewrite_arrays(d, lambda a: a.update(V_o=a["V_o"][:-1])),
        "result.npz",
        "array 'V_o' has shape",
    ),
    "wrong_robot_count": (
        lambda d: _rewrite_arrays(d, lambda a: a.update(grasp_wrenches=a["grasp_wrenches"][:, :1])),
        "result.npz",
        "array 'grasp_wrenches' has shape",
    ),
    "tau_unlike_zeta": (
        lambda d: _rewrite_arrays(d, lambda a: a.update(tau_0=a["tau_0"][:, :2])),
        "result.npz",
        "array 'tau_0' has shape",
    ),
    "string_dtype": (
        lambda d: _rewrite_arrays(d, lambda a: a.update(t=a["t"].astype(str))),
        "result.npz",
        "array 't' has dtype",
    ),
    "integer_dtype": (
        lambda d: _rewrite_arrays(d, lambda a: a.update(error=a["error"].astype(np.int64))),
        "result.npz",
        "array 'error' has dtype int64 (expected float)",
    ),
    "nan_only_times": (
        lambda d: _rewrite_arrays(d, _times([np.nan])),
        "result.npz",
        "non-finite times",
    ),
    "times_not_increasing": (
        lambda d: _rewrite_arrays(d, _times([0.0, 0.002, 0.001])),
        "result.npz",
        "not increasing",
    ),
    "missing_meta": (lambda d: (d / "meta.json").unlink(), "", "missing meta.json"),
    "meta_not_json": (
        lambda d: (d / "meta.json").write_text("{'single': quotes}"),
        "meta.json",
        "not valid JSON",
    ),
    "meta_empty": (lambda d: (d / "meta.json").write_text(""), "meta.json", "empty file"),
    "meta_not_an_object": (
        lambda d: (d / "meta.json").write_text("[1, 2]"),
        "meta.json",
        "expected a JSON object, got list",
    ),
    "meta_not_utf8": (
        lambda d: (d / "meta.json").write_bytes(b'{"message": "\xe9"}'),
        "meta.json",
        "not UTF-8",
    ),
    "meta_deep": (
        lambda d: (d / "meta.json").write_text("[" * 100000 + "]" * 100000),
        "meta.json",
        "nested too deeply",
    ),
    "meta_wrong_format": (
        lambda d: _rewrite_meta(d, _set("format", "something-else")),
        "meta.json",
        "not a comanip result (format 'something-else')",
    ),
    "meta_future_version": (
        lambda d: _rewrite_meta(d, _set("format_version", 99)),
        "meta.json",
        "format_version 99 is not supported",
    ),
    "meta_success_string": (
        lambda d: _rewrite_meta(d, _set("success", "yes")),
        "meta.json",
        "success: expected a boolean, got a string",
    ),
    "meta_wall_time_bool": (
        lambda d: _rewrite_meta(d, _set("wall_time_s", True)),
        "meta.json",
        "wall_time_s: expected an integer or a number, got a boolean",
    ),
    "meta_scenario_list": (
        lambda d: _rewrite_meta(d, _set("scenario", [])),
        "meta.json",
        "scenario: expected an object, got an array",
    ),
    "meta_robot_names_numbers": (
        lambda d: _rewrite_meta(d, _set("robot_names", [1, 2])),
        "meta.json",
        "robot_names: expected an array of strings",
    ),
    "meta_missing_key": (
        lambda d: _rewrite_meta(d, _drop("n_robots")),
        "meta.json",
        "missing key 'n_robots'",
    ),
    "meta_more_robots": (
        lambda d: _rewrite_meta(d, _set("n_robots", 3)),
        "result.npz",
        "missing array 'q_2'",
    ),
    "meta_null_message": (
        lambda d: _rewrite_meta(d, _set("message", None)),
        "meta.json",
        "message: expected a string, got null",
    ),
}


@pytest.fixture
def damaged(request: pytest.FixtureRequest, good_result: Path, tmp_path: Path) -> Path:
    d = tmp_path / "damaged"
    shutil.copytree(good_result, d)
    damage, _, _ = CORRUPTIONS[request.param]
    damage(d)
    return d


def test_the_good_result_loads_and_plots(good_result: Path, tmp_path: Path) -> None:
    d = tmp_path / "copy"
    shutil.copytree(good_result, d)
    assert load_result(d).n_samples == 11
    out, err = io.StringIO(), io.StringIO()
    assert main(["plot", str(d), "--formats", "png"], stdout=out, stderr=err) == 0, err
    assert len(CORRUPTIONS) >= 12


@pytest.mark.parametrize("damaged", sorted(CORRUPTIONS), indirect=True)
def test_a_damaged_result_is_refused_in_one_line(damaged: Path, request: Any) -> None:
    name = request.node.callspec.params["damaged"]
    _, file, problem = CORRUPTIONS[name]
    where = str(damaged / file) if file else str(damaged)
    with pytest.raises(ResultError) as info:
        load_result(damaged)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(f"{where}: ") and problem in text, text
    out, err = io.StringIO(), io.StringIO()
    code = main(["plot", str(damaged), "--formats", "png"], stdout=out, stderr=err)
    assert code == 2 and out.getvalue() == ""
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0] == f"comanip: error: {text}"
    assert not (damaged / "figures").exists()


def test_a_missing_or_file_result_directory(tmp_path: Path) -> None:
    with pytest.raises(ResultError, match="no such directory"):
        load_result(tmp_path / "nothing")
    (tmp_path / "file").write_text("")
    with pytest.raises(ResultError, match="not a directory"):
        load_result(tmp_path / "file")


def test_never_unpickles(
    good_result: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    d = tmp_path / "evil"
    shutil.copytree(good_result, d)
    _rewrite_arrays(d, _object_array)

    def no_unpickling(*args: object, **kwargs: object) -> None:
        raise AssertionError("unpickled")

    monkeypatch.setattr(pickle, "loads", no_unpickling)
    monkeypatch.setattr(pickle, "load", no_unpickling)
    with pytest.raises(ResultError, match="holds Python objects"):
        load_result(d)
