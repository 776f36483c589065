"""comanip sweep: the study model, its expansion into runs, the cache, the executors (serial and
Dask distributed), the tables and figures (docs/robustness.md).

The runs are tiny (0.02 s simulated of brahmi2013); the Dask tests (a LocalCluster takes seconds
to start) are marked slow."""

from __future__ import annotations

import copy
import io
import json
import math
import os
import signal
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from comanip.cli import main
from comanip.errors import ConfigError
from comanip.results import compute_metrics
from comanip.scenario import build, load_scenario, parse_scenario, scenario_to_dict
from comanip.scenario.run import run_scenario
from comanip.study import RunCache, load_study, parse_study, plan_study, run_study, subset, sweep
from comanip.study.execute import flatten_metrics
from comanip.study.expand import builtin_studies, expand_study, random_draws, run_key
from comanip.study.table import TIMING_COLUMNS, read_csv, read_parquet, rows_to_table

TINY = """\
[study]
name = "tiny"
base = "brahmi2013"
seed = 7
controllers = ["paper", "pd"]

[set.scenario]
duration = 0.02

[[grid]]
key = "estimates.initial_factor"
values = [0.5, 2.0]

[random]
count = 2

[[random.axes]]
key = "noise.q"
distribution = "loguniform"
low = 1e-6
high = 1e-4
"""


def _write(tmp_path: Path, text: str = TINY, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def _without_timing(table: Any) -> Any:
    return table.drop_columns([c for c in TIMING_COLUMNS if c in table.column_names])


# --------------------------------------------------------------------------- the model
@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (("seed = 7", "seed = 7\nsed = 1"), "study.sed"),
        (('key = "noise.q"', 'key = "noise.qq"'), "noise.qq"),
        (('key = "estimates.initial_factor"', 'key = "sensor.delay"'), "sensor.delay"),
        (("values = [0.5, 2.0]", "values = []"), "grid[0].values"),
        (("values = [0.5, 2.0]", "low = 2.0\nhigh = 1.0\nnum = 3"), "grid[0].high"),
        (("values = [0.5, 2.0]", "low = 1.0\nhigh = 2.0\nnum = 0"), "grid[0].num"),
        (("values = [0.5, 2.0]", "values = [0.5, 7.0]"), "estimates.initial_factor"),
        (('distribution = "loguniform"', 'distribution = "gauss"'), "random.axes[0].distribution"),
        (("low = 1e-6", "low = -1.0"), "random.axes[0].low"),
        (("high = 1e-4", "high = 1e-7"), "random.axes[0].high"),
        (("count = 2", "count = 0"), "random.count"),
        (('"pd"]', '"nope"]'), "study.controllers[1]"),
        (("duration = 0.02", "duration = 0.02\nlength = 3"), "scenario.length"),
        (('base = "brahmi2013"', 'base = "no_such_base"'), "study.base"),
    ],
    ids=lambda v: v if isinstance(v, str) else v[1][:24],
)
def test_a_bad_study_exits_2_with_one_line_naming_the_key(
    tmp_path: Path, edit: tuple[str, str], key: str
) -> None:
    assert edit[0] in TINY
    path = _write(tmp_path, TINY.replace(edit[0], edit[1], 1))
    code, _, err = _cli("sweep", str(path), "--workers", "0", "--out", str(tmp_path / "o"))
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("comanip: error: "), err
    assert key in lines[0], lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "o" / "runs.parquet").exists()  # refused before anything ran


def test_the_normal_distribution_needs_a_positive_std(tmp_path: Path) -> None:
    text = TINY.replace(
        'distribution = "loguniform"\nlow = 1e-6\nhigh = 1e-4',
        'distribution = "normal"\nmean = 1e-4\nstd = 0.0',
    )
    with pytest.raises(ConfigError, match=r"random\.axes\[0\]\.std"):
        load_study(_write(tmp_path, text))


def test_the_resolved_study_reads_back_to_the_same_study(tmp_path: Path) -> None:
    report = sweep(_write(tmp_path), out=tmp_path / "o", limit=1, plots=False)
    raw = tomllib.loads((tmp_path / "o" / "study.resolved.toml").read_text(encoding="utf-8"))
    assert parse_study(raw) == report.plan.study


