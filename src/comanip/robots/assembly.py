r"""Assembly of the closed chain by inverse kinematics.

Given the object pose X_o, the grasps and a preferred heading per robot, every robot's
configuration ``q = (x, y, heading, q_1..n)`` is solved so that its grasp frame sits at the pose
:func:`comanip.payload.grasp_poses` asks for. The heading is the internal (trailer-like)
coordinate that the task does not fix (DESIGN §3); it is kept as given, and the unknowns are the
axle position and the arm joints, ``u = (x, y, q_1..n)`` -- as many as the reduced velocity ζ has
entries, so a robot whose task Jacobian is square has a square inverse-kinematics problem.

Two solvers:

* closed form for the reference robot (DESIGN §3, :func:`comanip.robots.li_ge_wang_2008` with any
  d, h, L1, L2) and the 4-DoF task. From the grasp target ``(x_g, y_g, z_g, ψ_g)`` and heading θ::

      sin q2 = (z_g - h - L1) / L2           (|.| > 1: "grasp height out of reach")
      cos q2 = +sqrt(1 - sin² q2)            (the branch of the reference configuration, q2 = 0)
      q1     = wrap(ψ_g - θ)
      b      = (x_g, y_g) - L2 cos q2 (cos ψ_g, sin ψ_g)      (arm base, in the plane)
      (x, y) = b - d (cos θ, sin θ)                          (axle midpoint)

* damped Newton (Levenberg-Marquardt) on the task pose residual over u, for any robot and the 4-
  or 6-DoF task, with the exact Jacobian of the residual, warm-started by a geometric guess (the
  arm at ``q_arm0``, the platform translated so that the grasp point lies above its target) and
  restarted from a few deterministic arm configurations if that fails.

The pose residual is ``(p_E - p_g, wrap(yaw_E - ψ_g))`` for the 4-DoF task and
``(p_E - p_g, R_WE - R_g)`` (9 entries) for the 6-DoF task, the latter in the 12-number format
of :func:`comanip.robots.grasp_pose`. Every result is verified by forward kinematics (max-abs
residual <= tol) and by the conditioning of the task Jacobian (its smallest singular value
>= ``singular_tol``: with ``J ζ = W_i^T V_o`` the controller and the plant need J invertible,
and the reference robot's determinant ``-d L2 cos q2`` vanishes at cos q2 = 0). A failure
raises :class:`comanip.errors.ConfigError` naming the robot, the residual and the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ConfigError, DimensionError
from comanip.payload import Payload, grasp_poses
from comanip.robots.description import JointType, MobileManipulator
from comanip.robots.kinematics import chain_poses, task_jacobian
from comanip.spatial import wrap_angle, yaw_of

__all__ = [
    "AssemblyMethod",
    "assemble",
    "assemble_robot",
    "default_posture",
    "pose_residual",
    "vertical_reach",
]

FloatArray = NDArray[np.float64]

AssemblyMethod = Literal["auto", "closed_form", "newton"]
"""``"auto"``: closed form when the robot is the reference robot and the task 4-DoF, else
Newton; ``"closed_form"``: require the closed form; ``"newton"``: always damped Newton."""

# Tolerance of the structural test for the reference geometry (exact zeros and unit axes in
# li_ge_wang_2008; anything else is a different robot and goes to the general solver).
_GEOM_TOL = 1e-12
# |sin q2| may exceed 1 by rounding when the target is exactly at full stretch; such a target
# is the singular boundary, not out of reach.
_ASIN_SLACK = 1e-12
# Arm configurations tried after the geometric guess when Newton does not converge.
_N_RESTARTS = 8


def _label(robot: MobileManipulator, index: int | None) -> str:
    if index is None:
        return f"robot {robot.name!r}"
    return f"robot {index} ({robot.name!r})"


def _task_dim(target: FloatArray) -> int:
    if target.shape == (4,):
        return 4
    if target.shape == (12,):
        return 6
    raise DimensionError(
        "grasp_pose must have shape (4,) = (x, y, z, yaw) for the 4-DoF task or (12,) = "
        f"(x, y, z, R row by row) for the 6-DoF task, got {target.shape}"
    )


def pose_residual(robot: MobileManipulator, q: ArrayLike, grasp_pose: ArrayLike) -> FloatArray:
    """Residual of the grasp frame's pose at ``q`` against a task-space target.

    Parameters
    ----------
    robot : MobileManipulator
    q : array_like, shape (3 + n,)
        Configuration (x, y, heading, q_arm).
    grasp_pose : array_like, shape (4,) or (12,)
        Target in the format of :func:`comanip.robots.grasp_pose` (4-DoF: x, y, z, yaw;
        6-DoF: x, y, z and R_WE row by row).

    Returns
    -------
    ndarray, shape (4,) or (12,)
        ``(p_E - p_g, wrap(yaw_E - ψ_g))`` or ``(p_E - p_g, R_WE - R_g)``.
    """
    target = np.asarray(grasp_pose, dtype=float)
    k = _task_dim(target)
    poses = chain_poses(robot, q)
    p, R = poses.p_W[-1], poses.R_W[-1]
    if k == 4:
        yaw_err = float(wrap_angle(yaw_of(R) - target[3]))
        return np.array([*(p - target[:3]), yaw_err])
    return np.concatenate([p - target[:3], (R - target[3:].reshape(3, 3)).reshape(9)])


def _residual_jacobian(robot: MobileManipulator, q: FloatArray, k: int) -> FloatArray:
    """Exact Jacobian of :func:`pose_residual` with respect to u = (x, y, q_arm).

    x and y move the grasp point rigidly in the world plane; joint j moves it with the world-
    aligned columns (v_j; ω_j) of the 6-D task Jacobian, so ``dp = v_j`` and ``dR = S(ω_j) R``.
    The yaw ψ = atan2(R_10, R_00) of the x axis e = R[:, 0] changes at
    ``(e_0 de_1 - e_1 de_0) / (e_0² + e_1²)`` with ``de = ω_j × e`` (not ω_z in general: they
    agree only when the grasp frame carries no roll about its x axis).
    """
    n = robot.n_joints
    J6 = task_jacobian(robot, q, 6)[:, 2:]  # arm columns, world-aligned (v; ω)
    R = chain_poses(robot, q).R_W[-1]
    rows = 4 if k == 4 else 12
    Jr = np.zeros((rows, 2 + n))
    Jr[0, 0] = Jr[1, 1] = 1.0
    Jr[:3, 2:] = J6[:3]
    if k == 4:
        e = R[:, 0]
        de = np.cross(J6[3:].T, e).T  # (3, n): ω_j × e per joint
        rho2 = e[0] ** 2 + e[1] ** 2
        # rho2 = 0 (tip x axis vertical) leaves the yaw undefined; a zero row makes the solver
        # see it as a singular direction instead of dividing by zero.
        if rho2 > 1e-300:
            Jr[3, 2:] = (e[0] * de[1] - e[1] * de[0]) / rho2
    else:
        for j in range(n):
            w = J6[3:, j]
            Jr[3:, 2 + j] = np.cross(w[:, None], R, axis=0).reshape(9)  # S(ω) R
    return Jr


def _preset_geometry(robot: MobileManipulator) -> tuple[float, float, float, float] | None:
    """(d, h, L1, L2) if the robot has the geometry of li_ge_wang_2008, else None.

    The test is structural: two revolute joints; the mount followed by joint 1's origin is a
    pure translation (d, 0, h); joint 1 turns about +z; joint 2 sits at (0, 0, L1) of link 1,
    unrotated, turning about -y (positive q2 raises the tip); the grasp frame is at (L2, 0, 0)
    of link 2, unrotated, with L2 > 0.
    """
    arm = robot.arm
    if arm.n_joints != 2 or any(j.kind is not JointType.REVOLUTE for j in arm.joints):
        return None
    j1, j2 = arm.joints
    R01 = robot.mount.R @ j1.origin.R
    p01 = robot.mount.p + robot.mount.R @ j1.origin.p

    def close(a: ArrayLike, b: ArrayLike) -> bool:
        return bool(np.allclose(a, b, rtol=0.0, atol=_GEOM_TOL))

    ok = (
        close(R01, np.eye(3))
        and close(p01[1], 0.0)
        and close(j1.axis, [0.0, 0.0, 1.0])
        and close(j2.origin.R, np.eye(3))
        and close(j2.origin.p[:2], [0.0, 0.0])
        and close(j2.axis, [0.0, -1.0, 0.0])
        and close(arm.tip.R, np.eye(3))
        and close(arm.tip.p[1:], [0.0, 0.0])
        and arm.tip.p[0] > 0.0
    )
    if not ok:
        return None
    return float(p01[0]), float(p01[2]), float(j2.origin.p[2]), float(arm.tip.p[0])


def _closed_form(
    geometry: tuple[float, float, float, float],
    target: FloatArray,
    heading: float,
    label: str,
) -> FloatArray:
    """The reference robot's inverse kinematics for the 4-DoF task (module docstring)."""
    d, h, L1, L2 = geometry
    x_g, y_g, z_g, psi_g = target
    s = (z_g - h - L1) / L2
    if abs(s) > 1.0 + _ASIN_SLACK:
        excess = abs(z_g - h - L1) - L2
        raise ConfigError(
            f"{label}: cannot assemble: grasp height out of reach: the grasp target z = "
            f"{z_g:.6g} m is {excess:.6g} m (height residual) beyond the arm's range "
            f"[{h + L1 - L2:.6g}, {h + L1 + L2:.6g}] m (sin q2 = {s:.6g})"
        )
    q2 = float(np.arcsin(np.clip(s, -1.0, 1.0)))
    c2 = float(np.cos(q2))
    q1 = float(wrap_angle(psi_g - heading))
    bx = x_g - L2 * c2 * np.cos(psi_g)
    by = y_g - L2 * c2 * np.sin(psi_g)
    return np.array([bx - d * np.cos(heading), by - d * np.sin(heading), heading, q1, q2])


