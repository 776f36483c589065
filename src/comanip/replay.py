"""``comanip replay``: one self-contained HTML file that animates a saved run in 3-D.

The page shows the platforms with their wheels, the arm links, the object, the grasp frames, the
desired (dashed) and actual object paths and the floor; it has play/pause, a speed choice, a time
slider with the events (release, attach, payload change) marked on it, camera orbit (drag; wheel
to zoom), and an overlay of the tracking error at the current time. A robot that has let go is
drawn grey and see-through, and without its grasp frame, from its release until it attaches again.
``replay.html#t=5.2`` opens paused at t = 5.2 s.

Viewer library: the three.js scene of MeshCat (``meshcat`` on PyPI, the viewer Pinocchio's
``MeshcatVisualizer`` and Drake use). Its wheel ships the viewer as ONE pre-built, minified file,
``meshcat/viewer/dist/main.min.js`` (about 0.85 MB: three.js r132, its OrbitControls and the
MeshCat scene tree, lights and camera), which exports both the ``Viewer`` and ``THREE``. That file
is inlined here, so the page needs no server and no network. Why MeshCat: it is the robotics
viewer of this stack (Pinocchio's), it is packaged on PyPI (the only registries reachable at
install time are package registries, and a Python user installs with pip), and the file it ships
is a complete, tested three.js application rather than loose modules to bundle; we use its scene
and camera and add our own meshes and controls through its ``THREE``.

Data. Robot poses are computed here with the project's own kinematics
(:mod:`comanip.viz.geometry`) from the recorded q and the scenario in ``meta.json``. The run is
resampled at ``fps`` frames per simulated second (default 50; the nearest recorded sample to each
frame instant) and every array is stored as little-endian float32 in base64: a 12 s run with two
robots is about 1 MB, nearly all of it the viewer.
"""

from __future__ import annotations

import base64
import html
import importlib.resources
import importlib.util
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from comanip.errors import ConfigError
from comanip.results import AXES
from comanip.viz.geometry import (
    ROBOT_COLOURS,
    ReplayScene,
    frame_times,
    load_scene,
    shape_json,
)

__all__ = [
    "DEFAULT_FPS",
    "replay_data",
    "viewer_script",
    "write_replay",
]

DEFAULT_FPS = 50.0
_VIEWER_FILE = ("viewer", "dist", "main.min.js")


def viewer_script() -> str:
    """The text of MeshCat's bundled viewer (``meshcat/viewer/dist/main.min.js``).

    The package is located without importing it (importing meshcat would start IPython and
    ZeroMQ machinery that a file writer does not need).

    Raises
    ------
    ConfigError
        If the ``meshcat`` package (extra ``viz``) is not installed or lacks the file.
    """
    spec = importlib.util.find_spec("meshcat")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError(
            "replay: needs the viewer of the 'meshcat' package, which is not installed "
            "(pip install 'comanip[viz]')"
        )
    path = Path(next(iter(spec.submodule_search_locations))).joinpath(*_VIEWER_FILE)
    if not path.is_file():
        raise ConfigError(f"replay: meshcat is installed but has no viewer file {path}")
    return path.read_text(encoding="utf-8")


def _b64(a: NDArray[Any], dtype: str = "<f4") -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def _quat(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """(x, y, z, w) of rotation matrices ``R`` (shape (n, 3, 3)), three.js's order.

    Shepperd's method, branch for branch the one of ``scipy.spatial.transform.Rotation
    .from_matrix(R).as_quat()`` (the largest of the diagonal entries and the trace picks the
    component computed from it, so the same sign of the quaternion), written here so that a
    replay does not import ``scipy.spatial`` (about half a second).
    """
    m = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    decision = np.column_stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], trace])
    choice = np.argmax(decision, axis=1)
    q = np.empty((m.shape[0], 4))
    on_trace = choice == 3
    t = np.nonzero(on_trace)[0]
    q[t, 0] = m[t, 2, 1] - m[t, 1, 2]
    q[t, 1] = m[t, 0, 2] - m[t, 2, 0]
    q[t, 2] = m[t, 1, 0] - m[t, 0, 1]
    q[t, 3] = 1.0 + trace[t]
    d = np.nonzero(~on_trace)[0]
    i = choice[d]
    j = (i + 1) % 3
    k = (j + 1) % 3
    q[d, i] = 1.0 - trace[d] + 2.0 * m[d, i, i]
    q[d, j] = m[d, j, i] + m[d, i, j]
    q[d, k] = m[d, k, i] + m[d, i, k]
    q[d, 3] = m[d, k, j] - m[d, j, k]
    return np.asarray(q / np.linalg.norm(q, axis=1, keepdims=True))