# --------------------------------------------------------------------------- expansion
def test_the_grid_is_a_cartesian_product_and_the_seeds_distinct_and_reproducible(
    tmp_path: Path,
) -> None:
    text = TINY.replace("seed = 7\n", "seed = 7\nrepeats = 3\n").replace(
        "[random]", '[[grid]]\nkey = "noise.zeta"\nvalues = [0.0, 1e-4, 1e-3]\n\n[random]'
    )
    plan = plan_study(_write(tmp_path, text))
    # 2 controllers x 2 factors x 3 zeta x 2 draws x 3 repeats
    assert len(plan.runs) == 2 * 2 * 3 * 2 * 3
    assert [r.index for r in plan.runs] == list(range(len(plan.runs)))
    combos = {tuple(v for _, v in r.axes) for r in plan.runs}
    assert len(combos) == len(plan.runs) // 3  # repeats share their axes' values only
    seeds = [r.seed for r in plan.runs]
    assert len(set(seeds)) == len(seeds)
    assert all(0 <= s <= 10**18 for s in seeds)
    again = plan_study(_write(tmp_path, text))
    assert [r.seed for r in again.runs] == seeds and [r.key for r in again.runs] == [
        r.key for r in plan.runs
    ]
    other = plan_study(_write(tmp_path, text.replace("seed = 7", "seed = 8")))
    assert not set(seeds) & {r.seed for r in other.runs}
    for run in plan.runs:  # each run is a resolved scenario holding its own axis values
        sc = parse_scenario(run.scenario)
        assert scenario_to_dict(sc) == run.scenario
        axes = dict(run.axes)
        assert sc.scenario.seed == run.seed and sc.noise.seed == run.seed
        assert sc.controller.name == axes["controller"]
        assert sc.estimates.initial_factor == axes["estimates.initial_factor"]
        assert sc.noise.zeta == axes["noise.zeta"] and sc.noise.q == axes["noise.q"]
        assert sc.scenario.duration == 0.02


def test_random_draws_are_reproducible_within_bounds_and_distributed_as_asked(
    tmp_path: Path,
) -> None:
    text = TINY.replace("count = 2", "count = 4000") + (
        '\n[[random.axes]]\nkey = "noise.zeta"\ndistribution = "uniform"\nlow = 0.0\nhigh = 2.0\n'
        '\n[[random.axes]]\nkey = "payload.mass"\ndistribution = "normal"\nmean = 1.0\n'
        "std = 0.1\n"
        '\n[[random.axes]]\nkey = "controller.lam"\ndistribution = "choice"\n'
        "values = [100.0, 180.0]\n"
    )
    study, _, _ = load_study(_write(tmp_path, text))
    draws = np.array(random_draws(study), dtype=float)
    assert np.array_equal(draws, np.array(random_draws(study), dtype=float))
    n = len(draws)
    q, zeta, mass, lam = draws.T
    assert np.all((q >= 1e-6) & (q <= 1e-4)) and np.all((zeta >= 0.0) & (zeta <= 2.0))
    # Standard errors of the means: log-uniform (uniform in log), uniform, normal, choice.
    log_mid, log_sd = math.log(1e-5), math.log(100.0) / math.sqrt(12.0)
    assert abs(np.mean(np.log(q)) - log_mid) < 4 * log_sd / math.sqrt(n)
    assert abs(np.mean(zeta) - 1.0) < 4 * (2.0 / math.sqrt(12.0)) / math.sqrt(n)
    assert abs(np.mean(mass) - 1.0) < 4 * 0.1 / math.sqrt(n)
    assert abs(np.std(mass) - 0.1) < 0.01
    assert set(lam) == {100.0, 180.0} and abs(np.mean(lam == 180.0) - 0.5) < 0.05
    # The random axes are independent streams (no two axes share draws).
    assert abs(np.corrcoef(np.log(q), zeta)[0, 1]) < 4 / math.sqrt(n)
    # An extended count keeps the earlier draws.
    more, _, _ = load_study(_write(tmp_path, text.replace("count = 4000", "count = 4100")))
    assert np.array_equal(np.array(random_draws(more)[:n], dtype=float), draws)


