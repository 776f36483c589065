"""The measurement contract of the built-in controllers (issue 14, acceptance item 4): a start
that does not fit the grasp geometry is refused at ``reset``, a step at another interval than the
period is refused (or integrated over, when told), and the trajectory can be replaced on a
running controller (hold, then go)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from comanip.errors import ConfigError
from comanip.scenario import build, load_scenario, with_controller
from comanip.signals import Measurement
from comanip.trajectories import Hold, QuinticSinusoid, Shifted

CONTROLLERS = ["paper", "zhu", "fixed", "oracle", "pd"]


@pytest.fixture(scope="module")
def built():
    return build(load_scenario("brahmi2013"))


def start(built) -> Measurement:
    return built.plant.measure(built.initial_state)


def controller(built, name: str):
    """A fresh controller of kind ``name`` for the reference scenario."""
    sc, _ = with_controller(built.scenario, name)
    return build(sc).make_controller()


@pytest.mark.parametrize("name", CONTROLLERS)
def test_reset_accepts_the_assembled_start(built, name):
    controller(built, name).reset(start(built))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_reset_refuses_robots_in_the_wrong_order(built, name):
    m = start(built)
    swapped = dataclasses.replace(m, q=m.q[::-1], zeta=m.zeta[::-1])
    # Robot 0 (robot1) then stands where robot 2 holds the object: 1 m from its own grasp.
    with pytest.raises(ConfigError, match=r"robot 0 \('robot1'\).* 1 m .*grasp 1 \(robots in"):
        controller(built, name).reset(swapped)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_reset_refuses_a_start_1_cm_off(built, name):
    m = start(built)
    q = list(m.q)
    q[1] = q[1] + np.array([0.01, 0.0, 0.0, 0.0, 0.0])  # robot2's platform 1 cm along x
    with pytest.raises(ConfigError, match=r"robot 1 \('robot2'\): its grasp frame is 0\.01 m"):
        controller(built, name).reset(dataclasses.replace(m, q=tuple(q)))


def test_start_tolerance_is_an_option(built):
    m = start(built)
    q = list(m.q)
    q[1] = q[1] + np.array([0.01, 0.0, 0.0, 0.0, 0.0])
    c = controller(built, "paper")
    c.start_tolerance = 0.02
    c.reset(dataclasses.replace(m, q=tuple(q)))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_step_refuses_two_periods(built, name):
    c = controller(built, name)
    m = start(built)
    c.reset(m)
    T = c.period
    c.step(0.0, m)
    c.step(T, dataclasses.replace(m, t=T))
    with pytest.raises(ConfigError, match=r"0\.002 s after the previous step.*period is 0\.001"):
        c.step(3 * T, dataclasses.replace(m, t=3 * T))
    c.step(2 * T, dataclasses.replace(m, t=2 * T))  # the refused step changed nothing


def test_adapt_time_step_integrates_over_the_actual_interval(built):
    """With ``adapt_time_step`` the estimates move twice as far over two periods as over one
    (inside the bounds the projected law is linear in the interval)."""
    m = start(built)
    moved = dataclasses.replace(m, V_o=np.array([0.01, -0.02, 0.01, 0.0]))
    used = {}
    for n_periods in (1, 2):
        c = controller(built, "paper")
        c.adapt_time_step = True
        c.reset(m)
        T = c.period
        c.step(0.0, moved)
        c.step(n_periods * T, dataclasses.replace(moved, t=n_periods * T))
        used[n_periods] = c.diagnostics().theta_hat_object
    first = controller(built, "paper")
    first.reset(m)
    first.step(0.0, moved)
    theta_start = first.diagnostics().theta_hat_object
    step_1 = used[1] - theta_start
    step_2 = used[2] - theta_start
    assert np.max(np.abs(step_1)) > 1e-9  # it does adapt
    np.testing.assert_allclose(step_2, 2.0 * step_1, rtol=1e-9, atol=1e-15)


def test_hold_then_go(built):
    """A controller holding the start pose on the Pinocchio plant, then told to go: it follows
    the new trajectory from the moment it is set (the oracle, whose hold is exact)."""
    c = controller(built, "oracle")
    X0 = built.initial_state.X_o
    c.set_trajectory(Hold(np.array(X0)))
    plant, state = built.plant, built.initial_state
    c.reset(plant.measure(state))
    T = c.period
    go = 0.05
    end = np.array(X0) + np.array([0.0, 0.05, 0.02, 0.0])
    moving = Shifted(QuinticSinusoid(np.array(X0), end, 0.5, 0.0, 0, 1.0), go)
    for k in range(301):
        t = k * T
        if k == round(go / T):
            assert np.max(np.abs(state.X_o - X0)) <= 1e-7  # held
            c.set_trajectory(moving)
        cmd = c.step(t, plant.measure(state))
        state = plant.step(state, cmd.tau, T)
    X_d, V_d, _ = moving.evaluate(state.t)
    assert V_d[1] > 0.05  # going
    assert state.X_o[1] - X0[1] > 0.01
    assert np.max(np.abs(state.X_o - X_d)) <= 1e-4


def test_set_trajectory_refuses_a_wrong_dimension(built):
    c = controller(built, "paper")
    with pytest.raises(ConfigError, match="set_trajectory"):
        c.set_trajectory(Hold(np.zeros(3)))
    with pytest.raises(ConfigError, match="set_trajectory"):
        c.set_trajectory(object())  # type: ignore[arg-type]


@pytest.mark.parametrize("name", CONTROLLERS)
def test_heading_may_wrap(built, name):
    """The Measurement contract: a heading 2π off gives the same command."""
    m = start(built)
    m = dataclasses.replace(m, V_o=np.array([0.01, -0.02, 0.01, 0.03]))
    wrapped = dataclasses.replace(m, q=tuple(qi + np.array([0, 0, 2 * np.pi, 0, 0]) for qi in m.q))
    a, b = controller(built, name), controller(built, name)
    a.reset(m)
    b.reset(wrapped)
    for x, y in zip(a.step(0.0, m).tau, b.step(0.0, wrapped).tau, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9)