def _geometric_guess(
    robot: MobileManipulator, target: FloatArray, heading: float, q_arm: FloatArray
) -> FloatArray:
    """u = (x, y, q_arm): the arm at q_arm, the platform shifted under the grasp target."""
    q0 = np.concatenate([[0.0, 0.0, heading], q_arm])
    p0 = chain_poses(robot, q0).p_W[-1]
    return np.concatenate([target[:2] - p0[:2], q_arm])


def default_posture(robot: MobileManipulator) -> FloatArray:
    """The arm configuration inverse kinematics starts from when none is given: the middle of
    each joint's limits, 0 where a joint is unlimited (clipped into a one-sided limit)."""
    lower, upper = robot.position_limits()
    both = np.isfinite(lower) & np.isfinite(upper)
    mid = np.where(both, 0.5 * (np.where(both, lower, 0.0) + np.where(both, upper, 0.0)), 0.0)
    return np.asarray(np.clip(mid, lower, upper), dtype=float)


def _has_limits(robot: MobileManipulator) -> bool:
    lower, upper = robot.position_limits()
    return bool(np.any(np.isfinite(lower)) or np.any(np.isfinite(upper)))


def _levenberg_marquardt(
    robot: MobileManipulator,
    target: FloatArray,
    heading: float,
    u0: FloatArray,
    k: int,
    max_iter: int,
    posture: FloatArray | None = None,
    posture_weight: float = 0.0,
) -> tuple[FloatArray, float]:
    """Minimise |pose_residual|² (+ w² |q_arm - posture|²) over u from u0 with the arm joints
    kept inside their position limits (each step projected onto the box); returns (q, max-abs
    pose residual)."""
    lower, upper = robot.position_limits()
    n = robot.n_joints
    regularise = posture is not None and posture_weight > 0.0

    def q_of(u: FloatArray) -> FloatArray:
        return np.concatenate([u[:2], [heading], u[2:]])

    def residual(u: FloatArray) -> FloatArray:
        r = pose_residual(robot, q_of(u), target)
        if regularise:
            assert posture is not None
            r = np.concatenate([r, posture_weight * (u[2:] - posture)])
        return r

    def project(u: FloatArray) -> FloatArray:
        out = u.copy()
        out[2:] = np.clip(out[2:], lower, upper)
        return out

    u = project(u0)
    r = residual(u)
    cost = float(r @ r)
    lam = 1e-3
    n_u = u.size
    for _ in range(max_iter):
        # Far below any sensible tol: the remaining error is rounding.
        if float(np.max(np.abs(r))) < 1e-15:
            break
        Jr = _residual_jacobian(robot, q_of(u), k)
        if regularise:
            Jr = np.vstack([Jr, np.hstack([np.zeros((n, 2)), posture_weight * np.eye(n)])])
        # Active set: a joint on a limit whose descent direction points out of the box is held
        # there (its column dropped), so that projection does not stall the other joints.
        g_full = Jr.T @ r
        held = np.zeros(n_u, dtype=bool)
        held[2:] = ((u[2:] <= lower) & (g_full[2:] > 0.0)) | ((u[2:] >= upper) & (g_full[2:] < 0.0))
        if np.any(held):
            Jr = Jr.copy()
            Jr[:, held] = 0.0
        A = Jr.T @ Jr
        g = Jr.T @ r
        improved = False
        # Levenberg's λ I (not Marquardt's diag(A)): with a redundant arm A is singular and
        # can have zero diagonal entries at a singular configuration.
        while lam < 1e12:
            step = np.linalg.solve(A + lam * np.eye(n_u), -g)
            u_new = project(u + step)
            r_new = residual(u_new)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                u, r, cost = u_new, r_new, cost_new
                lam = max(lam / 10.0, 1e-15)
                improved = True
                break
            lam *= 10.0
        if not improved:
            break  # no descent direction left: a local minimum (or converged to rounding)
    return q_of(u), float(np.max(np.abs(pose_residual(robot, q_of(u), target))))