def test_an_extended_study_keeps_the_runs_it_had(tmp_path: Path) -> None:
    small = plan_study(_write(tmp_path, TINY))
    big_text = TINY.replace("values = [0.5, 2.0]", "values = [0.5, 2.0, 1.0]").replace(
        "count = 2", "count = 3"
    )
    big = plan_study(_write(tmp_path, big_text, "big.toml"))
    assert {r.key for r in small.runs} <= {r.key for r in big.runs}
    assert len(big.runs) == 2 * 3 * 3


def test_the_run_key_is_canonical_and_changes_with_every_scenario_value(tmp_path: Path) -> None:
    run = plan_study(_write(tmp_path)).runs[0]
    assert run_key(run.scenario) == run.key
    shuffled = json.loads(json.dumps(run.scenario))
    shuffled = {k: shuffled[k] for k in reversed(list(shuffled))}
    assert run_key(shuffled) == run.key
    changes = [
        ("payload", "mass", 1.0 + 1e-12),
        ("guards", "max_abs", 1e7),
        ("scenario", "seed", run.seed + 1),
        ("estimates", "rho", 10.5),
        ("controller", "lam", 181.0),
    ]
    keys = {run.key}
    for section, key, value in changes:
        changed = copy.deepcopy(run.scenario)
        assert changed[section][key] != value
        changed[section][key] = value
        keys.add(run_key(changed))
    changed = copy.deepcopy(run.scenario)
    changed["robots"][1]["heading"] += 1e-9
    keys.add(run_key(changed))
    assert len(keys) == len(changes) + 2


def test_limit_runs_a_seeded_subset_and_a_larger_limit_a_superset(tmp_path: Path) -> None:
    plan = plan_study(_write(tmp_path))
    three, five = subset(plan, 3), subset(plan, 5)
    assert len(three) == 3 and len(five) == 5
    assert {r.index for r in three} <= {r.index for r in five}
    assert [r.index for r in five] == sorted(r.index for r in five)
    assert subset(plan, 3) == three and subset(plan, None) == plan.runs


# --------------------------------------------------------------------------- running
def test_a_row_holds_the_metrics_of_the_same_run_made_by_comanip_run(tmp_path: Path) -> None:
    plan = plan_study(_write(tmp_path))
    run = plan.runs[5]
    stats = run_study([run], RunCache(tmp_path / "cache"))
    (row,) = stats.rows
    axes = dict(run.axes)
    # The same run, made independently the way `comanip run --set ...` makes it.
    sc = load_scenario(
        "brahmi2013",
        [
            "scenario.duration=0.02",
            f"scenario.seed={run.seed}",
            f"estimates.initial_factor={axes['estimates.initial_factor']!r}",
            f"noise.q={axes['noise.q']!r}",
        ],
    )
    if axes["controller"] != sc.controller.name:
        from comanip.scenario import with_controller

        sc, _ = with_controller(sc, axes["controller"])
    expected = flatten_metrics(compute_metrics(run_scenario(build(sc), progress=False)))
    assert row["status"] == "completed" and row["index"] == 5 and row["seed"] == run.seed
    for name, value in expected.items():
        assert row[name] == value, name
    assert row["wall_time_s"] > 0.0


