"""Figures of a run: the paper's Fig. 3-5 and the quantities behind them.

* ``fig3_path``: the 3-D object path, desired vs actual, with the platforms' (x, y) paths drawn at
  z = 0 and the robots and the object drawn at the start, middle and end and at every event
  (paper Fig. 3; the drawing is :mod:`comanip.viz`'s, shared with ``comanip replay`` and
  ``comanip animate``);
* ``fig4_tracking``: x, y, z and β, desired vs actual (paper Fig. 4);
* ``fig5_errors``: the tracking errors, one panel and scale per axis (paper Fig. 5), and
  ``errors_log``: |e| on a log scale, since the errors are ~1e-4 m and below;
* ``theta_hat``: θ̂ of the object and of every body against the true values (dashed);
* ``torques``, ``wrenches`` (grasp wrenches and their internal part), ``grasp_residual``;
* for a run with events (:data:`EVENT_FIGURES`): ``load_shares``, each robot's vertical grasp
  force and its share of the total, measured and as the controller asked; ``object_mass``, the
  estimated object mass against the true one (which a payload change moves).

Every time axis marks the applied events (solid vertical lines: red a release, green an attach,
purple a payload change) and when the controller was told of them (dotted, same colour).

Each is written as PNG (and PDF or SVG on request: ``--formats png,pdf``) into
``DIR/figures/``. Figures are made with matplotlib's object-oriented API
(``matplotlib.figure.Figure``, no pyplot), so nothing needs a display and no global backend is
changed. Drawing is most of what ``comanip run`` costs once the simulation is compiled (a few
tenths of a second of CPU a figure, almost all of it matplotlib's tick and text layout), so each
figure's constrained layout is solved once, directly (:func:`_solve_layout`), and
:func:`start_figures` draws the figures in worker processes forked once the result is in memory,
while the command writes the data files.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from comanip.forked import ForkedMap
from comanip.results import (
    AXES,
    AXES_6D,
    SimResult,
    default_file_mode,
    orientation_error,
)

__all__ = [
    "DEFAULT_FORMATS",
    "EVENT_FIGURES",
    "FIGURES",
    "FigureDrawing",
    "plot_comparison",
    "plot_result",
    "save_figure",
    "start_figures",
]

FloatArray = NDArray[np.float64]

_THETA_NAMES = (
    "m",
    "m rx",
    "m ry",
    "m rz",
    "m rx²",
    "m ry²",
    "m rz²",
    "m rx ry - Ixy",
    "m rx rz - Ixz",
    "m ry rz - Iyz",
    "Ixx",
    "Iyy",
    "Izz",
)
_AXIS_LABELS = {
    "x": "x [m]",
    "y": "y [m]",
    "z": "z [m]",
    "beta": "β [rad]",
    "roll": "roll [rad]",
    "pitch": "pitch [rad]",
    "yaw": "yaw [rad]",
}
_ERROR_LABELS = {
    "x": "e_x [m]",
    "y": "e_y [m]",
    "z": "e_z [m]",
    "beta": "e_β [rad]",
    "rx": "e_rx [rad]",
    "ry": "e_ry [rad]",
    "rz": "e_rz [rad]",
}
# Beyond this many samples a line is drawn through every k-th one: figures stay quick to write
# and small, and 12 s at 1 ms has no detail that 2500 points cannot show.
_MAX_POINTS = 2500
_TINY = 1e-300  # floor for log scales (an exact zero would vanish from the plot)
_DPI = 120


_EVENT_COLOURS = {"release": "#c0392b", "attach": "#1e8449", "payload_change": "#7d3c98"}


def _events(result: SimResult) -> list[tuple[float, str, int | None]]:
    """(time, kind, robot) of the applied events of a run."""
    out = []
    for ev in result.meta.get("events", []) or []:
        if isinstance(ev, Mapping) and "time" in ev:
            out.append((float(ev["time"]), str(ev.get("kind", "")), ev.get("robot")))
    return out


def _mark_events(ax: Any, result: SimResult, label: bool = False) -> None:
    """Vertical lines at the events (solid) and at their detection by the controller (dotted);
    with ``label`` the solid lines are named in the legend."""
    for t_e, kind, robot in _events(result):
        colour = _EVENT_COLOURS.get(kind, "0.3")
        who = "" if robot is None else f" {_robot_label(result, int(robot))}"
        ax.axvline(t_e, color=colour, lw=0.9, alpha=0.8, label=f"{kind}{who}" if label else None)
    for det in result.meta.get("detections", []) or []:
        if isinstance(det, Mapping) and "time" in det:
            colour = _EVENT_COLOURS.get(str(det.get("kind", "")), "0.3")
            ax.axvline(float(det["time"]), color=colour, lw=0.9, ls=":", alpha=0.8)


def _stride(n: int) -> slice:
    return slice(None, None, max(1, -(-n // _MAX_POINTS)))


def _robot_label(result: SimResult, i: int) -> str:
    return result.robot_names[i] if i < len(result.robot_names) else f"robot{i + 1}"


def _title(result: SimResult, what: str) -> str:
    name = result.name
    ctrl = f", controller {result.controller}" if result.controller else ""
    status = "" if result.success else " (FAILED)"
    return f"{what}: {name}{ctrl}{status}"


def fig_path(result: SimResult) -> Figure:
    """Paper Fig. 3: the object's 3-D path, desired vs actual, with the platforms' paths and the
    robots and the object drawn at a few instants (:func:`_figure_instants`).

    The robots come from the resolved scenario of the result (:mod:`comanip.viz.geometry`, the
    drawing of the replay and the animations); a result whose scenario cannot be rebuilt gets the
    paths only. The axes have one scale on x, y and z, so the robots keep their shape; the floor
    is not drawn, and the platform paths lie in P's plane z = 0 at the axles.
    """
    from comanip.viz.geometry import ROBOT_COLOURS

    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    ax: Any = fig.add_subplot(projection="3d")
    k = _stride(result.n_samples)
    Xd, Xo = result.X_d[k], result.X_o[k]
    ax.plot(Xd[:, 0], Xd[:, 1], Xd[:, 2], "k--", lw=1.2, label="object, desired")
    ax.plot(Xo[:, 0], Xo[:, 1], Xo[:, 2], "C3-", lw=1.0, label="object, actual")
    ax.scatter(*Xo[0, :3], color="C3", marker="o", s=18, label="start")
    ax.scatter(*Xo[-1, :3], color="C3", marker="s", s=18, label="end")
    for i, q in enumerate(result.q):
        qq = q[k]
        ax.plot(
            qq[:, 0],
            qq[:, 1],
            np.zeros(qq.shape[0]),
            color=ROBOT_COLOURS[i % len(ROBOT_COLOURS)],
            lw=1.0,
            label=f"{_robot_label(result, i)} platform (z = 0)",
        )
    _draw_robots(ax, result)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(_title(result, "Object trajectory"))
    ax.legend(loc="upper left", fontsize="small")
    return fig


def _figure_instants(result: SimResult) -> list[float]:
    """Start, middle, end and every event of a run: when Fig. 3 draws the robots."""
    t = result.t
    instants = [float(t[0]), 0.5 * float(t[0] + t[-1]), float(t[-1])]
    instants += [te for te, _, _ in _events(result) if t[0] <= te <= t[-1]]
    out: list[float] = []
    for ti in sorted(instants):
        if not out or ti - out[-1] > 1e-9:
            out.append(ti)
    return out


def _draw_robots(ax: Any, result: SimResult) -> None:
    """Draw the robots and the object at :func:`_figure_instants` on Fig. 3's axes."""
    from comanip.errors import ComanipError
    from comanip.viz.geometry import ROBOT_COLOURS, scene_from_result
    from comanip.viz.mpl3d import ObjectArtist, RobotArtist, axis_limits

    if result.n_samples < 2:
        return
    try:
        scene = scene_from_result(result)
    except ComanipError:
        return  # e.g. a hand-made result without a scenario: the paths say enough
    for t_i in _figure_instants(result):
        k = scene.sample_at(t_i)
        for i, shape in enumerate(scene.shapes):
            artist = RobotArtist(ax, shape, ROBOT_COLOURS[i % len(ROBOT_COLOURS)], alpha=0.8)
            artist.update(scene.robot_pose(i, k), released=scene.released(i, k))
        R, p = scene.object_pose(k)
        ObjectArtist(ax, scene.object_shape, alpha=0.7).update(R, p)
        ax.text(
            p[0],
            p[1],
            p[2] + 0.35,
            f"{result.t[k]:.1f} s",
            fontsize="x-small",
            ha="center",
            zorder=100,  # above the depth-sorted polygons, which would hide it
        )
    lo, hi = scene.bounds()
    lo[2] = min(lo[2], 0.0)
    axis_limits(ax, lo, hi)


