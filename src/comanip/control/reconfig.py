r"""Run-time reconfiguration of a controller: which grasps carry load and which robots it drives.

The paper's first claim (Brahmi et al. 2013, §1.2) is that VDC lets a robot be removed (a
failure) or added without remodelling the system. In comanip that is literally true: the
per-robot VDC parts (required velocities, forward/backward recursions, adaptation, the
grasp-level Γ) are built once and never rebuilt or retuned; a reconfiguration changes only

* the load distribution (paper eq. 8): an inactive grasp gets no share of the object's required
  wrench, ``f_d,i = 0``, and ``W⁺`` is the weighted right inverse over the ACTIVE grasps only,
  with their weights α_i (:func:`active_load_share`); ``f_int`` is projected onto the internal
  wrenches of the active grasps;
* for an inactive robot that the controller still drives (a robot driving alongside, ready to
  join), the required grasp velocity gets position feedback on its own grasp,
  ``V_g_r,i = W_iᵀ V_o_r + λ (X_g,target − X_g,i)`` with ``X_g,target`` the object's grasp point
  at the measured object pose: no constraint holds an open grasp at its grasp point, so the
  position must be fed back (its derivative uses measured rates only,
  ``λ (W_iᵀ V_o − J_i ζ_i)``); the tip load is ``0 + Γ_i s_i``;
* a robot that the controller no longer commands (it was released: a failure, handed to its
  safe stop, :class:`comanip.control.SafeStop`) gets zero torques from the controller, its body
  estimates are frozen, and its task Jacobian is not checked for singularity.

:class:`GraspActivity` holds the two masks and the API (``set_grasp_active``,
``set_robot_commanded``, ``on_event``); the controllers inherit it. The simulator tells a
controller of a release or attach ``detection_delay`` after it happened through
``on_event(kind, robot, t)``: until then the controller still assigns the released robot its
share (that is what the delay models).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from comanip.errors import ConfigError

__all__ = ["GraspActivity", "active_internal_part", "active_load_share"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def active_load_share(
    W: FloatArray, alpha: FloatArray, active: BoolArray, F_o: FloatArray
) -> FloatArray:
    """``f_d = W⁺ F_o`` (paper eq. 8) over the active grasps, zero rows for the inactive ones.

    ``W⁺ = Λ_a W_aᵀ (W_a Λ_a W_aᵀ)⁻¹`` with ``W_a`` the blocks of the active grasps and
    ``Λ_a = diag(α_i I)`` their weights (the inverse is unchanged by a common scale of the α_i,
    so the weights need not be renormalised). With no active grasp there is nothing to
    distribute: all rows are zero.

    Parameters
    ----------
    W : ndarray, shape (N, k, k)
        Grasp-map blocks.
    alpha : ndarray, shape (N,)
        Load weights α_i > 0.
    active : ndarray of bool, shape (N,)
    F_o : ndarray, shape (k,)
        Required object wrench, world-aligned.

    Returns
    -------
    ndarray, shape (N, k)

    Notes
    -----
    The 4-DoF task (k = 4) uses the compiled kernel, the 6-DoF task (k = 6) the same inverse
    in numpy (:func:`_weighted_share`).
    """
    if W.ndim == 3 and W.shape[1:] == (6, 6):
        f6 = np.zeros((W.shape[0], 6))
        if active.any():
            f6[active] = _weighted_share(W[active], alpha[active], F_o)
        return f6
    from comanip.control import _kernels  # numba: imported on use (fast start)

    f = np.zeros((W.shape[0], 4))
    _kernels.load_share(
        _lever_arms(W), np.asarray(alpha, dtype=float), np.asarray(active, dtype=np.bool_),
        np.asarray(F_o, dtype=float), f,
    )  # fmt: skip
    return f


def active_internal_part(W: FloatArray, active: BoolArray, f: FloatArray) -> FloatArray:
    """The internal part ``f_a − W_a⁺ W_a f_a`` of the active grasps' wrenches (equal-sharing
    W_a⁺, DESIGN §4), zero rows for the inactive grasps.

    Parameters
    ----------
    W : ndarray, shape (N, k, k)
    active : ndarray of bool, shape (N,)
    f : ndarray, shape (N, k)

    Returns
    -------
    ndarray, shape (N, k)
    """
    if W.ndim == 3 and W.shape[1:] == (6, 6):  # 6-DoF task: numpy, as active_load_share
        out6 = np.zeros((W.shape[0], 6))
        if active.any():
            Wa, fa = W[active], f[active]
            F = np.einsum("nij,nj->i", Wa, fa)
            eq = np.full(Wa.shape[0], 1.0 / Wa.shape[0])
            out6[active] = fa - _weighted_share(Wa, eq, F)
        return out6
    from comanip.control import _kernels  # numba: imported on use (fast start)

    out = np.zeros((W.shape[0], 4))
    _kernels.internal_part(
        _lever_arms(W), np.asarray(active, dtype=np.bool_), np.ascontiguousarray(f, dtype=float),
        out,
    )  # fmt: skip
    return out


def _weighted_share(W: FloatArray, alpha: FloatArray, F_o: FloatArray) -> FloatArray:
    """``W⁺ F_o`` with ``W⁺ = Λ Wᵀ (W Λ Wᵀ)⁻¹``, ``Λ = diag(α_i I)``, applied without forming
    it (the 6-DoF task; the same inverse as :func:`comanip.payload.load_distribution`)."""
    G = np.einsum("n,nij,nkj->ik", alpha, W, W)
    y = np.linalg.solve(G, F_o)
    return np.asarray(alpha[:, None] * np.einsum("nji,j->ni", W, y))


def _lever_arms(W: FloatArray) -> FloatArray:
    """The lever arms r_i of 4-DoF grasp-map blocks ``W_i = [[I, 0], [(-r_y, r_x, 0), 1]]``
    (what the kernels take; r_z does not enter the 4-DoF maps)."""
    if W.ndim != 3 or W.shape[1:] != (4, 4):
        raise ConfigError(f"W must have shape (N, 4, 4) (4-DoF grasp-map blocks), got {W.shape}")
    r = np.zeros((W.shape[0], 3))
    r[:, 0] = W[:, 3, 1]
    r[:, 1] = -W[:, 3, 0]
    return r


class GraspActivity:
    """Which grasps carry load and which robots the controller drives (module docstring).

    A controller calls :meth:`_init_activity` in its constructor and reads ``_active``,
    ``_commanded`` (boolean arrays) and ``_nominal`` (True while every grasp is active and every
    robot commanded: the unchanged fast path) in its step; :meth:`_activity_changed` is a hook
    for caches derived from the masks.
    """

    _active: BoolArray
    _commanded: BoolArray
    _nominal: bool

    def _init_activity(self, n_robots: int) -> None:
        self._n_activity = int(n_robots)
        self._active = np.ones(n_robots, dtype=bool)
        self._commanded = np.ones(n_robots, dtype=bool)
        self._nominal = True
        self._activity_changed()

    def _activity_changed(self) -> None:
        """Hook: called after every change of the masks (default: nothing)."""

    def _robot_index(self, i: object, name: str) -> int:
        n = self._n_activity
        if isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= int(i) < n:
            raise ConfigError(f"{name}: robot index must be an int in 0..{n - 1}, got {i!r}")
        return int(i)

    def _update(self) -> None:
        self._nominal = bool(self._active.all() and self._commanded.all())
        self._activity_changed()

    @property
    def grasp_active(self) -> tuple[bool, ...]:
        """Per robot, whether its grasp takes a share of the object's required wrench."""
        return tuple(bool(a) for a in self._active)

    @property
    def robot_commanded(self) -> tuple[bool, ...]:
        """Per robot, whether this controller commands it (False after a release)."""
        return tuple(bool(c) for c in self._commanded)

    def set_grasp_active(self, i: int, active: bool) -> None:
        """Include (True) or leave out (False) grasp i from the load distribution.

        Only the load distribution changes (``f_d,i = 0`` and W⁺ over the active grasps), plus
        the position feedback on an inactive robot's own grasp (module docstring); the per-robot
        VDC parts are not rebuilt or retuned.

        Raises
        ------
        ConfigError
            If ``i`` is not a robot index.
        """
        self._active[self._robot_index(i, "set_grasp_active")] = bool(active)
        self._update()

    def set_robot_commanded(self, i: int, commanded: bool) -> None:
        """Drive (True) or stop driving (False) robot i: a robot not commanded gets zero torques
        from this controller and its estimates are frozen (its safe stop owns it).

        Raises
        ------
        ConfigError
            If ``i`` is not a robot index.
        """
        self._commanded[self._robot_index(i, "set_robot_commanded")] = bool(commanded)
        self._update()

    def on_event(self, kind: str, robot: int, t: float) -> None:
        """React to a detected event (the simulator calls it ``detection_delay`` after it).

        ``"release"``: robot ``robot`` has let go (a failure): its grasp leaves the load
        distribution and the controller stops commanding it (its safe stop owns it).
        ``"attach"``: it has grasped: it takes its share again and is commanded. Other kinds are
        not the controller's business (a payload change is not announced) and are ignored.

        Raises
        ------
        ConfigError
            If ``robot`` is not a robot index (for release and attach).
        """
        if kind == "release":
            i = self._robot_index(robot, "on_event")
            self._active[i] = False
            self._commanded[i] = False
            self._update()
        elif kind == "attach":
            i = self._robot_index(robot, "on_event")
            self._active[i] = True
            self._commanded[i] = True
            self._update()

    def _reset_activity(self) -> None:
        """Back to the constructed configuration: every grasp active, every robot commanded."""
        self._active[:] = True
        self._commanded[:] = True
        self._update()