def test_a_diverged_run_is_a_row_and_the_divergence_map_shows_it(tmp_path: Path) -> None:
    text = TINY.replace(
        "[random]", '[[grid]]\nkey = "guards.max_abs"\nvalues = [1.0, 1e6]\n\n[random]'
    )
    report = sweep(_write(tmp_path, text), out=tmp_path / "o")
    rows = report.stats.rows
    assert len(rows) == 2 * 2 * 2 * 2
    for row in rows:  # a 1.0 guard is below the ~11 N·m holding torque: every such run diverges
        assert row["status"] == ("diverged" if row["guards.max_abs"] == 1.0 else "completed")
    assert report.statuses == {"diverged": 8, "completed": 8}
    names = sorted(p.name for p in report.figures)
    assert names == [
        "divergence_estimates.initial_factor__guards.max_abs.png",
        "quantiles_estimates.initial_factor.png",
        "quantiles_guards.max_abs.png",
        "quantiles_noise.q.png",
    ]
    for path in report.figures:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_figures_drawn_by_two_forked_jobs_are_the_files_drawn_here(tmp_path: Path) -> None:
    from comanip.study.figures import plot_study

    text = TINY.replace(
        "[random]", '[[grid]]\nkey = "guards.max_abs"\nvalues = [1.0, 1e6]\n\n[random]'
    )
    report = sweep(_write(tmp_path, text), out=tmp_path / "o", plots=False)
    table = read_parquet(tmp_path / "o" / "runs.parquet")
    axes = [(a.key, True) for a in report.plan.study.grid] + [("noise.q", False)]
    metric = report.plan.study.figures.metric
    drawn = {
        name: plot_study(table, axes, metric, tmp_path / name, jobs=jobs)
        for name, jobs in (("here", 1), ("again", 1), ("forked", 2))
    }
    names = [p.name for p in drawn["here"]]
    assert names == [
        "quantiles_estimates.initial_factor.png",
        "quantiles_guards.max_abs.png",
        "quantiles_noise.q.png",
        "divergence_estimates.initial_factor__guards.max_abs.png",
    ]
    for paths in drawn.values():  # the same files in the same order, to the byte
        assert [p.name for p in paths] == names
        assert [p.read_bytes() for p in paths] == [p.read_bytes() for p in drawn["here"]]
    with pytest.raises(ValueError, match="jobs"):
        plot_study(table, axes, metric, tmp_path / "none", jobs=0)
    with pytest.raises(ValueError, match="jobs"):  # before anything runs or is written
        sweep(_write(tmp_path, text), out=tmp_path / "refused", jobs=0)
    assert not (tmp_path / "refused").exists()


def test_a_run_the_controller_refuses_is_a_cached_row(tmp_path: Path) -> None:
    text = TINY.replace('controllers = ["paper", "pd"]', 'controllers = ["paper"]').replace(
        "[random]", '[[grid]]\nkey = "noise.X_o"\nvalues = [0.0, 0.05]\n\n[random]'
    )
    path = _write(tmp_path, text)
    report = sweep(path, out=tmp_path / "o", plots=False)
    for row in report.stats.rows:  # 5 cm of noise on the measured object: not a start it takes
        if row["noise.X_o"] == 0.05:
            assert row["status"] == "refused" and "start_tolerance" in row["message"], row
        else:
            assert row["status"] == "completed"
    again = sweep(path, out=tmp_path / "o", plots=False)
    assert again.stats.n_cached == 8 and again.stats.n_executed == 0


def test_parquet_and_csv_round_trip_to_the_same_table(tmp_path: Path) -> None:
    report = sweep(_write(tmp_path), out=tmp_path / "o", plots=False)
    parquet = read_parquet(tmp_path / "o" / "runs.parquet")
    assert parquet.equals(rows_to_table(report.stats.rows, report.plan.axis_keys))
    csv = read_csv(tmp_path / "o" / "runs.csv", parquet.schema)
    assert csv.equals(parquet)
    cols = parquet.to_pydict()
    assert cols["index"] == list(range(8))
    assert parquet.column_names[:5] == [
        "index",
        "run_key",
        "seed",
        "controller",
        "estimates.initial_factor",
    ]
    assert parquet.schema.field("error.position.rms").type == "double"
    assert parquet.schema.field("n_samples").type == "int64"
    assert all(isinstance(v, float) for v in cols["error.position.rms"])


def test_an_interrupted_study_reruns_only_the_missing_runs(tmp_path: Path) -> None:
    plan = plan_study(_write(tmp_path))
    cache = RunCache(tmp_path / "cache")
    seen: list[int] = []

    def stop_after_three(row: dict[str, Any], client: Any) -> None:
        seen.append(int(row["index"]))
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(plan.runs, cache, on_row=stop_after_three)
    assert len(RunCache(tmp_path / "cache").keys()) == 3
    executed: list[int] = []
    stats = run_study(plan.runs, cache, on_row=lambda row, _: executed.append(row["index"]))
    assert stats.n_cached == 3 and stats.n_executed == 5
    assert sorted(executed) == sorted(set(range(8)) - set(seen))
    assert [r["index"] for r in stats.rows] == list(range(8))
    again = run_study(plan.runs, cache)
    assert again.n_cached == 8 and again.n_executed == 0
    assert _without_timing(rows_to_table(again.rows)).equals(
        _without_timing(rows_to_table(stats.rows))
    )