def _is_6d(result: SimResult) -> bool:
    return result.X_o.ndim == 2 and result.X_o.shape[1] == 12


def rpy_of(X: FloatArray) -> FloatArray:
    """Roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of 12-number poses, shape (n, 3)."""
    R = np.asarray(X, dtype=float)[:, 3:].reshape(-1, 3, 3)
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.stack([roll, pitch, yaw], axis=1)


def _fig_tracking_6d(result: SimResult) -> Figure:
    """x, y, z and roll, pitch, yaw of the 6-DoF task, desired vs actual."""
    fig = Figure(figsize=(11.0, 6.5), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    k = _stride(result.n_samples)
    t = result.t[k]
    Xd, Xo = result.X_d[k], result.X_o[k]
    desired = np.column_stack([Xd[:, :3], rpy_of(Xd)])
    actual = np.column_stack([Xo[:, :3], rpy_of(Xo)])
    for j, (ax, name) in enumerate(
        zip(axes.flat, ("x", "y", "z", "roll", "pitch", "yaw"), strict=True)
    ):
        ax.plot(t, desired[:, j], "k--", lw=1.2, label="desired")
        ax.plot(t, actual[:, j], "C3-", lw=1.0, label="actual")
        _mark_events(ax, result)
        ax.set_ylabel(_AXIS_LABELS[name])
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize="small", loc="upper left")
    fig.suptitle(_title(result, "Tracking in Cartesian space (6-DoF)"))
    return fig


