"""The fused compiled loop (comanip.fused_loop) against the Python loop of comanip.sim on the same
compiled plant and controller: every recorded array, statuses, failures, prefixes, and which
loop a run takes."""

from __future__ import annotations

import dataclasses
import signal
from typing import Any

import numpy as np
import pytest

from comanip.fused_loop import desired_grid, flush_stale_cache
from comanip.scenario import load_scenario, with_controller
from comanip.scenario.build import build
from comanip.scenario.run import run_on_plant
from comanip.sim import StopRequest
from comanip.status import RunStatus


def _built(controller: str, duration: float, *extra: str) -> Any:
    """brahmi2013 on the compiled plant with ``controller`` (as ``comanip compare`` sets it)."""
    overrides = [f"scenario.duration={duration}", "plant.engine=compiled", *extra]
    scenario, _ = with_controller(load_scenario("brahmi2013", overrides), controller)
    return build(scenario)


def _arrays(result: Any) -> dict[str, np.ndarray]:
    """Every array a SimResult holds (fields, tuples of arrays, extras)."""
    out: dict[str, np.ndarray] = {}
    for field in dataclasses.fields(result):
        value = getattr(result, field.name)
        if isinstance(value, np.ndarray):
            out[field.name] = value
        elif isinstance(value, tuple) and value and isinstance(value[0], np.ndarray):
            out.update({f"{field.name}[{i}]": v for i, v in enumerate(value)})
    out.update({f"extras.{k}": v for k, v in result.extras.items()})
    return out


def _assert_same_arrays(fast: Any, slow: Any, rows: int | None = None) -> None:
    """Bit-identical arrays (NaN where NaN); ``rows`` compares the first rows of time series."""
    a, b = _arrays(fast), _arrays(slow)
    assert set(a) == set(b)
    for name in a:
        x, y = a[name], b[name]
        if rows is not None and x.ndim and x.shape[0] != y.shape[0]:
            n = min(rows, x.shape[0], y.shape[0])
            x, y = x[:n], y[:n]
        assert x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)


def _run(built: Any, fused: bool, stop: StopRequest | None = None) -> Any:
    return run_on_plant(built, built.plant, built.initial_state, fused=fused, stop=stop)


def test_desired_grid_is_the_trajectorys_own_evaluation_bit_for_bit() -> None:
    built = _built("paper", 12.0)
    # the plant's clock over 12 s, past the ramp's end (10 s) and from before its start
    t = np.concatenate([[-0.5, 0.0], np.add.accumulate(np.full(12_001, 1e-3)), [10.0, 11.0]])
    X, V, A = desired_grid(built.trajectory, t)
    for j, tj in enumerate(t):
        Xe, Ve, Ae = built.trajectory.evaluate(float(tj))
        np.testing.assert_array_equal(X[j], Xe)
        np.testing.assert_array_equal(V[j], Ve)
        np.testing.assert_array_equal(A[j], Ae)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["paper", "zhu", "fixed", "oracle"])
def test_fused_loop_records_exactly_what_the_python_loop_records(controller: str) -> None:
    built = _built(controller, 1.0, "scenario.record_every=3")
    fast, slow = _run(built, True), _run(built, False)
    assert fast.meta["loop"] == "compiled", fast.meta["loop_reason"]
    assert slow.meta["loop"] == "python"
    assert fast.success and slow.success
    assert fast.t.shape == (335,)  # rows 0, 3, ..., 999 and the last step
    _assert_same_arrays(fast, slow)


def test_the_pd_baseline_takes_the_python_loop_and_says_why() -> None:
    result = _run(_built("pd", 0.02), True)
    assert result.success
    assert result.meta["loop"] == "python"
    assert "compiled step" in result.meta["loop_reason"]