def test_the_cli_sweep_writes_the_study_and_list_shows_the_studies(tmp_path: Path) -> None:
    out = tmp_path / "o"
    code, text, err = _cli(
        "--quiet",
        "sweep",
        str(_write(tmp_path)),
        "--workers",
        "0",
        "--out",
        str(out),
        "--limit",
        "2",
        "--set",
        "scenario.duration=0.01",
        "--jobs",
        "2",
    )
    assert code == 0, err
    assert "2 runs (2 completed); 0 from the cache, 2 run on serial" in text
    assert "2 figures in" in text  # drawn by two forked processes
    assert {p.name for p in out.iterdir()} >= {
        "runs.parquet",
        "runs.csv",
        "study.resolved.toml",
        "cache",
        "figures",
    }
    assert read_parquet(out / "runs.parquet").to_pydict()["final_time"] == pytest.approx(
        [0.01, 0.01]
    )
    code, text, err = _cli("list")
    assert code == 0 and "Studies:" in text and "robustness_brahmi2013" in text
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    code, _, err = _cli(
        "sweep", str(_write(tmp_path)), "--workers", "0", "--out", str(tmp_path / "other")
    )
    assert code == 2 and "--out" in err and len(err.strip().splitlines()) == 1
    code, _, err = _cli("sweep", str(_write(tmp_path)), "--jobs", "0", "--out", str(out))
    assert code == 2 and "--jobs" in err and len(err.strip().splitlines()) == 1


def test_without_the_study_extra_sweep_says_what_to_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a)
    )
    code, _, err = _cli("sweep", str(_write(tmp_path)), "--workers", "0")
    assert code == 2 and "comanip[study]" in err and "pyarrow" in err