def _fig_errors_6d(result: SimResult) -> Figure:
    """e_x, e_y, e_z and the rotation-vector error e_rx, e_ry, e_rz (world axes)."""
    fig = Figure(figsize=(11.0, 6.5), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    k = _stride(result.n_samples)
    t = result.t[k]
    for j, (ax, name) in enumerate(zip(axes.flat, AXES_6D, strict=True)):
        ax.plot(t, result.error[k, j], "C0-", lw=1.0)
        ax.axhline(0.0, color="k", lw=0.5)
        _mark_events(ax, result)
        ax.set_ylabel(_ERROR_LABELS[name])
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(_title(result, "Tracking errors (rotation vector of R_d R_oᵀ)"))
    return fig


def fig_tracking(result: SimResult) -> Figure:
    """Paper Fig. 4: x, y, z, β desired vs actual (6-DoF task: x, y, z, roll, pitch, yaw)."""
    if _is_6d(result):
        return _fig_tracking_6d(result)
    fig = Figure(figsize=(9.0, 6.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    k = _stride(result.n_samples)
    t = result.t[k]
    for j, (ax, name) in enumerate(zip(axes.flat, AXES, strict=True)):
        if j >= result.X_o.shape[1]:
            break
        ax.plot(t, result.X_d[k, j], "k--", lw=1.2, label="desired")
        ax.plot(t, result.X_o[k, j], "C3-", lw=1.0, label="actual")
        _mark_events(ax, result)
        ax.set_ylabel(_AXIS_LABELS[name])
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize="small", loc="upper left")
    fig.suptitle(_title(result, "Tracking in Cartesian space"))
    return fig


def fig_errors(result: SimResult) -> Figure:
    """Paper Fig. 5: tracking errors e = X_d - X_o, one panel and linear scale per axis (6-DoF
    task: position and rotation-vector error)."""
    if _is_6d(result):
        return _fig_errors_6d(result)
    fig = Figure(figsize=(9.0, 6.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    k = _stride(result.n_samples)
    t = result.t[k]
    for j, (ax, name) in enumerate(zip(axes.flat, AXES, strict=True)):
        if j >= result.error.shape[1]:
            break
        ax.plot(t, result.error[k, j], "C0-", lw=1.0)
        ax.axhline(0.0, color="k", lw=0.5)
        _mark_events(ax, result)
        ax.set_ylabel(_ERROR_LABELS[name])
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(_title(result, "Tracking errors"))
    return fig


def fig_errors_log(result: SimResult) -> Figure:
    """|e| per axis and the position error norm on a log scale."""
    fig = Figure(figsize=(8.0, 4.5), layout="constrained")
    ax = fig.add_subplot()
    k = _stride(result.n_samples)
    t = result.t[k]
    e = result.error[k]
    names = AXES_6D if _is_6d(result) else AXES
    for j, name in enumerate(names[: e.shape[1]]):
        ax.semilogy(t, np.maximum(np.abs(e[:, j]), _TINY), lw=0.9, label=f"|{_ERROR_LABELS[name]}|")
    ax.semilogy(
        t, np.maximum(np.linalg.norm(e[:, :3], axis=1), _TINY), "k-", lw=1.2, label="|e_pos| [m]"
    )
    if _is_6d(result):
        ax.semilogy(
            t,
            np.maximum(orientation_error(e), _TINY),
            "k--",
            lw=1.2,
            label="angle of R_dᵀR [rad]",
        )
    _mark_events(ax, result, label=True)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|error| [m] or [rad]")
    _log_limits(ax, e)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small", ncol=3, loc="lower right")
    ax.set_title(_title(result, "Tracking errors (log scale)"))
    return fig


def _log_limits(ax: Any, values: FloatArray) -> None:
    """Keep a log axis on the decades where the data are (an exact 0 would pull it to 1e-300)."""
    v = np.abs(values[np.isfinite(values)])
    v = v[v > 0]
    if v.size:
        lo = max(float(np.min(v)), float(np.max(v)) * 1e-12)
        ax.set_ylim(lo / 2.0, float(np.max(v)) * 2.0)


def _bodies(result: SimResult) -> list[tuple[str, FloatArray, FloatArray | None]]:
    """(label, θ̂ series (n, 13), true θ or None) for the object and every body."""
    out: list[tuple[str, FloatArray, FloatArray | None]] = [
        ("object", result.theta_hat_object, result.extras.get("theta_true_object"))
    ]
    for i, th in enumerate(result.theta_hat_bodies):
        true = result.extras.get(f"theta_true_bodies_{i}")
        for b in range(th.shape[1]):
            body = "platform" if b == 0 else f"link {b}"
            out.append(
                (f"{_robot_label(result, i)} {body}", th[:, b], None if true is None else true[b])
            )
    return out


def fig_theta_hat(result: SimResult) -> Figure:
    """θ̂ of the object and of every body (solid) with the true values (dashed, same colour).

    One panel per body; entries that are zero throughout (estimate and truth) are left out.
    """
    from matplotlib.lines import Line2D

    bodies = _bodies(result)
    ncols = 2 if len(bodies) > 1 else 1
    nrows = -(-len(bodies) // ncols)
    fig = Figure(figsize=(11.0, 2.4 * nrows + 1.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharex=True, squeeze=False)).ravel()
    k = _stride(result.n_samples)
    t = result.t[k]
    # 13 distinct colours (the default cycle has 10), the same parameter in every panel.
    colours = [f"C{j}" for j in range(10)] + ["#1a1a1a", "#b8860b", "#4b0082"]
    used: set[int] = set()
    for ax, (label, th, true) in zip(axes, bodies, strict=False):
        for j in range(th.shape[1]):
            if np.all(th[:, j] == 0.0) and (true is None or true[j] == 0.0):
                continue  # an identically zero parameter adds nothing but clutter
            used.add(j)
            ax.plot(t, th[k, j], color=colours[j % 13], lw=1.0)
            if true is not None and true[j] != 0.0:
                ax.axhline(true[j], color=colours[j % 13], lw=0.8, ls="--")
        _mark_events(ax, result)
        ax.set_title(label, fontsize="medium")
        ax.set_ylabel("θ̂ [SI]")
        ax.grid(True, alpha=0.3)
    for ax in axes[len(bodies) :]:
        ax.set_visible(False)
    for ax in axes[max(0, len(bodies) - ncols) : len(bodies)]:
        ax.set_xlabel("t [s]")
        ax.xaxis.set_tick_params(labelbottom=True)  # shared x hides them above an empty slot
    handles = [Line2D([], [], color=colours[j % 13], lw=1.5) for j in sorted(used)]
    fig.legend(
        handles,
        [_THETA_NAMES[j] for j in sorted(used)],
        loc="outside lower center",
        ncol=min(7, max(1, len(used))),
        fontsize="small",
    )
    fig.suptitle(_title(result, "Parameter estimates (dashed: true values)"))
    return fig


def fig_torques(result: SimResult) -> Figure:
    """Applied (saturated) actuator torques of every robot."""
    n = result.n_robots
    fig = Figure(figsize=(9.0, 2.8 * n + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True, squeeze=False)).ravel()
    k = _stride(result.n_samples)
    t = result.t[k]
    for i, (ax, tau) in enumerate(zip(axes, result.tau, strict=True)):
        names = ["τ_R (wheel)", "τ_L (wheel)", *(f"τ_{j + 1}" for j in range(tau.shape[1] - 2))]
        for j, nm in enumerate(names):
            ax.plot(t, tau[k, j], lw=1.0, label=nm)
        _mark_events(ax, result)
        ax.set_ylabel("torque [N·m]")
        ax.set_title(_robot_label(result, i), fontsize="medium")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", ncol=len(names), loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(_title(result, "Actuator torques"))
    return fig


def fig_wrenches(result: SimResult) -> Figure:
    """Grasp wrenches each robot applies to the object (solid) and their internal part
    (dashed)."""
    n = result.n_robots
    fig = Figure(figsize=(9.0, 2.8 * n + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True, squeeze=False)).ravel()
    k = _stride(result.n_samples)
    t = result.t[k]
    names = ["f_x [N]", "f_y [N]", "f_z [N]", "m_z [N·m]"]
    for i, ax in enumerate(axes):
        f = result.grasp_wrenches[k, i]
        fi = result.internal_wrenches[k, i]
        for j in range(f.shape[1]):
            nm = names[j] if j < len(names) else f"f{j}"
            ax.plot(t, f[:, j], color=f"C{j}", lw=1.0, label=nm)
            ax.plot(t, fi[:, j], color=f"C{j}", lw=0.8, ls="--")
        _mark_events(ax, result)
        ax.set_ylabel("wrench [N], [N·m]")
        ax.set_title(f"{_robot_label(result, i)} (dashed: internal part)", fontsize="medium")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", ncol=4, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(_title(result, "Grasp wrenches"))
    return fig


def fig_grasp_residual(result: SimResult) -> Figure:
    """Grasp constraint residual per robot: |position part| and |yaw part|, log scale."""
    fig = Figure(figsize=(8.0, 4.5), layout="constrained")
    ax = fig.add_subplot()
    k = _stride(result.n_samples)
    t = result.t[k]
    res = result.grasp_residual[k]
    for i in range(res.shape[1]):
        pos = np.linalg.norm(res[:, i, :3], axis=1)
        ax.semilogy(
            t,
            np.maximum(pos, _TINY),
            color=f"C{i}",
            lw=0.9,
            label=f"{_robot_label(result, i)} |position| [m]",
        )
        if res.shape[2] > 3:
            rot = np.max(np.abs(res[:, i, 3:]), axis=1)
            ax.semilogy(
                t,
                np.maximum(rot, _TINY),
                color=f"C{i}",
                lw=0.7,
                ls="--",
                label=f"{_robot_label(result, i)} |{'rotation' if res.shape[2] > 4 else 'yaw'}|"
                " [rad]",
            )
    _log_limits(ax, res)
    _mark_events(ax, result)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|residual| [m] or [rad]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small", ncol=res.shape[1], loc="lower right")
    ax.set_title(_title(result, "Grasp constraint residual"))
    return fig


def fig_load_shares(result: SimResult) -> Figure:
    """Who carries the object: each robot's vertical grasp force f_z (top) and its share
    ``f_z,i / Σ_j f_z,j`` of the total (bottom; dashed: the share the controller asked for,
    ``f_d,z,i / Σ_j f_d,z,j``), with the events marked."""
    fig = Figure(figsize=(9.0, 6.5), layout="constrained")
    ax_f, ax_s = fig.subplots(2, 1, sharex=True)
    k = _stride(result.n_samples)
    t = result.t[k]
    fz = result.grasp_wrenches[k, :, 2]
    total = np.sum(fz, axis=1)
    f_d = result.extras.get("f_d")
    fdz = None if f_d is None else np.asarray(f_d)[k, :, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        share = fz / np.where(total != 0.0, total, np.nan)[:, None]
        d_share = None
        if fdz is not None:
            d_total = np.sum(fdz, axis=1)
            d_share = fdz / np.where(d_total != 0.0, d_total, np.nan)[:, None]
    for i in range(result.n_robots):
        name = _robot_label(result, i)
        ax_f.plot(t, fz[:, i], color=f"C{i}", lw=1.0, label=name)
        ax_s.plot(t, share[:, i], color=f"C{i}", lw=1.0, label=f"{name} (measured)")
        if d_share is not None:
            ax_s.plot(t, d_share[:, i], color=f"C{i}", lw=0.8, ls="--")
    ax_f.plot(t, total, "k-", lw=0.8, label="total")
    _mark_events(ax_f, result, label=True)
    _mark_events(ax_s, result)
    ax_f.set_ylabel("f_z [N] (on the object)")
    ax_s.set_ylabel("share of Σ f_z")
    ax_s.set_xlabel("t [s]")
    for ax in (ax_f, ax_s):
        ax.grid(True, alpha=0.3)
    ax_f.legend(fontsize="small", ncol=3, loc="best")
    ax_s.set_title(
        "solid: measured (plant); dashed: asked by the controller (f_d)", fontsize="small"
    )
    fig.suptitle(_title(result, "Load shares"))
    return fig


def _true_object_mass(result: SimResult) -> tuple[FloatArray, FloatArray] | None:
    """(times, masses) of the true object mass as a step function: the scenario's mass, then
    each payload change's (``mass``, or ``mass_factor`` times the mass before)."""
    mass = result.scenario.get("payload", {}).get("mass")
    if mass is None:
        return None
    t0 = float(result.t[0]) if result.n_samples else 0.0
    times, masses = [t0], [float(mass)]
    changes = [
        e
        for e in result.meta.get("events", []) or []
        if isinstance(e, Mapping) and e.get("kind") == "payload_change"
    ]
    for ev in sorted(changes, key=lambda e: float(e["time"])):
        new = ev.get("mass")
        if new is None and ev.get("mass_factor") is not None:
            new = float(ev["mass_factor"]) * masses[-1]
        if new is not None:
            times.append(float(ev["time"]))
            masses.append(float(new))
    times.append(float(result.t[-1]) if result.n_samples else times[-1])
    masses.append(masses[-1])
    return np.array(times), np.array(masses)


def fig_object_mass(result: SimResult) -> Figure:
    """The object's estimated mass m̂_o (θ̂_o[0]) against the true mass (a step at every
    payload change; dashed: the projection bounds), with the events marked."""
    fig = Figure(figsize=(8.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    k = _stride(result.n_samples)
    ax.plot(result.t[k], result.theta_hat_object[k, 0], "C0-", lw=1.2, label="estimate m̂_o")
    truth = _true_object_mass(result)
    if truth is not None:
        ax.step(truth[0], truth[1], "k-", where="post", lw=1.0, label="true mass")
    for key in ("theta_lower_object", "theta_upper_object"):
        bound = result.extras.get(key)
        if bound is not None and np.size(bound):
            ax.axhline(float(np.asarray(bound)[0]), color="0.5", lw=0.8, ls="--")
    _mark_events(ax, result, label=True)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("object mass [kg]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", loc="best")
    ax.set_title(_title(result, "Object mass: estimate and truth (dashed: bounds)"))
    return fig


FIGURES: dict[str, Callable[[SimResult], Figure]] = {
    "fig3_path": fig_path,
    "fig4_tracking": fig_tracking,
    "fig5_errors": fig_errors,
    "errors_log": fig_errors_log,
    "theta_hat": fig_theta_hat,
    "torques": fig_torques,
    "wrenches": fig_wrenches,
    "grasp_residual": fig_grasp_residual,
}
"""Figure names and their makers (``plot_result`` writes all of them)."""

EVENT_FIGURES: dict[str, Callable[[SimResult], Figure]] = {
    "load_shares": fig_load_shares,
    "object_mass": fig_object_mass,
}
"""Figures ``plot_result`` adds for a run with events."""


DEFAULT_FORMATS = ("png",)
"""Figure formats written unless others are asked for (``--formats png,pdf`` adds PDF, which
doubles the drawing time)."""

# The figures that take longest to draw first, so that a pool of workers ends together.
_SLOWEST_FIRST = ("theta_hat", "fig3_path", "fig4_tracking", "grasp_residual", "fig5_errors")


def _solve_layout(fig: Figure) -> None:
    """Solve ``fig``'s constrained layout once, at the dpi it is saved at, and freeze it.

    ``savefig`` of a figure with a layout engine draws it twice -- once with drawing disabled
    to place the axes, once for real -- and lays it out (two passes over every axis' ticks and
    labels) inside the first. Solving the layout directly on an Agg canvas at the saving dpi
    gives the same positions (the PNG is the same pixel for pixel) without the disabled draw,
    and the frozen layout serves every further format.
    """
    engine = fig.get_layout_engine()
    if engine is None or not fig.axes:
        return
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig.set_dpi(_DPI)
    FigureCanvasAgg(fig).get_renderer()  # type: ignore[no-untyped-call]
    engine.execute(fig)
    # No engine at all (not "none", whose placeholder engine still makes savefig pre-draw):
    # the positions just solved stay. None means no engine unless the rc asks for one.
    with matplotlib.rc_context(
        {"figure.autolayout": False, "figure.constrained_layout.use": False}
    ):
        fig.set_layout_engine(None)


def _figure_bytes(fig: Figure, formats: Iterable[str]) -> list[tuple[str, bytes]]:
    """``(format, file content)`` of ``fig`` for every format."""
    _solve_layout(fig)
    out = []
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=_DPI)
        out.append((fmt, buf.getvalue()))
    return out


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``path`` through a temporary file in its folder (a reader never sees half a file)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, default_file_mode())  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _write_figure(base: Path, files: Sequence[tuple[str, bytes]]) -> list[Path]:
    base.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt, data in files:
        path = base.with_suffix(f".{fmt}")
        _write_atomic(path, data)
        out.append(path)
    return out


def save_figure(fig: Figure, base: Path, formats: Iterable[str] = DEFAULT_FORMATS) -> list[Path]:
    """Write ``fig`` as ``base.FORMAT`` for every format, each atomically."""
    return _write_figure(base, _figure_bytes(fig, formats))


def _chosen(result: SimResult, names: Iterable[str] | None) -> list[str]:
    makers = {**FIGURES, **EVENT_FIGURES}
    default = list(FIGURES) + (list(EVENT_FIGURES) if _events(result) else [])
    chosen = list(names if names is not None else default)
    for name in chosen:
        if name not in makers:
            raise ValueError(f"names: unknown figure {name!r} (allowed: {', '.join(makers)})")
    return chosen


def _draw_named(formats: tuple[str, ...], result: SimResult, name: str) -> list[tuple[str, bytes]]:
    """Figure ``name`` of ``result`` as bytes, in each format (a task of :class:`FigureDrawing`,
    in a forked worker or here)."""
    return _figure_bytes({**FIGURES, **EVENT_FIGURES}[name](result), formats)


class FigureDrawing:
    """The figures of one result being drawn, started by :func:`start_figures`.

    With more than one job the figures are drawn by worker processes forked from this one
    once the result is in memory (:class:`comanip.forked.ForkedMap`: they inherit it and
    matplotlib, already imported, so no worker imports or reads anything), while this process
    goes on -- e.g. writing the data files; :meth:`write` waits for them and writes the files.
    With one job, or where ``fork`` is not available, :meth:`write` draws them here. Either
    way each figure is drawn the same way, so the files are the same whatever the number of
    jobs.
    """

    def __init__(
        self, result: SimResult, formats: Sequence[str], names: Sequence[str], jobs: int
    ) -> None:
        self._names = list(names)
        rank = {n: r for r, n in enumerate(_SLOWEST_FIRST)}
        slowest = sorted(range(len(self._names)), key=lambda k: rank.get(self._names[k], len(rank)))
        self._drawing: ForkedMap[str, list[tuple[str, bytes]]] = ForkedMap(
            functools.partial(_draw_named, tuple(formats)), result, self._names, jobs, slowest
        )

    def write(self, directory: str | os.PathLike[str]) -> list[Path]:
        """Wait for the figures and write them into ``directory/figures``; the paths, in
        figure order.

        Raises
        ------
        OSError
            If a file cannot be written (the other workers are stopped).
        """
        out_dir = Path(directory) / "figures"
        try:
            written: list[Path] = []
            for k, name in enumerate(self._names):
                written += _write_figure(out_dir / name, self._drawing.result(k))
            return written
        finally:
            self.cancel()

    def cancel(self) -> None:
        """Stop the workers: figures not started are dropped, those being drawn finished and
        dropped (a figure takes a fraction of a second)."""
        self._drawing.cancel()


def start_figures(
    result: SimResult,
    formats: Sequence[str] = DEFAULT_FORMATS,
    names: Iterable[str] | None = None,
    jobs: int = 1,
) -> FigureDrawing:
    """Start drawing the figures of :func:`plot_result` (in ``jobs`` forked workers); write
    them with :meth:`FigureDrawing.write` (or drop them with :meth:`FigureDrawing.cancel`).

    Raises
    ------
    ValueError
        If ``jobs < 1`` or a name is not a figure.
    """
    if jobs < 1:
        raise ValueError(f"jobs: expected an integer >= 1, got {jobs}")
    chosen = _chosen(result, names) if result.n_samples else []
    return FigureDrawing(result, formats, chosen, jobs)


def plot_result(
    result: SimResult,
    directory: str | os.PathLike[str],
    formats: Sequence[str] = DEFAULT_FORMATS,
    names: Iterable[str] | None = None,
    jobs: int = 1,
) -> list[Path]:
    """Write the figures of :data:`FIGURES` -- and of :data:`EVENT_FIGURES` for a run with
    events -- (or only ``names``) into ``directory/figures``.

    Parameters
    ----------
    result : SimResult
    directory : path
        The result's folder.
    formats : sequence of str
        File formats (``png``, ``pdf``, ``svg``).
    names : iterable of str, optional
        Only these figures.
    jobs : int
        Processes drawing the figures (1: this one; more: workers forked from this one, see
        :class:`FigureDrawing`). Each figure is drawn the same way whatever ``jobs``.

    A run with no samples gets no figures. Returns the paths written, in figure order.
    """
    return start_figures(result, formats, names, jobs).write(directory)


def fig_comparison(results: Mapping[str, SimResult]) -> Figure:
    """|e| per axis and of the position for several runs (one colour per label), log scale."""
    fig = Figure(figsize=(10.0, 8.0), layout="constrained")
    axes = fig.subplots(3, 2, sharex=True).ravel()
    six = any(_is_6d(r) for r in results.values() if r.n_samples)
    # 6-DoF runs: x, y, z, the position norm and the orientation angle (angle of R_dᵀ R).
    panels = ["x", "y", "z", "position", "angle"] if six else [*AXES, "position"]
    for c, (label, res) in enumerate(results.items()):
        if res.n_samples == 0:
            continue
        k = _stride(res.n_samples)
        t = res.t[k]
        e = res.error[k]
        if six:
            series = [np.abs(e[:, j]) for j in range(3)]
            series += [np.linalg.norm(e[:, :3], axis=1), orientation_error(e)]
        else:
            series = [np.abs(e[:, j]) for j in range(min(4, e.shape[1]))]
            series.append(np.linalg.norm(e[:, :3], axis=1))
        status = "" if res.success else " (failed)"
        for ax, s in zip(axes, series, strict=False):
            ax.semilogy(t, np.maximum(s, _TINY), color=f"C{c}", lw=0.9, label=label + status)
    first_run = next((r for r in results.values() if r.n_samples), None)
    for ax, name in zip(axes, panels, strict=False):
        unit = "[rad]" if name in ("beta", "angle") else "[m]"
        ax.set_ylabel(f"|e_{'β' if name == 'beta' else name}| {unit}")
        ax.grid(True, which="both", alpha=0.3)
        lines = [ln.get_ydata() for ln in ax.get_lines()]
        if lines:
            _log_limits(ax, np.concatenate([np.asarray(v, dtype=float) for v in lines]))
        if first_run is not None:  # the same scenario: the first run's events stand for all
            _mark_events(ax, first_run)
    axes[-1].set_visible(False)
    axes[-2].set_xlabel("t [s]")
    axes[-3].set_xlabel("t [s]")
    axes[-3].xaxis.set_tick_params(labelbottom=True)  # shared x hides them above the empty slot
    axes[0].legend(fontsize="small", loc="lower right")
    first = next(iter(results.values()), None)
    fig.suptitle(f"Tracking errors by controller: {first.name if first else ''}")
    return fig


def plot_comparison(
    results: Mapping[str, SimResult],
    directory: str | os.PathLike[str],
    formats: Sequence[str] = DEFAULT_FORMATS,
) -> list[Path]:
    """Write the overlay error figure ``compare_errors`` of several runs into ``directory``."""
    return save_figure(fig_comparison(results), Path(directory) / "compare_errors", formats)
