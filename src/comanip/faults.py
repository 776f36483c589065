"""Faults of a run as the scenario builder makes them (``docs/faults.md``): the seeded streams,
the initial-estimate factors and the controller's mismatched model.

Every random fault draws from its own generator derived from one seed (``scenario.seed``, or
``mismatch.seed`` for the mismatch draws) by :func:`fault_seed`: the child
``numpy.random.SeedSequence(seed).spawn(...)[index]`` of the stream's fixed index in
:data:`FAULT_STREAMS`. One scenario seed fixes the whole run, two faults never share a stream,
and the measurement noise of ``[noise]`` keeps its own ``default_rng(noise.seed)``, so turning a
fault on changes no other draw.

The stage faults themselves (delays, biases, force sensor noise, torque delay, friction) are
applied by :mod:`comanip.stages`; here is what is decided once, before the run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from comanip.payload import Grasp, Payload
from comanip.rigid_body import RigidBodyInertia
from comanip.robots.description import Arm, MobileManipulator, Transform

if TYPE_CHECKING:
    from comanip.control.base import BodyEstimate

__all__ = [
    "FAULT_STREAMS",
    "controller_payload",
    "controller_robot",
    "estimate_factors",
    "fault_rng",
    "fault_seed",
    "scaled_payload",
    "with_initial_factors",
]

FloatArray = NDArray[np.float64]

FAULT_STREAMS = ("force_noise", "estimate_factors", "grasp_offset")
"""The random faults, each with its own stream: its index here is its spawn key (new streams
are appended, so an existing stream never changes)."""


def fault_seed(seed: int, stream: str) -> np.random.SeedSequence:
    """The seed of ``stream``: child ``FAULT_STREAMS.index(stream)`` of
    ``SeedSequence(seed)``, i.e. ``SeedSequence(seed).spawn(len(FAULT_STREAMS))[index]``."""
    index = FAULT_STREAMS.index(stream)
    # SeedSequence(seed).spawn(n)[index] is exactly this (spawn appends the child's index to
    # the spawn key); written out so that it does not depend on how many streams exist.
    return np.random.SeedSequence(int(seed), spawn_key=(index,))


def fault_rng(seed: int, stream: str) -> np.random.Generator:
    """A generator on :func:`fault_seed` ``(seed, stream)``."""
    return np.random.default_rng(fault_seed(seed, stream))


def estimate_factors(
    seed: int, low: float, high: float, n_bodies: Sequence[int]
) -> tuple[float, tuple[FloatArray, ...]]:
    """Initial-estimate factors drawn uniformly in ``[low, high]`` from the
    ``"estimate_factors"`` stream: the object's first, then every robot's bodies (platform, links
    1..n) in order.

    Returns
    -------
    (float, tuple of ndarray)
        The object's factor and, per robot, one factor per body.
    """
    rng = fault_rng(seed, "estimate_factors")
    draws = rng.uniform(low, high, 1 + int(sum(n_bodies)))
    out = []
    k = 1
    for n in n_bodies:
        out.append(draws[k : k + n].copy())
        k += n
    return float(draws[0]), tuple(out)


def with_initial_factors(
    estimates: tuple[BodyEstimate, tuple[tuple[BodyEstimate, ...], ...]],
    theta_object: FloatArray,
    theta_bodies: Sequence[FloatArray],
    factors: tuple[float, tuple[FloatArray, ...]],
) -> tuple[BodyEstimate, tuple[tuple[BodyEstimate, ...], ...]]:
    """The estimates with ``θ̂_b(0) = factor_b · θ_b`` (the bounds and gains unchanged)."""
    obj, bodies = estimates
    f_obj, f_bodies = factors
    new_obj = dataclasses.replace(obj, theta0=f_obj * np.asarray(theta_object))
    new_bodies = tuple(
        tuple(
            dataclasses.replace(est, theta0=float(f) * np.asarray(th[b]))
            for b, (est, f) in enumerate(zip(robot_est, fr, strict=True))
        )
        for robot_est, th, fr in zip(bodies, theta_bodies, f_bodies, strict=True)
    )
    return new_obj, new_bodies


def scaled_payload(payload: Payload, factor: float) -> Payload:
    """The payload with its mass and inertia tensor times ``factor`` (the same body, denser);
    ``payload`` itself for a factor of 1."""
    if factor == 1.0:
        return payload
    inertia = payload.inertia
    scaled = RigidBodyInertia(factor * inertia.mass, inertia.com, factor * inertia.inertia)
    return dataclasses.replace(payload, inertia=scaled)


def controller_payload(payload: Payload, grasp_offset: float, seed: int) -> Payload:
    """The payload the controller believes in: every grasp point displaced by ``grasp_offset``
    (m) along its own random unit direction (isotropic, from the ``"grasp_offset"`` stream, one
    direction per grasp in grasp order); ``payload`` itself for an offset of 0."""
    if grasp_offset == 0.0:
        return payload
    rng = fault_rng(seed, "grasp_offset")
    grasps = []
    for g in payload.grasps:
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        grasps.append(Grasp(g.position + grasp_offset * u, g.rotation))
    return dataclasses.replace(payload, grasps=tuple(grasps))


def controller_robot(
    robot: MobileManipulator, link_length_factor: float, wheel_radius_factor: float
) -> MobileManipulator:
    """The robot the controller believes in: every arm joint origin's position and the tip
    offset times ``link_length_factor`` (the mount, the orientations and the inertias
    unchanged), the wheel radius times ``wheel_radius_factor``; ``robot`` itself for factors
    of 1."""
    if link_length_factor == 1.0 and wheel_radius_factor == 1.0:
        return robot

    def scaled(T: Transform) -> Transform:
        return Transform(T.R, link_length_factor * T.p)

    arm = robot.arm
    if link_length_factor != 1.0:
        joints = tuple(dataclasses.replace(j, origin=scaled(j.origin)) for j in arm.joints)
        arm = Arm(joints, arm.links, scaled(arm.tip))
    platform = robot.platform
    if wheel_radius_factor != 1.0:
        platform = dataclasses.replace(
            platform, wheel_radius=wheel_radius_factor * platform.wheel_radius
        )
    return dataclasses.replace(robot, platform=platform, arm=arm)