def test_light_commands_do_not_load_dask_or_pyarrow() -> None:
    script = (
        "import io, sys\nfrom comanip.cli import main\n"
        "for argv in (['--help'], ['list'], ['validate', 'brahmi2013']):\n"
        "    main(argv, stdout=io.StringIO(), stderr=io.StringIO())\n"
        "print(sorted(m for m in ('dask', 'distributed', 'pyarrow') if m in sys.modules))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    assert proc.stdout.strip() == "[]"


def test_the_builtin_study_parses_and_names_the_fault_keys() -> None:
    assert "robustness_brahmi2013" in builtin_studies()
    study, _, _ = load_study("robustness_brahmi2013")
    keys = [a.key for a in study.grid] + [a.key for a in study.random.axes if study.random]
    assert "sensors.delay" in keys and "mismatch.grasp_offset" in keys
    from comanip.scenario.model import Scenario

    if "sensors" not in Scenario.model_fields:
        pytest.skip("the fault keys (sensors, actuators, mismatch) are not merged yet")
    plan = expand_study(study, "robustness_brahmi2013", None)
    assert len(plan.runs) == 1000


# --------------------------------------------------------------------------- Dask
@pytest.mark.slow
@pytest.mark.parametrize("batch", [1, 3])
def test_serial_and_a_two_worker_local_cluster_give_identical_tables(
    tmp_path: Path, batch: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    from comanip.study import execute

    monkeypatch.setattr(execute, "batch_size", lambda n, w: batch)  # 8 runs: 3 + 3 + 2
    path = _write(tmp_path)
    serial = sweep(path, out=tmp_path / "serial", workers=0, plots=False)
    dask = sweep(path, out=tmp_path / "dask", workers=2, plots=False)
    assert serial.stats.backend == "serial" and dask.stats.backend == "local:2"
    assert dask.stats.n_executed == 8
    a = read_parquet(tmp_path / "serial" / "runs.parquet")
    b = read_parquet(tmp_path / "dask" / "runs.parquet")
    assert a.column_names == b.column_names
    assert _without_timing(a).equals(_without_timing(b))  # wall_time_s is the one difference


@pytest.mark.slow
def test_the_local_cluster_workers_run_without_the_profiler_and_with_rare_monitors(
    tmp_path: Path,
) -> None:
    import dask
    import distributed  # noqa: F401 (it adds its defaults to dask.config)

    from comanip.study.execute import QUIET_WORKERS

    keys = sorted(QUIET_WORKERS)
    seen: list[dict[str, Any]] = []

    def read_config(row: dict[str, Any], client: Any) -> None:
        if not seen:
            seen.extend(client.run(lambda: {k: dask.config.get(k) for k in keys}).values())

    here = {k: dask.config.get(k) for k in keys}
    assert here != QUIET_WORKERS  # Dask's defaults in this process
    plan = plan_study(_write(tmp_path))
    run_study(plan.runs[:2], RunCache(tmp_path / "cache"), workers=1, on_row=read_config)
    assert seen == [QUIET_WORKERS]  # what the worker process ran with
    assert {k: dask.config.get(k) for k in keys} == here  # this process's left as it was


@pytest.mark.slow
def test_a_second_study_on_the_machine_starts_without_a_port_warning() -> None:
    import socket
    import warnings

    from comanip.study.execute import _client

    with socket.socket() as held:  # another study's scheduler holding Dask's default port
        held.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            held.bind(("127.0.0.1", 8787))
            held.listen()
        except OSError:
            pass  # taken already: the same situation
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with _client(1, None) as (client, label):
                assert label == "local:1" and client.submit(sum, [1, 2]).result() == 3


def test_a_large_study_runs_a_few_runs_per_task() -> None:
    from comanip.study.execute import MAX_BATCH, batch_size

    assert batch_size(8, 2) == 1  # a small study: one run per task, every worker busy
    assert batch_size(1000, 2) == MAX_BATCH
    assert batch_size(100, 2) == 6  # 17 tasks, at least 8 per worker
    assert batch_size(0, 0) == 1


@pytest.mark.slow
def test_a_worker_killed_mid_study_loses_and_duplicates_no_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import distributed

    from comanip.study import execute

    monkeypatch.setattr(execute, "batch_size", lambda n, w: 2)  # a batch lost with its worker

    text = TINY.replace("duration = 0.02", "duration = 0.3").replace("count = 2", "count = 3")
    plan = plan_study(_write(tmp_path, text))  # 12 runs of ~1.5 s wall each
    killed: list[int] = []
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:

        def kill_one(row: dict[str, Any], client: Any) -> None:
            if killed:
                return
            pids = client.run(os.getpid)
            busy = client.processing()  # worker address -> keys it is running
            victim = next((a for a in pids if busy.get(a)), next(iter(pids)))
            killed.append(pids[victim])
            os.kill(pids[victim], signal.SIGKILL)

        stats = run_study(
            plan.runs,
            RunCache(tmp_path / "cache"),
            scheduler=cluster.scheduler_address,
            on_row=kill_one,
        )
    assert killed
    assert [r["index"] for r in stats.rows] == list(range(12))
    assert stats.n_executed == 12 and all(r["status"] == "completed" for r in stats.rows)
    assert len(RunCache(tmp_path / "cache").keys()) == 12


def test_the_format_reference_in_the_docs_is_current() -> None:
    from comanip.study.model import study_reference

    text = (Path(__file__).parents[1] / "docs" / "robustness.md").read_text(encoding="utf-8")
    body = text.split("<!-- study-reference:begin")[1].split("-->", 1)[1]
    body = body.split("<!-- study-reference:end -->")[0]
    assert body.strip() == study_reference().strip()


@pytest.mark.slow
def test_ctrl_c_stops_the_cli_sweep_with_130_and_a_rerun_does_only_the_rest(
    tmp_path: Path,
) -> None:
    import time

    # 64 runs of 2 s: the study must outlast the client's first batch of rows (FLUSH_INTERVAL_S)
    # by far, or on a quiet machine it ends before the interrupt (16 runs of 0.5 s did: exit 0).
    text = TINY.replace("duration = 0.02", "duration = 2.0").replace("count = 2", "count = 16")
    path = _write(tmp_path, text)
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "comanip", "--quiet", "sweep", str(path), "--workers", "0"]
    proc = subprocess.Popen([*cmd, "--out", str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120.0
    while len(RunCache(out / "cache").keys()) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["comanip: interrupted by SIGINT"]
    done = len(RunCache(out / "cache").keys())
    assert 2 <= done < 64
    plan = plan_study(path)
    stats = run_study(plan.runs, RunCache(out / "cache"))
    assert stats.n_cached == done and stats.n_executed == 64 - done
