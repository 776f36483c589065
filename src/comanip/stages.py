"""The sensor and actuator stages of a run: what the controller measures, and what reaches the
plant of what it commands.

* :class:`Sensors` turns the plant's exact measurement into what the controller sees: the grasp
  force sensor one plant step late, and zero-mean Gaussian noise drawn from its own seeded
  generator (a fixed order: q, ζ per robot, then X_o, V_o). Delays and biases belong here.
* :class:`Actuators` saturates the commanded torques to each robot's limits, once; the plant
  applies what comes out of it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ConfigError, DimensionError
from comanip.signals import Command, Measurement

__all__ = ["Actuators", "MeasurementNoise", "Sensors"]

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class MeasurementNoise:
    """Standard deviations of zero-mean Gaussian measurement noise (SI units) and its seed.

    Attributes
    ----------
    q, zeta, X_o, V_o : float
        On every entry of each robot's q and ζ, of the object pose and velocity.
    seed : int
        Seed of the noise generator (``numpy.random.default_rng(seed)``).
    """

    q: float = 0.0
    zeta: float = 0.0
    X_o: float = 0.0
    V_o: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("q", "zeta", "X_o", "V_o"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ConfigError(f"noise.{name}: expected a finite number >= 0, got {v!r}")

    @property
    def enabled(self) -> bool:
        """True when any standard deviation is positive."""
        return max(self.q, self.zeta, self.X_o, self.V_o) > 0.0


class Sensors:
    """What the controller measures (module docstring).

    Parameters
    ----------
    noise : MeasurementNoise, optional
        Measurement noise (default: none).
    wrench_delay_steps : int
        The grasp force sensor reports the wrenches at the start of the last plant step, under the
        previous command (1, the only supported value; none before the first plant step).
    """

    def __init__(self, noise: MeasurementNoise | None = None) -> None:
        self.noise = noise if noise is not None and noise.enabled else None
        self._rng: np.random.Generator | None = None
        self._wrenches: FloatArray | None = None
        self.reset()

    def reset(self) -> None:
        """Back to the start: a fresh noise generator, no wrench reading yet."""
        self._rng = None if self.noise is None else np.random.default_rng(self.noise.seed)
        self._wrenches = None

    def record_wrenches(self, grasp_wrenches: FloatArray) -> None:
        """The grasp wrenches at the start of the plant step just taken (read one step late)."""
        self._wrenches = grasp_wrenches

    def observe(self, exact: Measurement) -> Measurement:
        """The measurement the controller gets from the plant's exact one."""
        meas = exact
        if self._wrenches is not None:
            meas = dataclasses.replace(meas, grasp_wrenches=self._wrenches)
        if self._rng is not None and self.noise is not None:
            meas = _add_noise(meas, self.noise, self._rng)
        return meas


def _add_noise(meas: Measurement, noise: MeasurementNoise, rng: np.random.Generator) -> Measurement:
    """Zero-mean Gaussian noise, drawn in a fixed order (q, ζ per robot, then X_o, V_o)."""

    def noisy(x: FloatArray, std: float) -> FloatArray:
        return x + rng.normal(0.0, std, x.shape) if std > 0.0 else x

    return dataclasses.replace(
        meas,
        q=tuple(noisy(q, noise.q) for q in meas.q),
        zeta=tuple(noisy(z, noise.zeta) for z in meas.zeta),
        X_o=noisy(meas.X_o, noise.X_o),
        V_o=noisy(meas.V_o, noise.V_o),
    )


class Actuators:
    """Torque saturation ``|τ_j| <= limit_j`` per robot (the only place it happens).

    Parameters
    ----------
    limits : sequence of array_like
        Per robot, the limit of every actuator ``(τ_R, τ_L, τ_1..n)``; ``inf`` for none.
    """

    def __init__(self, limits: Sequence[ArrayLike]) -> None:
        self.limits = tuple(np.array(li, dtype=float) for li in limits)
        for i, li in enumerate(self.limits):
            if li.ndim != 1 or np.any(np.isnan(li)) or np.any(li <= 0.0):
                raise ConfigError(
                    f"limits[{i}]: expected positive numbers (inf for none), got {li.tolist()}"
                )
        self._saturating = tuple(bool(np.any(np.isfinite(li))) for li in self.limits)

    def apply(self, command: Command) -> tuple[FloatArray, ...]:
        """The torques that reach the plant.

        Raises
        ------
        DimensionError
            If the command does not hold one vector of the right length per robot.
        """
        tau = command.tau
        if len(tau) != len(self.limits):
            raise DimensionError(
                f"tau must hold one torque vector per robot ({len(self.limits)}), got {len(tau)}"
            )
        out = []
        for i, (ti, li, sat) in enumerate(zip(tau, self.limits, self._saturating, strict=True)):
            t = np.asarray(ti, dtype=float)
            if t.shape != li.shape:
                raise DimensionError(f"tau[{i}] must have shape {li.shape}, got {t.shape}")
            out.append(np.clip(t, -li, li) if sat else t.copy())
        return tuple(out)