def _wrap_revolute(robot: MobileManipulator, q: FloatArray) -> FloatArray:
    """Revolute joint angles wrapped to [-π, π) (the pose is unchanged); a joint with position
    limits keeps its value if it lies inside them, else takes the turn-shifted value that
    does (if any)."""
    out = q.copy()
    for j, joint in enumerate(robot.arm.joints):
        if joint.kind is not JointType.REVOLUTE:
            continue
        lo = -np.inf if joint.lower is None else joint.lower
        hi = np.inf if joint.upper is None else joint.upper
        if joint.lower is None and joint.upper is None:
            out[3 + j] = float(wrap_angle(out[3 + j]))
            continue
        if lo <= out[3 + j] <= hi:
            continue
        for turns in (-2, -1, 1, 2):
            shifted = out[3 + j] + 2.0 * np.pi * turns
            if lo <= shifted <= hi:
                out[3 + j] = shifted
                break
    return out


def _limit_violations(robot: MobileManipulator, q: FloatArray, tol: float = 1e-12) -> list[str]:
    """Readable list of the arm joints outside their position limits at q."""
    lower, upper = robot.position_limits()
    out = []
    for j, joint in enumerate(robot.arm.joints):
        v = float(q[3 + j])
        if not lower[j] - tol <= v <= upper[j] + tol:
            out.append(f"joint {joint.name!r} = {v:.6g} outside [{lower[j]:.6g}, {upper[j]:.6g}]")
    return out


