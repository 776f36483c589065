r"""Projected parameter adaptation (Zhu's P-function), continuous and discrete.

The paper prints the adaptation law as ``θ̂ = -ρ Y^T s``; as written it is neither a derivative
nor of the stable sign. The law used here (Zhu et al. 1997; DESIGN §2) is, element by element::

    dθ̂_i/dt = ρ_i κ_i s_i,      s = Y^T (V_r - V)
    κ_i = 0  if (θ̂_i <= lower_i and s_i <= 0) or (θ̂_i >= upper_i and s_i >= 0),  else 1.

In discrete time it is a saturated integrator: ``θ̂ ← clip(θ̂ + Δt ρ s, lower, upper)``, which never
leaves the bounds and equals the plain Euler step strictly inside them. The true θ must lie inside
the bounds for the stability argument to hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ConfigError, DimensionError

__all__ = ["ParameterBounds", "parameter_bounds", "projected_rate", "projected_step"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ParameterBounds:
    """Element-wise bounds ``lower <= θ̂ <= upper`` for a parameter vector."""

    lower: FloatArray
    upper: FloatArray

    def __post_init__(self) -> None:
        lo = np.array(self.lower, dtype=float)
        hi = np.array(self.upper, dtype=float)
        if lo.shape != hi.shape or lo.ndim != 1:
            raise DimensionError(
                f"lower and upper must be 1-D of equal shape, got {lo.shape} and {hi.shape}"
            )
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise ConfigError("bounds must not be NaN")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            k = int(bad[0])
            raise ConfigError(
                f"bounds: lower[{k}] = {lo[k]:.6g} exceeds upper[{k}] = {hi[k]:.6g}; "
                "lower must be <= upper"
            )
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def contains(self, theta: ArrayLike) -> bool:
        """True when every entry of θ lies within the bounds (inclusive)."""
        th = np.asarray(theta, dtype=float)
        return bool(np.all(th >= self.lower) and np.all(th <= self.upper))


def parameter_bounds(
    nominal: ArrayLike,
    low_factor: float = 0.1,
    high_factor: float = 3.0,
    margin: float = 0.05,
) -> ParameterBounds:
    """Bounds around a nominal θ with relative factors and an absolute margin (DESIGN §5).

    ``lower = min(low_factor θ, high_factor θ) - margin`` and
    ``upper = max(low_factor θ, high_factor θ) + margin``, element-wise, so negative entries get
    correctly ordered bounds and zero entries a band of ±margin.

    Parameters
    ----------
    nominal : array_like, shape (n,)
    low_factor, high_factor : float
        Relative factors, ``0 <= low_factor <= 1 <= high_factor`` so that θ lies inside.
    margin : float
        Absolute margin, >= 0.
    """
    th = np.asarray(nominal, dtype=float)
    if th.ndim != 1:
        raise DimensionError(f"nominal must be 1-D, got shape {th.shape}")
    if not np.all(np.isfinite(th)):
        raise ConfigError(f"nominal must be finite, got {th.tolist()}")
    if not 0.0 <= low_factor <= 1.0:
        raise ConfigError(f"low_factor must be in [0, 1], got {low_factor}")
    if not high_factor >= 1.0:
        raise ConfigError(f"high_factor must be >= 1, got {high_factor}")
    if not margin >= 0.0:
        raise ConfigError(f"margin must be >= 0, got {margin}")
    a, b = low_factor * th, high_factor * th
    return ParameterBounds(np.minimum(a, b) - margin, np.maximum(a, b) + margin)


def _check(theta_hat: FloatArray, s: FloatArray, rho: FloatArray, bounds: ParameterBounds) -> None:
    n = bounds.lower.shape
    for name, arr in (("theta_hat", theta_hat), ("s", s)):
        if arr.shape != n:
            raise DimensionError(f"{name} must have shape {n}, got {arr.shape}")
    if rho.shape not in ((), n):
        raise DimensionError(f"rho must be a scalar or have shape {n}, got {rho.shape}")
    if not np.all(np.isfinite(rho)) or np.any(rho < 0.0):
        raise ConfigError(f"rho must be finite and >= 0, got {np.asarray(rho).tolist()}")
    for name, arr in (("theta_hat", theta_hat), ("s", s)):
        if not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise ConfigError(f"{name} must be finite, got {name}[{bad}] = {arr[bad]}")


def projected_rate(
    theta_hat: ArrayLike, s: ArrayLike, rho: ArrayLike, bounds: ParameterBounds
) -> FloatArray:
    """Continuous-time projected adaptation rate ``ρ κ s`` (DESIGN §2, Zhu's P-function).

    Parameters
    ----------
    theta_hat : array_like, shape (n,)
        Current estimate.
    s : array_like, shape (n,)
        ``Y^T (V_r - V)``.
    rho : float or array_like, shape (n,)
        Adaptation gains (>= 0).
    bounds : ParameterBounds
    """
    th = np.asarray(theta_hat, dtype=float)
    sv = np.asarray(s, dtype=float)
    r = np.asarray(rho, dtype=float)
    _check(th, sv, r, bounds)
    frozen = ((th <= bounds.lower) & (sv <= 0.0)) | ((th >= bounds.upper) & (sv >= 0.0))
    return np.where(frozen, 0.0, r * sv)


def projected_step(
    theta_hat: ArrayLike, s: ArrayLike, rho: ArrayLike, bounds: ParameterBounds, dt: float
) -> FloatArray:
    """One discrete step of the projected law: ``clip(θ̂ + dt ρ s, lower, upper)``.

    The result never leaves the bounds; strictly inside them (and when the step stays inside) it
    equals the plain Euler step ``θ̂ + dt ρ s``.
    """
    if not (np.isfinite(dt) and dt > 0.0):
        raise ConfigError(f"dt must be finite and > 0, got {dt}")
    th = np.asarray(theta_hat, dtype=float)
    sv = np.asarray(s, dtype=float)
    r = np.asarray(rho, dtype=float)
    _check(th, sv, r, bounds)
    return np.asarray(np.clip(th + dt * r * sv, bounds.lower, bounds.upper), dtype=float)
