"""Tests of comanip.adaptation: the projected adaptation law of DESIGN §2 (Zhu's P-function).

Continuous time: dθ̂_i/dt = ρ_i κ_i s_i with κ_i = 0 exactly when
(θ̂_i <= lower_i and s_i <= 0) or (θ̂_i >= upper_i and s_i >= 0). Discrete time: the saturated
integrator θ̂ ← clip(θ̂ + Δt ρ s, lower, upper).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comanip.adaptation import (
    ParameterBounds,
    parameter_bounds,
    projected_rate,
    projected_step,
)
from comanip.errors import ConfigError, DimensionError

N_CASES = 200


def random_bounds(rng: np.random.Generator, n: int) -> ParameterBounds:
    lower = rng.uniform(-5.0, 5.0, size=n)
    return ParameterBounds(lower, lower + rng.uniform(0.1, 5.0, size=n))


# --------------------------------------------------------------------------------------------
# parameter_bounds / ParameterBounds
# --------------------------------------------------------------------------------------------


def test_parameter_bounds_formula_and_containment() -> None:
    """[min(0.1θ, 3θ) - 0.05, max(0.1θ, 3θ) + 0.05] for negative, zero and positive entries."""
    rng = np.random.default_rng(200)
    for _ in range(N_CASES):
        th = rng.normal(scale=3.0, size=13)
        th[rng.integers(0, 13, size=3)] = 0.0
        th[0] = -abs(th[0]) - 0.1  # at least one negative and one positive entry
        th[1] = abs(th[1]) + 0.1
        b = parameter_bounds(th)
        np.testing.assert_array_equal(b.lower, np.minimum(0.1 * th, 3.0 * th) - 0.05)
        np.testing.assert_array_equal(b.upper, np.maximum(0.1 * th, 3.0 * th) + 0.05)
        assert b.contains(th)
        assert np.all(b.lower < th)
        assert np.all(th < b.upper)


def test_parameter_bounds_by_sign() -> None:
    b = parameter_bounds(np.array([-2.0, 0.0, 2.0]))
    np.testing.assert_allclose(b.lower, [-6.05, -0.05, 0.15])
    np.testing.assert_allclose(b.upper, [-0.15, 0.05, 6.05])
    # Positive entries keep a positive lower bound (masses stay positive) ...
    assert b.lower[2] > 0.0
    # ... negative ones a negative upper bound.
    assert b.upper[0] < 0.0


def test_parameter_bounds_custom_factors() -> None:
    rng = np.random.default_rng(201)
    for _ in range(N_CASES):
        th = rng.normal(size=7)
        lo_f, hi_f, margin = rng.uniform(0.0, 1.0), rng.uniform(1.0, 10.0), rng.uniform(0, 1)
        b = parameter_bounds(th, low_factor=lo_f, high_factor=hi_f, margin=margin)
        np.testing.assert_array_equal(b.lower, np.minimum(lo_f * th, hi_f * th) - margin)
        np.testing.assert_array_equal(b.upper, np.maximum(lo_f * th, hi_f * th) + margin)
        assert b.contains(th)
    # Zero margin and factors (1, 1): the bounds collapse onto θ, which is still contained.
    th = rng.normal(size=5)
    b = parameter_bounds(th, low_factor=1.0, high_factor=1.0, margin=0.0)
    np.testing.assert_array_equal(b.lower, th)
    np.testing.assert_array_equal(b.upper, th)
    assert b.contains(th)


def test_bounds_contains() -> None:
    b = ParameterBounds(np.array([-1.0, 0.0]), np.array([1.0, 2.0]))
    assert b.contains([-1.0, 2.0])  # inclusive
    assert not b.contains([-1.0 - 1e-12, 1.0])
    assert not b.contains([0.0, 2.0 + 1e-12])
    assert not b.contains([np.nan, 1.0])


def test_bounds_are_read_only() -> None:
    b = parameter_bounds(np.ones(3))
    with pytest.raises(ValueError, match="read-only"):
        b.lower[0] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        b.upper[0] = 0.0


@pytest.mark.parametrize(
    ("kwargs", "exc", "pattern"),
    [
        ({"nominal": np.ones((2, 3))}, DimensionError, "nominal"),
        ({"nominal": np.array(1.0)}, DimensionError, "nominal"),
        ({"nominal": np.array([1.0, np.nan])}, ConfigError, "nominal"),
        ({"nominal": np.array([1.0, np.inf])}, ConfigError, "nominal"),
        ({"low_factor": -0.1}, ConfigError, "low_factor"),
        ({"low_factor": 1.5}, ConfigError, "low_factor"),
        ({"low_factor": np.nan}, ConfigError, "low_factor"),
        ({"high_factor": 0.5}, ConfigError, "high_factor"),
        ({"high_factor": np.nan}, ConfigError, "high_factor"),
        ({"margin": -0.01}, ConfigError, "margin"),
        ({"margin": np.nan}, ConfigError, "margin"),
    ],
)
def test_parameter_bounds_invalid_arguments(
    kwargs: dict[str, object], exc: type[Exception], pattern: str
) -> None:
    args: dict[str, object] = {"nominal": np.ones(3)}
    args.update(kwargs)
    with pytest.raises(exc, match=pattern) as info:
        parameter_bounds(**args)  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError)


def test_parameter_bounds_class_validation() -> None:
    with pytest.raises(ConfigError, match=r"lower\[1\] = 3 exceeds upper\[1\] = 2"):
        ParameterBounds(np.array([0.0, 3.0]), np.array([1.0, 2.0]))
    with pytest.raises(ConfigError, match="NaN"):
        ParameterBounds(np.array([0.0, np.nan]), np.array([1.0, 2.0]))
    with pytest.raises(DimensionError, match="lower and upper"):
        ParameterBounds(np.zeros(2), np.ones(3))
    with pytest.raises(DimensionError, match="lower and upper"):
        ParameterBounds(np.zeros((2, 2)), np.ones((2, 2)))
    # Infinite bounds are allowed (unbounded parameters).
    b = ParameterBounds(np.array([-np.inf]), np.array([np.inf]))
    assert b.contains([1e300])


# --------------------------------------------------------------------------------------------
# projected_rate
# --------------------------------------------------------------------------------------------


def test_projected_rate_frozen_cases() -> None:
    """κ = 0 exactly in the frozen cases of DESIGN §2, ρ s otherwise (entry by entry)."""
    lo, hi = -1.0, 2.0
    #              θ̂      s      frozen
    cases = [
        (lo, -3.0, True),  # on the lower bound, pushing out
        (lo, 0.0, True),  # on the lower bound, s = 0
        (lo, 3.0, False),  # on the lower bound, pulling in
        (lo - 0.5, -3.0, True),  # below the lower bound, pushing further out
        (lo - 0.5, 3.0, False),  # below, pulling back in
        (hi, 3.0, True),  # on the upper bound, pushing out
        (hi, 0.0, True),
        (hi, -3.0, False),
        (hi + 0.5, 3.0, True),
        (hi + 0.5, -3.0, False),
        (0.5, 3.0, False),  # strictly inside: never frozen
        (0.5, -3.0, False),
        (0.5, 0.0, False),  # (rate ρ·0 = 0 anyway)
    ]
    n = len(cases)
    th = np.array([c[0] for c in cases])
    s = np.array([c[1] for c in cases])
    frozen = np.array([c[2] for c in cases])
    rho = np.linspace(0.5, 7.0, n)
    b = ParameterBounds(np.full(n, lo), np.full(n, hi))
    rate = projected_rate(th, s, rho, b)
    np.testing.assert_array_equal(rate[frozen], 0.0)
    np.testing.assert_array_equal(rate[~frozen], (rho * s)[~frozen])
    # Scalar ρ.
    np.testing.assert_array_equal(projected_rate(th, s, 10.0, b), np.where(frozen, 0.0, 10.0 * s))


def test_projected_rate_random() -> None:
    rng = np.random.default_rng(202)
    for _ in range(N_CASES):
        n = 13
        b = random_bounds(rng, n)
        # Mix of interior, on-bound and out-of-bound estimates.
        u = rng.uniform(-0.2, 1.2, size=n)
        th = b.lower + u * (b.upper - b.lower)
        pick = rng.integers(0, 3, size=n)
        th = np.where(pick == 1, b.lower, np.where(pick == 2, b.upper, th))
        s = rng.normal(size=n)
        s[rng.integers(0, n)] = 0.0
        rho = rng.uniform(0.1, 20.0, size=n)
        frozen = ((th <= b.lower) & (s <= 0)) | ((th >= b.upper) & (s >= 0))
        rate = projected_rate(th, s, rho, b)
        for i in range(n):
            if frozen[i]:
                assert rate[i] == 0.0
            else:
                assert rate[i] == rho[i] * s[i]


# --------------------------------------------------------------------------------------------
# projected_step
# --------------------------------------------------------------------------------------------


def test_projected_step_equals_plain_law_inside() -> None:
    rng = np.random.default_rng(203)
    for _ in range(N_CASES):
        n = 13
        b = random_bounds(rng, n)
        th = b.lower + rng.uniform(0.3, 0.7, size=n) * (b.upper - b.lower)
        s = rng.normal(size=n)
        rho = rng.uniform(0.1, 10.0, size=n)
        dt = 1e-3
        plain = th + dt * rho * s
        assert np.all((plain > b.lower) & (plain < b.upper))
        np.testing.assert_array_equal(projected_step(th, s, rho, b, dt), plain)
        # ... which is the Euler step of the continuous rate (up to the order of the products).
        np.testing.assert_allclose(
            plain, th + dt * projected_rate(th, s, rho, b), rtol=1e-15, atol=1e-15
        )


def test_projected_step_saturates() -> None:
    b = ParameterBounds(np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0]))
    th = np.array([0.1, 0.9, 0.5])
    s = np.array([-100.0, 100.0, 0.1])
    out = projected_step(th, s, 1.0, b, 0.01)
    np.testing.assert_array_equal(out, [0.0, 1.0, 0.501])
    # On the bound and pushing out: stays there (the rate is frozen).
    np.testing.assert_array_equal(projected_step(out, s, 1.0, b, 0.01), [0.0, 1.0, 0.502])


@settings(max_examples=200, deadline=None)
@given(
    data=st.data(),
    n=st.integers(min_value=1, max_value=13),
    n_steps=st.integers(min_value=1, max_value=300),
    dt=st.floats(min_value=1e-6, max_value=10.0),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
)
def test_projection_never_leaves_the_bounds(
    data: st.DataObject, n: int, n_steps: int, dt: float, seed: int
) -> None:
    finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
    lower = np.array(data.draw(st.lists(finite, min_size=n, max_size=n), label="lower"))
    width = np.array(
        data.draw(
            st.lists(st.floats(min_value=0.0, max_value=1e6), min_size=n, max_size=n),
            label="width",
        )
    )
    b = ParameterBounds(lower, lower + width)
    frac = np.array(
        data.draw(
            st.lists(st.floats(min_value=0.0, max_value=1.0), min_size=n, max_size=n),
            label="frac",
        )
    )
    th = np.clip(b.lower + frac * (b.upper - b.lower), b.lower, b.upper)
    assert b.contains(th)
    rho = data.draw(st.floats(min_value=0.0, max_value=1e4), label="rho")
    rng = np.random.default_rng(seed)
    scale = data.draw(st.floats(min_value=1e-6, max_value=1e6), label="s scale")
    for _ in range(n_steps):
        s = rng.normal(scale=scale, size=n)
        new = projected_step(th, s, rho, b, dt)
        assert b.contains(new)
        # The step moves each entry in the direction of ρ s (or not at all), never past it.
        delta = new - th
        assert np.all(delta * s >= 0.0)
        rounding = 2.0 * np.spacing(np.abs(th) + np.abs(new))
        assert np.all(np.abs(delta) <= np.abs(dt * rho * s) * (1 + 1e-12) + rounding)
        th = new


@settings(max_examples=100, deadline=None)
@given(
    th_s=st.lists(
        st.tuples(
            st.floats(min_value=-10.0, max_value=10.0),
            st.floats(min_value=-1e3, max_value=1e3),
        ),
        min_size=1,
        max_size=13,
    ),
    rho=st.floats(min_value=0.0, max_value=100.0),
)
def test_projected_rate_property(th_s: list[tuple[float, float]], rho: float) -> None:
    """The rate is 0 exactly in the frozen cases and ρ s otherwise, for any θ̂ (even outside)."""
    th = np.array([p[0] for p in th_s])
    s = np.array([p[1] for p in th_s])
    b = ParameterBounds(np.full(th.size, -1.0), np.full(th.size, 1.0))
    rate = projected_rate(th, s, rho, b)
    frozen = ((th <= -1.0) & (s <= 0.0)) | ((th >= 1.0) & (s >= 0.0))
    np.testing.assert_array_equal(rate, np.where(frozen, 0.0, rho * s))


def test_long_sequence_with_adversarial_push_stays_on_bounds() -> None:
    """A long run of large steps pushing outward ends exactly on the bounds, not beyond."""
    rng = np.random.default_rng(204)
    for _ in range(100):
        b = random_bounds(rng, 13)
        th = 0.5 * (b.lower + b.upper)
        direction = rng.choice([-1.0, 1.0], size=13)
        for _ in range(50):
            th = projected_step(th, direction * rng.uniform(1.0, 1e3, size=13), 10.0, b, 0.1)
            assert b.contains(th)
        np.testing.assert_array_equal(th, np.where(direction > 0, b.upper, b.lower))


# --------------------------------------------------------------------------------------------
# invalid arguments
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.0, -1e-3, np.nan, np.inf])
def test_projected_step_rejects_bad_dt(dt: float) -> None:
    b = parameter_bounds(np.ones(3))
    with pytest.raises(ConfigError, match="dt must be finite and > 0"):
        projected_step(np.ones(3), np.zeros(3), 1.0, b, dt)


@pytest.mark.parametrize("func", ["rate", "step"])
@pytest.mark.parametrize(
    ("theta_hat", "s", "rho", "name"),
    [
        (np.ones(4), np.zeros(3), 1.0, "theta_hat"),
        (np.ones((3, 1)), np.zeros(3), 1.0, "theta_hat"),
        (np.ones(3), np.zeros(2), 1.0, "s"),
        (np.ones(3), np.zeros((1, 3)), 1.0, "s"),
        (np.ones(3), np.zeros(3), np.ones(2), "rho"),
        (np.ones(3), np.zeros(3), np.ones((3, 3)), "rho"),
    ],
)
def test_shape_errors_name_the_argument(
    func: str, theta_hat: np.ndarray, s: np.ndarray, rho: object, name: str
) -> None:
    b = parameter_bounds(np.ones(3))
    with pytest.raises(DimensionError, match=rf"^{name} must") as info:
        if func == "rate":
            projected_rate(theta_hat, s, rho, b)  # type: ignore[arg-type]
        else:
            projected_step(theta_hat, s, rho, b, 1e-3)  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError)


# --------------------------------------------------------------------------------------------
# Former module gaps (reported and fixed): keep them fixed
# --------------------------------------------------------------------------------------------


def test_negative_rho_is_rejected() -> None:
    b = parameter_bounds(np.ones(2))
    with pytest.raises(ValueError, match="rho"):
        projected_rate(np.ones(2), np.ones(2), -1.0, b)


def test_nan_s_does_not_leave_the_bounds() -> None:
    """Either rejected (ValueError naming s) or kept inside the bounds, never NaN."""
    b = parameter_bounds(np.ones(2))
    try:
        out = projected_step(np.ones(2), np.array([np.nan, 1.0]), 1.0, b, 1e-3)
    except ValueError as exc:
        assert "s" in str(exc)
        return
    assert b.contains(out)