@pytest.mark.parametrize(
    ("extra", "reason"),
    [
        (("noise.q=1e-4",), "sensor noise"),
        (("plant.engine=pinocchio",), "not compiled"),
    ],
)
def test_runs_the_fused_loop_cannot_take_run_in_python(extra: tuple[str, ...], reason: str) -> None:
    result = _run(_built("paper", 0.02, *extra), True)
    assert result.success
    assert result.meta["loop"] == "python"
    assert reason in result.meta["loop_reason"]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("guard", "quantity"),
    [("guards.max_abs=10.5", "tau["), ("guards.max_grasp_residual=1.5e-15", "grasp_residual[")],
)
def test_a_guard_trip_is_the_python_loops_failure(guard: str, quantity: str) -> None:
    built = _built("paper", 0.5, guard)
    fast, slow = _run(built, True), _run(built, False)
    assert fast.meta["loop"] == "compiled"
    assert not fast.success and not slow.success
    assert fast.meta["outcome"] == slow.meta["outcome"]
    assert fast.meta["outcome"]["status"] == RunStatus.DIVERGED.value
    assert fast.meta["outcome"]["quantity"].startswith(quantity)
    assert 1 < fast.meta["outcome"]["step"] < 500  # a trip mid-run, not at the start
    assert fast.message == slow.message
    _assert_same_arrays(fast, slow)


@pytest.mark.slow
def test_a_controller_singularity_mid_run_is_the_python_loops_failure() -> None:
    # the task Jacobians' condition number grows from 6.0 at the start: the step where it
    # passes 6.001 fails in the controller kernel, whose estimates must come back untouched
    built = _built("paper", 0.3, "controller.max_condition=6.001")
    fast, slow = _run(built, True), _run(built, False)
    assert fast.meta["loop"] == "compiled"
    assert fast.meta["outcome"]["status"] == RunStatus.CONTROLLER_SINGULAR.value
    assert fast.meta["outcome"] == slow.meta["outcome"]
    assert 1 < fast.meta["outcome"]["step"] < 300
    _assert_same_arrays(fast, slow)


class _StopAfter(StopRequest):
    """A stop request that arrives once ``polls`` polls have seen none."""

    def __init__(self, polls: int) -> None:
        super().__init__()
        self._polls = polls

    @property  # type: ignore[override]
    def signal(self) -> int | None:
        self._polls -= 1
        return int(signal.SIGINT) if self._polls < 0 else None

    @signal.setter
    def signal(self, value: int | None) -> None:
        pass


@pytest.mark.slow
def test_an_interrupted_fused_run_keeps_its_prefix() -> None:
    built = _built("paper", 0.5)
    full = _run(built, True)
    stopped = _run(built, True, stop=_StopAfter(1))
    assert stopped.meta["loop"] == "compiled"
    assert stopped.meta["outcome"]["status"] == RunStatus.INTERRUPTED.value
    n = stopped.t.shape[0]
    assert 1 < n < full.t.shape[0]
    step = stopped.meta["outcome"]["step"]
    assert stopped.t[-1] == full.t[step]
    # the prefix is the full run's (the stopping sample: its state, no command)
    _assert_same_arrays(
        dataclasses.replace(stopped, extras={}), dataclasses.replace(full, extras={}), rows=n - 1
    )
    np.testing.assert_array_equal(stopped.X_o[-1], full.X_o[step])
    assert np.all(np.isnan(stopped.tau[0][-1]))


class _FakeCache:
    def __init__(self, path: str) -> None:
        self._cache_path = path
        self.flushes = 0

    def flush(self) -> None:
        self.flushes += 1


class _FakeKernel:
    def __init__(self, path: str) -> None:
        self._cache = _FakeCache(path)


def test_a_cache_compiled_with_other_kernel_files_is_flushed(tmp_path: Any) -> None:
    kernel = _FakeKernel(str(tmp_path))
    assert flush_stale_cache(kernel)  # no stamp yet: flushed, stamped
    assert kernel._cache.flushes == 1
    assert not flush_stale_cache(kernel)  # the same kernel files: kept
    (tmp_path / "fused_loop.fused_segment.deps").write_text("an older hash")
    assert flush_stale_cache(kernel)  # a kernel file changed: flushed again
    assert kernel._cache.flushes == 2