def replay_data(scene: ReplayScene, fps: float = DEFAULT_FPS) -> dict[str, Any]:
    """The JSON document the page reads: frames of every robot, the object, paths and errors.

    Parameters
    ----------
    scene : ReplayScene
    fps : float
        Frames per simulated second.

    Raises
    ------
    ConfigError
        If fps is not positive.
    """
    res = scene.result
    times = frame_times(res.t, fps)
    samples = np.array([scene.sample_at(float(t)) for t in times])
    names = scene.names
    robots = []
    for i, (robot, shape) in enumerate(zip(scene.robots, scene.shapes, strict=True)):
        poses = [scene.robot_pose(i, int(k)) for k in samples]
        base = np.column_stack(
            [
                np.array([p.platform_p for p in poses]),
                _quat(np.array([p.platform_R for p in poses])),
            ]
        )
        points = np.array([p.points for p in poses])
        robots.append(
            {
                "name": names[i],
                "color": ROBOT_COLOURS[i % len(ROBOT_COLOURS)],
                "shape": shape.to_json(),
                "n_points": int(points.shape[1]),
                "base_b64": _b64(base),
                "points_b64": _b64(points),
                "grasp_quat_b64": _b64(_quat(np.array([p.grasp_R for p in poses]))),
                "attached_b64": _b64(scene.attached[samples, i], "u1"),
                "joints": robot.n_joints,
            }
        )
    obj = [scene.object_pose(int(k)) for k in samples]
    object_pose = np.column_stack(
        [np.array([p for _, p in obj]), _quat(np.array([R for R, _ in obj]))]
    )
    k_err = res.error.shape[1]
    error_names = (
        [f"e_{a} [{'rad' if a == 'beta' else 'm'}]".replace("beta", "β") for a in AXES]
        if k_err == 4
        else ["e_x [m]", "e_y [m]", "e_z [m]", "e_rx [rad]", "e_ry [rad]", "e_rz [rad]"]
    )
    lo, hi = scene.bounds()
    status = "" if res.success else " (FAILED)"
    ctrl = f", controller {res.controller}" if res.controller else ""
    return {
        "title": f"{res.name}{ctrl}{status}",
        "n_frames": len(times),
        "times_b64": _b64(times),
        "fps": float(fps),
        "floor_z": scene.floor_z,
        "bounds": [[float(v) for v in lo], [float(v) for v in hi]],
        "robots": robots,
        "object": {
            "shape": shape_json(scene.object_shape),
            "pose_b64": _b64(object_pose),
        },
        "desired_path_b64": _b64(res.X_d[samples, :3]),
        "actual_path_b64": _b64(res.X_o[samples, :3]),
        "error_b64": _b64(res.error[samples]),
        "error_names": error_names,
        "events": [
            {"time": e.time, "kind": e.kind, "robot": e.robot, "label": e.label(names)}
            for e in scene.events
        ],
    }


def _script_safe(text: str) -> str:
    """Text that cannot end its <script> element early."""
    return text.replace("</", "<\\/")


def render_page(scene: ReplayScene, fps: float = DEFAULT_FPS) -> str:
    """The whole page as text (see :func:`write_replay`)."""
    template = (
        importlib.resources.files("comanip.viz")
        .joinpath("replay_page.html")
        .read_text(encoding="utf-8")
    )
    data = replay_data(scene, fps)
    viewer = viewer_script()
    if "</script" in viewer.lower():  # pragma: no cover - the shipped file has none
        raise ConfigError("replay: meshcat's viewer file contains '</script' and cannot be inlined")
    page = template.replace("__COMANIP_TITLE__", html.escape(f"comanip replay: {data['title']}"))
    page = page.replace("__COMANIP_DATA__", _script_safe(json.dumps(data, separators=(",", ":"))))
    # Last, so that nothing in the viewer's text is taken for a placeholder.
    return page.replace("/*COMANIP_VIEWER_JS*/", viewer)


def write_replay(
    result_dir: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    fps: float = DEFAULT_FPS,
) -> Path:
    """Write ``replay.html`` for the result saved in ``result_dir``.

    Parameters
    ----------
    result_dir : path
        A directory written by :func:`comanip.results.save_result`.
    out : path or None
        Output file (default: ``result_dir/replay.html``).
    fps : float
        Frames per simulated second.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ConfigError
        If the result cannot be read or rebuilt, fps is not positive, or meshcat is missing.
    """
    scene = load_scene(result_dir)
    text = render_page(scene, fps)
    path = Path(out) if out is not None else Path(result_dir) / "replay.html"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path