def _at_limits(robot: MobileManipulator, q: FloatArray, tol: float = 1e-9) -> list[str]:
    """The arm joints sitting on a position limit at q (where a limited search got stuck)."""
    lower, upper = robot.position_limits()
    out = []
    for j, joint in enumerate(robot.arm.joints):
        v = float(q[3 + j])
        if abs(v - lower[j]) <= tol:
            out.append(f"{joint.name!r} at its lower limit {lower[j]:.6g}")
        elif abs(v - upper[j]) <= tol:
            out.append(f"{joint.name!r} at its upper limit {upper[j]:.6g}")
    return out


def _smallest_singular_value(robot: MobileManipulator, q: FloatArray, k: int) -> float:
    """The k-th singular value of the k × (2+n) task Jacobian (0 if rank < k)."""
    sv = np.linalg.svd(task_jacobian(robot, q, k), compute_uv=False)
    return float(sv[k - 1])


def vertical_reach(robot: MobileManipulator) -> tuple[float, float]:
    """(height of the first joint's origin above the ground, the arm's reach from it).

    The grasp frame's origin lies within ``reach`` of the first joint's origin, whatever the
    configuration: the sum of the lengths of the fixed offsets after the first joint (each
    joint's origin and the tip), plus the largest travel of every prismatic joint (inf without
    limits). The first joint's origin is fixed on the platform (its offset is applied before its
    motion); the platform rolls on the ground and turns about the vertical, so that origin's
    height is the same in every configuration: a grasp target more than ``reach`` above or
    below it is out of reach (a necessary condition only: the search decides the rest).
    """
    joints = robot.arm.joints
    first = robot.mount.p + robot.mount.R @ joints[0].origin.p
    reach = float(np.linalg.norm(robot.arm.tip.p))
    reach += sum(float(np.linalg.norm(j.origin.p)) for j in joints[1:])
    for j in joints:
        if j.prismatic:
            lo = -np.inf if j.lower is None else j.lower
            hi = np.inf if j.upper is None else j.upper
            reach += max(abs(lo), abs(hi)) * float(np.linalg.norm(j.axis))
    return float(first[2]), reach


