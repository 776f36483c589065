"""Closed-loop tests of the controllers on the plant (acceptance 3 and 4).

The loop is the reference scenario of DESIGN §6: the controller at 1 ms with a zero-order hold,
the plant integrated by RK4 at 1 ms, the robots assembled on the object at rest on the desired
start (exact initial conditions). Two robots (DESIGN §6) and three (grasps at 0, 2π/3, 4π/3 on a
circle of radius 0.5). Quick runs cover 0.5 s; the 12 s runs of the reference scenario are marked
slow. All run on the compiled plant, the same truth model as the Pinocchio plant
(tests/test_compiled_plant.py: equal to it to 1e-9 over 1 s, and `comanip compare` on both
engines): what these tests check is the controllers' behaviour (tracking, bounds, adaptation,
power flows), not the plant, at an eighth of the Pinocchio plant's cost per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
import pytest

from comanip.compiled import CompiledPlant
from comanip.control import PaperVDC, ZhuVDC, make_controller
from comanip.payload import Payload, brahmi2013_payload, circular_grasps
from comanip.plant import Plant
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import assemble, li_ge_wang_2008
from comanip.trajectories import brahmi2013_trajectory

X0 = np.array([1.0, 1.1, 1.0, 0.0])
DT = 1e-3


@dataclass
class Run:
    """What a closed-loop run recorded."""

    errors: np.ndarray  # (steps, 4): X_d - X_o after each plant step
    taus: list[tuple[np.ndarray, ...]] = field(default_factory=list)
    theta_in_bounds: bool = True
    theta_first: np.ndarray | None = None
    theta_last: np.ndarray | None = None
    power_flows: list[tuple[np.ndarray, ...]] = field(default_factory=list)
    grasp_residual: float = 0.0


def system(n_robots: int) -> tuple[tuple[Any, ...], Payload, tuple[np.ndarray, ...]]:
    robots = tuple(li_ge_wang_2008(name=f"robot{i}") for i in range(n_robots))
    if n_robots == 2:
        payload = brahmi2013_payload()
        q = (
            np.array([-0.5, 0.1, np.pi / 2, -np.pi / 2, 0.0]),
            np.array([2.5, 0.1, np.pi / 2, np.pi / 2, 0.0]),
        )
        np.testing.assert_allclose(
            np.array(assemble(robots, payload, X0, [np.pi / 2] * 2)), q, atol=1e-12
        )
    else:
        payload = Payload(
            RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), circular_grasps(n_robots, 0.5), 4
        )
        q = assemble(robots, payload, X0, [np.pi / 2] * n_robots)
    return robots, payload, q


@cache
def run(
    n_robots: int,
    name: str,
    duration: float,
    options: tuple[tuple[str, Any], ...] = (),
    engine: str = "compiled",
) -> Run:
    robots, payload, q = system(n_robots)
    plant = Plant(robots, payload) if engine == "pinocchio" else CompiledPlant(robots, payload)
    traj = brahmi2013_trajectory()
    c = make_controller(name, robots, payload, traj, dict(options))
    state = plant.initial_state(q, X0)
    c.reset(plant.measure(state))
    n = round(duration / DT)
    out = Run(errors=np.empty((n, 4)))
    for k in range(n):
        t = k * DT
        cmd = c.step(t, plant.measure(state))
        if isinstance(c, PaperVDC | ZhuVDC):
            theta = c.theta_hat
            out.theta_in_bounds &= c.bounds.contains(theta.ravel())
            if k == 0:
                out.theta_first = theta
            if k % 97 == 5:
                out.power_flows.append(c.diagnostics().power_flows)
        out.taus.append(cmd.tau)
        state = plant.step(state, cmd.tau, DT)
        X_d = traj.evaluate(state.t)[0]
        out.errors[k] = X_d - state.X_o
        out.grasp_residual = max(
            out.grasp_residual, float(np.max(np.abs(plant.grasp_residual(state))))
        )
    if isinstance(c, PaperVDC | ZhuVDC):
        out.theta_last = c.theta_hat
    return out


@pytest.mark.parametrize("n_robots", [2, 3])
def test_paper_quick_estimates_in_bounds_and_tracking(n_robots: int) -> None:
    r = run(n_robots, "paper", 0.5)
    assert r.theta_in_bounds
    assert r.theta_first is not None and r.theta_last is not None
    # adaptation is active: the object mass (gravity-loaded) moves from 0.5 towards 1 kg
    assert r.theta_last[0, 0] > r.theta_first[0, 0] + 0.1
    assert np.max(np.abs(r.errors)) < 3e-4
    assert r.grasp_residual < 1e-9


@pytest.mark.parametrize("n_robots", [2, 3])
def test_oracle_quick_tracks_below_1e_6(n_robots: int) -> None:
    r = run(n_robots, "oracle", 0.5)
    assert np.max(np.abs(r.errors)) < 1e-6
    np.testing.assert_array_equal(r.theta_first, r.theta_last)  # no adaptation


@pytest.mark.parametrize("n_robots", [2, 3])
def test_rho_zero_equals_fixed(n_robots: int) -> None:
    a = run(n_robots, "paper", 0.5, (("rho", 0.0),))
    b = run(n_robots, "fixed", 0.5)
    assert len(a.taus) == len(b.taus)
    for ta, tb in zip(a.taus, b.taus, strict=True):
        for x, y in zip(ta, tb, strict=True):
            np.testing.assert_array_equal(x, y)
    # and adaptation does change the command (so the comparison could fail)
    c = run(n_robots, "paper", 0.5)
    assert (
        max(float(np.max(np.abs(x - y))) for x, y in zip(c.taus[-1], b.taus[-1], strict=True))
        > 1e-3
    )


@pytest.mark.parametrize("n_robots", [2, 3])
@pytest.mark.parametrize("name", ["zhu", "pd"])
def test_zhu_and_pd_quick_track(n_robots: int, name: str) -> None:
    r = run(n_robots, name, 0.5)
    assert r.theta_in_bounds
    assert np.all(np.isfinite(r.errors))
    assert np.max(np.abs(r.errors)) < 3e-4


@pytest.mark.parametrize("n_robots", [2, 3])
def test_closed_loop_power_flows(n_robots: int) -> None:
    """The run-time power flows (actual cut forces reconstructed by the model-based observer)
    balance at the wheel and joint cuts to rounding, and at the grasp up to the constraint
    residual of the plant's integration."""
    r = run(n_robots, "paper", 0.5)
    assert len(r.power_flows) >= 5
    for flows in r.power_flows:
        assert len(flows) == n_robots
        for p in flows:
            assert p.shape == (4, 2)
            scale = float(np.max(np.abs(p))) + 1e-12
            np.testing.assert_allclose(p[:3, 0], p[:3, 1], rtol=0, atol=1e-12 * scale)
            np.testing.assert_allclose(p[3, 0], p[3, 1], rtol=0, atol=1e-9 * scale)


# --------------------------------------------------------------------------------------------
# the reference scenario, 12 s
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_reference_12s_paper_adapts_and_beats_fixed() -> None:
    """DESIGN §6: every controller tracks at the 1e-4 m scale; adaptation's benefit shows in z
    and in the final-2-s error (about 1e-7 m against 1e-4 m for fixed estimates)."""
    paper = run(2, "paper", 12.0)
    fixed = run(2, "fixed", 12.0)
    assert paper.theta_in_bounds
    assert np.max(np.abs(paper.errors)) < 3e-4
    assert np.max(np.abs(fixed.errors)) < 3e-4
    rms_final = lambda r: np.sqrt(np.mean(r.errors[-2000:] ** 2, axis=0))  # noqa: E731
    p, f = rms_final(paper), rms_final(fixed)
    assert np.max(p) < 1e-6
    assert f[2] > 1e-5  # z: the unadapted weight error leaves a steady offset
    assert f[2] > 100 * p[2]


@pytest.mark.slow
def test_reference_12s_oracle_below_1e_6() -> None:
    r = run(2, "oracle", 12.0)
    assert np.max(np.abs(r.errors)) < 1e-6
