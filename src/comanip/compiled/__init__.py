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
``CompiledPlant(robots, payload)`` with ``payload.task_dim = 6`` builds
:class:`~comanip.compiled.plant.CompiledSixDofPlant`: the model, state, integration and
interface of :class:`comanip.plant.SixDofPlant` (its docstring's eqs. (5), (6)), kernels in
:mod:`comanip.compiled._sixdof`. The per-robot recursion is the same function
(``_robot_terms`` with its ``six`` rows, a literal False on the 4-DoF path): J's angular rows
ω_x, ω_y are the arm columns' axes a_k (0 for prismatic joints and the platform's v; ẑ's
(0, 0) for ω), in the platform's axes and rotated by R_z(θ) at the end like the x, y rows; their
drift is the last body's α the forward pass carries, rotated; the grasp frame's full world
rotation R_E comes out of the same pass. The object is free on R³ × SO(3):
``M_o = blockdiag(m I, R I_c Rᵀ)``, ``b_o = (0, 0, m g, ω × R I_c Rᵀ ω)``,
``W_i = [[I, 0], [S(r_i), I]]``, the weld residual ``(p_E − p_G, log(R_E R_Gᵀ))`` and the
Baumgarte terms of eq. (6). The elimination is the one above with k = 6: A_i and K are 6×6
(small loops; A_i⁻¹ and its condition by :func:`_kernels._spd_inverse_rcond`), the same
scaling rule (``diag(A_i + W_iᵀ M_o⁻¹ W_i)``, M_o⁻¹ now full in its angular block) and the same
dense fallback (``_dense_fallback`` takes k from its arrays). The step is the Pinocchio plant's
RKMK RK4 (classical RK4 in the chart ``R = exp(S(σ)) R_n``, ``σ̇ = J_l(σ)⁻¹ ω``; the SO(3)
maps of :mod:`comanip.plant_sixdof_kernels`), or its semi-implicit Euler. The 6-DoF plant runs
in the Python loop of :mod:`comanip.sim` (one kernel call per step); ``plant_advance`` and the
fused loop are 4-DoF only.

Differences from the Pinocchio plant: as above, rounding only (tests: 1e-10 relative on the
object's acceleration and the wrenches; 1 s closed loops of every 6-DoF built-in to 1e-9). The
reduced accelerations of a robot whose mass matrix is badly conditioned (TIAGo's light wrist
links: κ(M_r) ≈ 1.6e7) differ by up to κ·ε between the two solves (measured 6e-10 relative);
their difference in the generalized forces, M_r Δζ̇, is at rounding.
"""

from __future__ import annotations

from comanip.compiled.plant import CompiledPlant, build_params

__all__ = ["CompiledPlant", "build_params"]