def _refuse_beyond_vertical_reach(robot: MobileManipulator, target: FloatArray, label: str) -> None:
    """Raise before the search when the grasp target's height is beyond :func:`vertical_reach`
    (the search would otherwise run every restart to its iteration limit first)."""
    height, reach = vertical_reach(robot)
    gap = abs(float(target[2]) - height)
    # 1e-9 m of slack: a target exactly at full stretch is the search's (and singular) to judge
    if gap > reach + 1e-9:
        raise ConfigError(
            f"{label}: cannot assemble: out of reach: the grasp target's height "
            f"{float(target[2]):.6g} m is {gap:.6g} m from the arm's first joint (at "
            f"{height:.6g} m), beyond the arm's reach of {reach:.6g} m (its link offsets"
            f"{' and prismatic travel' if any(j.prismatic for j in robot.arm.joints) else ''}): "
            f"no configuration brings the grasp frame closer than {gap - reach:.3g} m to it "
            "(height residual)"
        )


def assemble_robot(
    robot: MobileManipulator,
    grasp_pose: ArrayLike,
    heading: float,
    index: int | None = 0,
    *,
    method: AssemblyMethod = "auto",
    q_arm0: ArrayLike | None = None,
    tol: float = 1e-10,
    singular_tol: float = 1e-6,
    max_iter: int = 200,
) -> FloatArray:
    """Solve one robot's inverse kinematics for a grasp target at a fixed heading.

    Parameters
    ----------
    robot : MobileManipulator
    grasp_pose : array_like, shape (4,) or (12,)
        Target pose of the grasp frame (format of :func:`comanip.robots.grasp_pose`); the shape
        selects the 4- or 6-DoF task.
    heading : float
        Platform heading θ, kept as given.
    index : int or None
        Robot index, used in error messages.
    method : {"auto", "closed_form", "newton"}
        See :data:`AssemblyMethod`.
    q_arm0 : array_like, shape (n,), optional
        Arm configuration of Newton's warm start (default zeros).
    tol : float
        Largest accepted max-abs pose residual (m and rad; rotation-matrix entries for 6-DoF).
    singular_tol : float
        Smallest accepted k-th singular value of the task Jacobian at the solution.
    max_iter : int
        Newton iterations per start.

    Returns
    -------
    ndarray, shape (3 + n,)
        ``q = (x, y, heading, q_arm)``, revolute joint angles wrapped to [-π, π).

    Raises
    ------
    ConfigError
        Naming the robot, the residual and the reason: "grasp height out of reach" (closed
        form), "out of reach" (Newton found no configuration), "singular" (the task Jacobian is
        rank deficient at the solution), "too few degrees of freedom" (2 + n < task dimension),
        or a method/heading that cannot be used.
    DimensionError
        If grasp_pose or q_arm0 has the wrong shape.
    """
    label = _label(robot, index)
    target = np.asarray(grasp_pose, dtype=float)
    k = _task_dim(target)
    if not np.all(np.isfinite(target)):
        raise ConfigError(f"{label}: grasp_pose must be finite, got {target.tolist()}")
    if not np.isfinite(heading):
        raise ConfigError(f"{label}: heading must be finite, got {heading}")
    if not (np.isfinite(tol) and tol > 0.0):
        raise ConfigError(f"tol must be > 0 and finite, got {tol}")
    if robot.n_dof < k:
        raise ConfigError(
            f"{label}: cannot assemble: too few degrees of freedom: the {k}-DoF task needs a "
            f"reduced velocity of at least {k} entries, the robot has {robot.n_dof} "
            f"(v, ω and {robot.n_joints} joints); residual not computed"
        )
    if method not in ("auto", "closed_form", "newton"):
        raise ConfigError(f"method must be 'auto', 'closed_form' or 'newton', got {method!r}")
    heading = float(heading)
    geometry = _preset_geometry(robot) if k == 4 else None
    if method == "closed_form" and geometry is None:
        raise ConfigError(
            f"{label}: method 'closed_form' needs the geometry of li_ge_wang_2008 and the "
            f"4-DoF task (got task dimension {k}); use method 'newton'"
        )

    if geometry is not None and method != "newton":
        q = _closed_form(geometry, target, heading, label)
        residual = float(np.max(np.abs(pose_residual(robot, q, target))))
    else:
        _refuse_beyond_vertical_reach(robot, target, label)
        n = robot.n_joints
        limited = _has_limits(robot)
        if q_arm0 is None:
            arm0 = default_posture(robot) if limited else np.zeros(n)
        else:
            arm0 = np.asarray(q_arm0, dtype=float)
            if arm0.shape != (n,):
                raise DimensionError(f"{label}: q_arm0 must have shape ({n},), got {arm0.shape}")
        # A redundant robot (2 + n > k) has a family of solutions: with a preferred posture
        # (given, or implied by joint limits) a first pass also pulls the arm towards it, and
        # a second pass from there solves the pose exactly (the posture term then off). Robots
        # without either keep the plain search (and the configurations they had before).
        weight = 0.1 if (q_arm0 is not None or limited) and robot.n_dof > k else 0.0
        # Deterministic restarts: the same inputs always give the same configuration.
        rng = np.random.default_rng(0)
        lower, upper = robot.position_limits()
        revolute = np.array([j.kind is JointType.REVOLUTE for j in robot.arm.joints])
        lo = np.maximum(lower, -np.pi)
        hi = np.minimum(upper, np.pi)
        both = np.isfinite(lower) & np.isfinite(upper)
        starts = [arm0]
        for _ in range(_N_RESTARTS):
            draw = rng.uniform(0.0, 1.0, n)
            guess = np.where(revolute, lo + (hi - lo) * draw, arm0)
            span = np.where(both, upper - lower, 0.0)  # no inf - inf where unlimited
            guess = np.where(~revolute & both, np.where(both, lower, 0.0) + span * draw, guess)
            starts.append(guess)
        q, residual = np.empty(robot.nq), np.inf
        for arm_start in starts:
            u0 = _geometric_guess(robot, target, heading, arm_start)
            if weight > 0.0:
                q_pre, _ = _levenberg_marquardt(
                    robot, target, heading, u0, k, max_iter, arm0, weight
                )
                u0 = np.concatenate([q_pre[:2], q_pre[3:]])
            q_try, res_try = _levenberg_marquardt(robot, target, heading, u0, k, max_iter)
            if res_try < residual:
                q, residual = q_try, res_try
            if residual <= tol:
                break
        q = _wrap_revolute(robot, q)

    sigma = _smallest_singular_value(robot, q, k)
    if not residual <= tol:
        stuck = _at_limits(robot, q)
        raise ConfigError(
            f"{label}: cannot assemble: out of reach: no configuration at heading "
            f"{heading:.6g} puts the grasp frame on its target; best residual {residual:.3g} "
            f"(tol {tol:.3g}), task Jacobian smallest singular value there {sigma:.3g} "
            + (
                f"(within the joint limits; best try has {', '.join(stuck)})"
                if stuck
                else "(a target beyond the workspace boundary)"
            )
        )
    outside = _limit_violations(robot, q)
    if outside:
        raise ConfigError(
            f"{label}: cannot assemble: start outside the joint limits: {'; '.join(outside)} "
            f"(residual {residual:.3g})"
        )
    if not sigma >= singular_tol:
        raise ConfigError(
            f"{label}: cannot assemble: singular: the task Jacobian at the solution has "
            f"smallest singular value {sigma:.3g} < singular_tol {singular_tol:.3g} "
            f"(residual {residual:.3g}); the grasp target is at a singular configuration"
            + (" (cos q2 = 0: the arm stretched fully up or down)" if geometry else "")
        )
    return q


