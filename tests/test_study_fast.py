"""What makes a study's runs cheap keeps their results: the build cache shared by a worker's
runs, the controller build() checked handed to the run, the batched cache files of the
client and the validated scenario a serial run reuses (issue 13 acceptance 4).

Every check compares against the same thing computed without the shortcut (a fresh build, a
fresh parse, one row per file), never against stored numbers. Runs are 0.02 s of brahmi2013;
the test of 24 of them (about 5 s on a quiet machine) is marked slow."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from comanip.errors import ConfigError
from comanip.scenario import apply_overrides, build, parse_scenario, read_raw, scenario_to_dict
from comanip.scenario.build import BuildCache
from comanip.study import RunCache, plan_study
from comanip.study import execute as study_execute
from comanip.study.execute import execute_run

STUDY = """\
[study]
name = "fast"
base = "brahmi2013"
seed = 11
controllers = ["paper", "oracle", "pd"]

[set.scenario]
duration = 0.02

[set.estimates]
high = 5.0

[[grid]]
key = "estimates.initial_factor"
values = [0.5, 2.0]

[random]
count = 2

[[random.axes]]
key = "mismatch.grasp_offset"
distribution = "uniform"
low = 0.0
high = 0.01

[[random.axes]]
key = "actuators.joint_viscous"
distribution = "uniform"
low = 0.0
high = 0.5
"""


def _scenario(*overrides: str) -> Any:
    raw, _ = read_raw("brahmi2013")
    return parse_scenario(apply_overrides(raw, ["scenario.duration=0.02", *overrides]))


def _without_timing(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k != "wall_time_s"}


def _plan(tmp_path: Path) -> Any:
    path = tmp_path / "study.toml"
    path.write_text(STUDY, encoding="utf-8")
    return plan_study(path)


def _same_arrays(a: Any, b: Any) -> bool:
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def test_a_cached_build_equals_a_fresh_one_and_shares_only_immutable_parts() -> None:
    cache = BuildCache()
    first = build(_scenario("estimates.initial_factor=2.0"), cache)
    misses = cache.misses
    sc = _scenario("estimates.initial_factor=2.0", "mismatch.grasp_offset=0.004")
    cached, fresh = build(sc, cache), build(sc)
    # robots ... estimates: all reused; the controller's start grasp frames are new (the first
    # build, without a mismatch, had no start gap to measure)
    assert cache.hits >= 5 and cache.misses == misses + 1
    assert cached.robots is first.robots and cached.truth is first.truth
    assert [r.name for r in cached.robots] == [r.name for r in fresh.robots]
    assert _same_arrays(cached.truth.theta_object, fresh.truth.theta_object)
    for a, b in zip(cached.truth.theta_bodies, fresh.truth.theta_bodies, strict=True):
        assert _same_arrays(a, b)
    for a, b, c in zip(
        cached.start_configurations,
        fresh.start_configurations,
        first.start_configurations,
        strict=True,
    ):
        assert _same_arrays(a, b)
        assert a is not c and a.flags.writeable  # each build its own start
    obj_c, bodies_c = cached.controller_options["estimates"]
    obj_f, bodies_f = fresh.controller_options["estimates"]
    assert _same_arrays(obj_c.theta0, obj_f.theta0)
    for rc, rf in zip(bodies_c, bodies_f, strict=True):
        for bc, bf in zip(rc, rf, strict=True):
            assert _same_arrays(bc.theta0, bf.theta0)
            assert _same_arrays(bc.bounds.lower, bf.bounds.lower)
    # The grasp offset is drawn per run: not taken from the first build.
    assert cached.controller_payload is not None and first.controller_payload is None
    g_c = [g.position for g in cached.controller_payload.grasps]
    g_f = [g.position for g in fresh.model_payload.grasps]
    assert all(_same_arrays(a, b) for a, b in zip(g_c, g_f, strict=True))
    # Another estimate factor: new estimates, the same robots.
    other = build(_scenario("estimates.initial_factor=0.5"), cache)
    assert other.robots is first.robots
    assert not _same_arrays(other.controller_options["estimates"][0].theta0, obj_c.theta0)


def test_the_start_velocities_and_grasp_frames_are_shared_per_plant_and_mismatch() -> None:
    cache = BuildCache()
    sc = _scenario("mismatch.grasp_offset=0.004", "sensors.bias_q=1e-4")
    first = build(sc, cache)
    state = first.initial_state
    gap = first._start_gap
    keys = {key[0] for key in cache._entries}
    assert {"velocities", "start_poses"} <= keys
    misses = cache.misses
    again, fresh = build(sc, cache), build(sc)
    hits = cache.hits
    zeta = again.initial_state.zeta
    assert cache.hits == hits + 1 and cache.misses == misses  # both made by the first build
    assert again._start_gap == fresh._start_gap == gap > 0.0
    for a, b, c in zip(zeta, fresh.initial_state.zeta, state.zeta, strict=True):
        assert _same_arrays(a, b) and _same_arrays(a, c)
    # Another engine, another bias: made again (not the first build's).
    misses = cache.misses
    other = build(_scenario("mismatch.grasp_offset=0.004", "plant.engine='pinocchio'"), cache)
    _ = other.initial_state, other._start_gap
    assert cache.misses == misses + 2
    # A replaced built scenario does not take the build's cache along.
    assert "_cache_ref" not in dataclasses.replace(first).__dict__


def test_a_study_run_records_the_plain_scenario_it_was_given() -> None:
    sc = _scenario()
    plain = scenario_to_dict(sc)
    given = build(sc, BuildCache(), plain=plain)
    assert given.plain_scenario is plain
    assert build(sc).plain_scenario == plain


def test_a_refused_scenario_is_refused_every_time_and_never_cached() -> None:
    cache = BuildCache()
    bad = _scenario("payload.initial_pose=[0.0, 0.0, 30.0, 0.0]")  # out of the arms' reach
    messages = []
    for _ in range(2):
        with pytest.raises(ConfigError) as info:
            build(bad, cache)
        messages.append(str(info.value))
    with pytest.raises(ConfigError) as info:
        build(bad)
    assert messages[0] == messages[1] == str(info.value)
    assert "unreachable start" in messages[0]
    # Only what succeeded before the refusal is stored (the robots, the payload, ...).
    assert all(key[0] != "start" for key in cache._entries)


def test_the_cache_keeps_at_most_max_entries() -> None:
    cache = BuildCache(max_entries=3)
    for k in range(5):
        assert cache.get(("k", k), lambda k=k: k * k) == k * k
    assert len(cache) == 3 and cache.get(("k", 4), lambda: -1) == 16
    assert cache.get(("k", 0), lambda: -1) == -1  # dropped, made again


def test_make_controller_hands_out_builds_controller_once_then_new_ones() -> None:
    built = build(_scenario())
    a, b = built.make_controller(), built.make_controller()
    assert a is not b and type(a) is type(b)


@pytest.mark.slow
def test_rows_with_the_shared_build_cache_equal_rows_built_from_scratch(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plan = _plan(tmp_path)
    runs = plan.runs
    shared = [_without_timing(execute_run(run)) for run in runs]
    fresh = []
    for run in runs:
        # A new cache for every run: nothing reused; and the worker's parse of the plain form.
        monkeypatch.setattr(study_execute, "_BUILD_CACHE", [BuildCache()])
        fresh.append(_without_timing(execute_run(run.without_resolved())))
    assert len(shared) == 12
    assert {r["status"] for r in shared} == {"completed"}
    assert json.dumps(shared, sort_keys=True) == json.dumps(fresh, sort_keys=True)


def test_the_resolved_scenario_of_a_run_is_the_parse_of_its_plain_form(tmp_path: Path) -> None:
    for run in _plan(tmp_path).runs:
        assert run.resolved is not None
        assert parse_scenario(run.scenario) == run.resolved
        assert run.without_resolved().resolved is None and run.without_resolved() == run


def test_the_run_cache_writes_one_file_per_batch_and_reads_every_row(tmp_path: Path) -> None:
    rows = [{"run_key": f"{k:064x}", "index": k, "x": 0.1 * k} for k in range(5)]
    cache = RunCache(tmp_path)
    cache.put_many(rows[:3])
    cache.put(rows[3])
    assert len(list(tmp_path.glob("*.json"))) == 2
    # A file of one row as the cache wrote it before batches, and one that is not JSON.
    (tmp_path / f"{rows[4]['run_key']}.json").write_text(json.dumps(rows[4]), encoding="utf-8")
    (tmp_path / "broken.json").write_text("{not json", encoding="utf-8")
    again = RunCache(tmp_path)
    assert again.keys() == {r["run_key"] for r in rows}
    for row in rows:
        assert again.get(row["run_key"]) == row
    assert again.get("0" * 63 + "9") is None
    got = again.get(rows[0]["run_key"])
    assert got is not None
    got["index"] = 99  # a copy: the cache keeps its row
    assert again.get(rows[0]["run_key"]) == rows[0]
    assert not list(tmp_path.glob("*.tmp"))


def test_strided_batches_hold_every_run_once_and_mix_the_expansion(tmp_path: Path) -> None:
    from comanip.study.execute import batches_of

    runs = _plan(tmp_path).runs  # 12 runs: paper, oracle, pd blocks of 4
    for size in (1, 2, 5, 12, 50):
        batches = batches_of(runs, size)
        flat = sorted(r.index for b in batches for r in b)
        assert flat == list(range(len(runs)))  # none lost, none twice
        assert all(1 <= len(b) <= size for b in batches)
        assert len(batches) == -(-len(runs) // size)
    three = batches_of(runs, 3)  # 4 tasks of 3: each one run of every controller
    assert [{dict(r.axes)["controller"] for r in b} for b in three] == [
        {"paper", "oracle", "pd"}
    ] * 4
