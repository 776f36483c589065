r"""The compiled plant (issue 12, plant part): the truth model of :mod:`comanip.plant` written as
numba kernels, with a cost linear in the number of robots N.

This package is plant-side: it shares no code with the controllers (``comanip.control`` never
imports it, and it never imports ``comanip.control``; tests/test_compiled_plant.py checks both),
and the Pinocchio plant :class:`comanip.plant.Plant` stays the reference it is checked against.

Model
-----
The same as :mod:`comanip.plant` (its docstring's equations (1)-(4)): per robot the reduced
dynamics ``M_r ζ̇ + b_r = Bᵀτ − J_iᵀ f_i`` of the platform (planar root, velocity in P, no side
slip) plus serial chain, the 4-DoF task rows (x, y, z, ω_z) of the grasp frame with yaw
``ψ = atan2(R10 − R01, R00 + R11)``, the object ``M_o dV_o + b_o = Σ W_i f_i`` and the
Baumgarte-stabilised grasp constraints ``J_i ζ̇_i − W_iᵀ dV_o = γ_i``. The per-robot terms come
from the rigid-body algorithms themselves (:mod:`comanip.compiled._kernels`: a forward pass of
velocities and velocity-product accelerations, composite rigid bodies for M_r, Newton–Euler for
b_r, all about the platform origin and in the platform's axes, where M_r and b_r do not depend
on the platform's pose; the task rows are rotated into the world at the end), not from
Pinocchio and not from the controllers' code.

The closed-chain solve: elimination onto the payload
----------------------------------------------------
With ``X_i = M_i⁻¹ [J_iᵀ | h_i]`` (h_i = Bᵀτ_i − b_r,i; one pass over the rows of M_i = L Lᵀ
gives L, ``Y = L⁻¹Jᵀ``, ``z = L⁻¹h`` and ``A_i = YᵀY``, ``J M⁻¹ h = Yᵀz``), the grasp rows
read ``A_i f_i + W_iᵀ a = c_i`` with ``A_i = J_i M_i⁻¹ J_iᵀ``, ``c_i = J_i M_i⁻¹ h_i − γ_i`` and
a = dV_o, and the object ``M_o a − Σ W_i f_i = −b_o``. Every attached robot whose A_i is well
conditioned (reciprocal condition number ≥ ``max(ARM_RCOND = 1e-4, singularity_tolerance)``,
exact 1-norm from its explicit 4×4 inverse, straight-line scalar code, after scaling by
``diag(A_i + W_iᵀ M_o⁻¹ W_i)^-½``: relative to the object's mobility, because scaling by A_i's
own diagonal would hide a direction the arm cannot move in at all) is eliminated,
``f_i = A_i⁻¹ (c_i − W_iᵀ a)``, into the payload's Schur complement::

    K a = r,    K = M_o + Σ_i W_i A_i⁻¹ W_iᵀ,    r = Σ_i W_i A_i⁻¹ c_i − b_o

a 4×4 SPD system (K ≥ M_o: never singular). The cost is O(N) per evaluation.

Arms that are singular on their own (the reference arm at q2 = ±π/2, where J_i loses rank
while the closed chain, held by the other grasps, does not) are NOT eliminated: their
wrenches f_S stay unknowns of the dense fallback, the second Schur complement::

    (A_S + W_Sᵀ K⁻¹ W_S) f_S = c_S − W_Sᵀ K⁻¹ r,     a = K⁻¹ (r + W_S f_S)

(K over the eliminated robots only), symmetric positive semi-definite and singular exactly when
the closed chain is (with every robot in S it is the Pinocchio plant's G = A H⁻¹ Aᵀ). It is
solved by Jacobi-scaled Cholesky, and its reciprocal condition number (1-norm, exact) below
``singularity_tolerance`` raises :class:`~comanip.errors.SingularityError`, as the Pinocchio
plant does for G. So no formulation here needs each arm regular, and there is no regulariser:
the cost is O(N + (4|S|)³) with |S| the number of robots at their own singularity at that
instant (zero almost always; both reference arms during the instants of the passive fall
through q2 = −π/2, tests/test_compiled_plant.py). Robots whose task Jacobian can never have
full row rank (fewer than 4 DoF) always take the dense path.

Differences from the Pinocchio plant: the results agree to rounding (tests: 1e-10 relative on
accelerations and wrenches, 1e-9 on 1 s closed-loop trajectories). The singularity test
measures a different matrix when some arms are eliminated, so a large ``singularity_tolerance``
(e.g. 1e-3) stops a run near, but not at exactly the same instant as, the Pinocchio plant.

Fused loops: :func:`comanip.compiled._kernels.plant_advance`
------------------------------------------------------------
``plant_advance(P, W, y, U, att, dt, n_steps, method, F0) -> (status, steps_done, info)``
advances the flat state y in place by n_steps steps with the generalized forces U held (a
zero-order hold over a control period), callable from another njit function:

* P, W: :attr:`CompiledPlant.kernel_params` / :attr:`CompiledPlant.kernel_workspace`
  (W is scratch: one per thread); y: ``[q_1, ζ_1, ..., q_N, ζ_N, X_o, V_o]`` (offsets
  ``P.q_off``); U: (N, 2 + n_max) with ``U[i, :2 + n_i] = Bᵀτ_i`` (``P.wheel`` maps the
  wheel torques; saturation is the caller's); att: (N,) int64 0/1; method 0 = RK4,
  1 = semi-implicit Euler.
* The loop over the steps runs inside one compiled function: a fused loop that can take
  several plant steps per control step should call ``plant_advance`` once with ``n_steps``
  rather than ``step`` n times (each call updates the reference counts of its array
  arguments, an atomic operation each).
* On status != 0 (``_kernels.MASS_NOT_PD``, ``CHAIN_SINGULAR`` with info = rcond,
  ``NOT_FINITE``) y holds the state at the start of the failing step ``steps_done``; the
  caller raises (the Python layer's messages are :meth:`CompiledPlant._raise`'s).
* F0 receives the grasp wrenches at the start of the last step (what a force sensor one plant
  step late reads); grasp events stay in Python between calls (change att, project
  velocities with :meth:`CompiledPlant.project_velocities`).

A 6-DoF payload
---------------
The per-robot kernel already computes the full grasp-frame rotation and the body recursion; a
6-DoF payload adds the angular rows (ω_x, ω_y) to J and J̇ζ, the 6×6 object block with its
gyroscopic term, the 6-D W_i and the rotation-matrix pose residual, with k = 6 in place of K in
``_evaluate``/``_dense_fallback`` and 6×6 versions of the scalar ``_spd4_*`` helpers (A_i and
K become 6×6; the elimination is unchanged). The rows are cheap in ``_robot_terms``: J's
angular rows are the arm columns' axes a_k (0 for prismatic) and ẑ for ω, all in the
platform's axes like the x, y rows and rotated by R_z(θ) at the end; the angular part of J̇ζ
is (lx, ly, lz), the last body's α carried by the forward pass (only lz is stored today). That
is a second ``_evaluate`` kernel selected by ``payload.task_dim``; not done yet.
"""

from __future__ import annotations

from comanip.compiled.plant import CompiledPlant, build_params

__all__ = ["CompiledPlant", "build_params"]