def assemble(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    X_o: ArrayLike,
    headings: Sequence[float],
    *,
    tol: float = 1e-10,
    method: AssemblyMethod = "auto",
    singular_tol: float = 1e-6,
) -> tuple[FloatArray, ...]:
    """Configurations of N robots holding the payload at pose X_o (a consistent closed chain).

    Robot i takes grasp i of the payload; its grasp frame is solved onto
    ``grasp_poses(payload, X_o)[i]`` by :func:`assemble_robot` at heading ``headings[i]`` and
    verified by forward kinematics (residual <= tol).

    Parameters
    ----------
    robots : sequence of MobileManipulator
        One per grasp, in grasp order.
    payload : Payload
    X_o : array_like, shape (4,) or (12,)
        Object pose (format of :mod:`comanip.payload`).
    headings : sequence of float
        Preferred platform heading per robot (kept as given).
    tol, method, singular_tol
        As in :func:`assemble_robot`.

    Returns
    -------
    tuple of ndarray
        Each robot's ``q = (x, y, heading, q_arm)``.

    Raises
    ------
    ConfigError
        If the numbers of robots, grasps and headings differ, or a robot cannot be assembled
        (the message names the robot, the residual and the reason).
    """
    N = payload.n_grasps
    if len(robots) != N or len(headings) != N:
        raise ConfigError(
            f"assemble: robots ({len(robots)}), payload grasps ({N}) and headings "
            f"({len(headings)}) must have the same length"
        )
    targets = grasp_poses(payload, X_o)
    return tuple(
        assemble_robot(
            robot,
            targets[i],
            headings[i],
            i,
            method=method,
            tol=tol,
            singular_tol=singular_tol,
        )
        for i, robot in enumerate(robots)
    )
