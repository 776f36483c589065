"""Benchmark of the VDC rigid-body regressor (comanip.rigid_body.regressor).

Prints µs per call for a single sample and for a batch of 1,000 samples (total and per sample),
with ``net_wrench`` (M dV + C V + G from the matrices) measured in the same run as the reference,
and the ratio regressor / net_wrench. Not a test: run ``python bench/bench_rigid_body.py``.
"""

from __future__ import annotations

import platform
import timeit
from collections.abc import Callable

import numpy as np

from comanip.rigid_body import RigidBodyInertia, net_wrench, regressor

N_BATCH = 1000
REPEATS = 5  # best of 5


def best_us_per_call(func: Callable[[], object]) -> float:
    """Best-of-REPEATS time of one call in µs; each repeat runs >= 0.2 s (timeit.autorange)."""
    timer = timeit.Timer(func)
    number, _ = timer.autorange()
    return min(timer.repeat(repeat=REPEATS, number=number)) / number * 1e6


def main() -> None:
    rng = np.random.default_rng(0)
    body = RigidBodyInertia(
        mass=2.0,
        com=np.array([0.1, -0.2, 0.3]),
        inertia=np.array([[0.5, 0.02, -0.01], [0.02, 0.4, 0.03], [-0.01, 0.03, 0.6]]),
    )
    theta = body.theta()

    dV, V, w, g = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3), rng.normal(size=3)
    dVb = rng.normal(size=(N_BATCH, 6))
    Vb = rng.normal(size=(N_BATCH, 6))
    wb = rng.normal(size=(N_BATCH, 3))
    gb = rng.normal(size=(N_BATCH, 3))
    thb = np.broadcast_to(theta, (N_BATCH, 13))

    # Sanity check before timing: both compute the same wrenches.
    np.testing.assert_allclose(regressor(dV, V, w, g) @ theta, net_wrench(theta, dV, V, w, g))
    np.testing.assert_allclose(
        np.einsum("bij,j->bi", regressor(dVb, Vb, wb, gb), theta),
        net_wrench(thb, dVb, Vb, wb, gb),
    )

    t_reg_1 = best_us_per_call(lambda: regressor(dV, V, w, g))
    t_net_1 = best_us_per_call(lambda: net_wrench(theta, dV, V, w, g))
    t_reg_b = best_us_per_call(lambda: regressor(dVb, Vb, wb, gb))
    t_net_b = best_us_per_call(lambda: net_wrench(thb, dVb, Vb, wb, gb))

    print(f"comanip.rigid_body benchmark  (numpy {np.__version__}, {platform.python_version()})")
    print(f"best of {REPEATS} repeats, timeit; batch = {N_BATCH} samples")
    print(f"{'':24s}{'single µs/call':>16s}{'batch µs total':>16s}{'batch µs/sample':>17s}")
    for name, t1, tb in (
        ("regressor", t_reg_1, t_reg_b),
        ("net_wrench (reference)", t_net_1, t_net_b),
    ):
        print(f"{name:24s}{t1:16.2f}{tb:16.1f}{tb / N_BATCH:17.3f}")
    print(
        f"ratio regressor / net_wrench: single {t_reg_1 / t_net_1:.2f}, "
        f"batched {t_reg_b / t_net_b:.2f}"
    )
    print(f"batching speed-up of regressor: {t_reg_1 / (t_reg_b / N_BATCH):.0f}x per sample")


if __name__ == "__main__":
    main()
