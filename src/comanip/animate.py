"""``comanip animate``: a saved run rendered to an MP4 or a GIF with matplotlib.

The scene is the one of the browser replay (:mod:`comanip.replay`), from the same geometry
(:mod:`comanip.viz.geometry`) drawn on matplotlib 3-D axes (:mod:`comanip.viz.mpl3d`): platforms
with wheels, arm links, the object, the grasp frames, the desired (dashed) and actual object
paths, the floor; the title gives the time, the position error and the events so far. A robot
that has let go is grey.

Frames: ``round(duration × fps)`` of them, evenly spread from the first to the last recorded
instant (:func:`comanip.viz.geometry.frame_times`), so the last frame is the final pose; the file
plays at ``fps`` frames per second. MP4 (H.264) is written with the ffmpeg binary that the
``imageio-ffmpeg`` wheel ships (extra ``viz``); a GIF needs only matplotlib's ``PillowWriter``.
The progress bar is tqdm's.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path
from typing import IO, Any, cast

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from comanip.errors import ConfigError
from comanip.viz.geometry import ROBOT_COLOURS, ReplayScene, frame_times, load_scene
from comanip.viz.mpl3d import ObjectArtist, RobotArtist, axis_limits

__all__ = ["DEFAULT_FPS", "FORMATS", "AnimationFrame", "AnimationReport", "write_animation"]

DEFAULT_FPS = 25.0
FORMATS = ("mp4", "gif")
# H.264 encoders want sizes in multiples of 16 (else imageio-ffmpeg rescales with a warning).
_SIZE_PX = (960, 720)
_DPI = 100


class AnimationFrame:
    """One figure that draws the scene at any instant.

    Parameters
    ----------
    scene : ReplayScene
    size_px : (int, int)
        Width and height in pixels.
    dpi : int
    """

    def __init__(
        self, scene: ReplayScene, size_px: tuple[int, int] = _SIZE_PX, dpi: int = _DPI
    ) -> None:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        self.scene = scene
        self.fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.9)
        ax: Any = self.fig.add_subplot(projection="3d")
        self.ax = ax
        res = scene.result
        lo, hi = scene.bounds()
        z = scene.floor_z
        corners = [[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]]
        floor = Poly3DCollection([np.array(corners)], facecolor="#e9e6df", edgecolor="0.6")
        # matplotlib orders 3-D collections by one depth each: a floor spanning the scene often
        # counts as nearer than the robots standing on it and would cover them. Its depth is
        # taken at a point far below it, which is far behind everything for a view from above.
        floor.set_sort_zpos(z - 1e3 * float(np.max(hi - lo)))
        ax.add_collection3d(floor)
        self.floor = floor
        ax.plot(res.X_d[:, 0], res.X_d[:, 1], res.X_d[:, 2], "k--", lw=1.0, label="desired")
        (self.path,) = ax.plot([], [], [], "C3-", lw=1.2, label="actual")
        self.object = ObjectArtist(ax, scene.object_shape)
        self.robots = [
            RobotArtist(ax, shape, ROBOT_COLOURS[i % len(ROBOT_COLOURS)], label=scene.names[i])
            for i, shape in enumerate(scene.shapes)
        ]
        axis_limits(ax, lo, hi)
        ax.view_init(elev=22.0, azim=-55.0)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.legend(loc="upper right", fontsize="small")
        self.title = self.fig.suptitle("", fontsize="medium")
        self.time: float | None = None
        # Lines are not depth-sorted with the polygons, whose drawing order matplotlib assigns
        # at draw time (the floor first): once it is known, put the lines just above the floor
        # (else it hides them) and under the bodies (which then cover the arms' bases).
        canvas: Any = self.canvas
        canvas.draw()
        for line in ax.get_lines():
            line.set_zorder(self.floor.zorder + 0.5)

    def draw(self, time: float) -> NDArray[np.uint8]:
        """Draw the scene at ``time`` (the nearest recorded sample); returns RGB (h, w, 3)."""
        scene = self.scene
        k = scene.sample_at(time)
        res = scene.result
        for i, artist in enumerate(self.robots):
            artist.update(scene.robot_pose(i, k), released=scene.released(i, k))
        R, p = scene.object_pose(k)
        self.object.update(R, p)
        X = res.X_o[: k + 1]
        self.path.set_data_3d(X[:, 0], X[:, 1], X[:, 2])
        e_pos = float(np.linalg.norm(res.error[k, :3]))
        past = [e.label(scene.names) for e in scene.events if e.time <= res.t[k] + 1e-12]
        events = f"\n{'; '.join(past)}" if past else ""
        self.title.set_text(
            f"{res.name}: t = {res.t[k]:.3f} s of {res.t[-1]:.3f} s, |e_pos| = {e_pos:.2e} m"
            f"{events}"
        )
        self.time = float(res.t[k])
        canvas: Any = self.canvas  # matplotlib's Agg canvas is not fully annotated
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[:, :, :3])

    def tip_pixels(self) -> NDArray[np.float64]:
        """Display-pixel positions (x right, y up) where the last :meth:`draw` put every robot's
        grasp point, shape (N, 2)."""
        out = []
        for artist in self.robots:
            xs, ys = artist.tip_line().get_data()
            out.append(self.ax.transData.transform((float(xs[-1]), float(ys[-1]))))
        return np.array(out)


@dataclasses.dataclass(frozen=True)
class AnimationReport:
    """What :func:`write_animation` wrote."""

    path: Path
    n_frames: int
    fps: float
    size_px: tuple[int, int]


def _ffmpeg() -> Any:
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise ConfigError(
            "--format mp4: needs the ffmpeg of the 'imageio-ffmpeg' package, which is not "
            "installed (pip install 'comanip[viz]'; or use --format gif)"
        ) from exc
    return imageio_ffmpeg


def write_animation(
    result_dir: str | os.PathLike[str],
    fmt: str = "mp4",
    fps: float = DEFAULT_FPS,
    out: str | os.PathLike[str] | None = None,
    progress: bool | None = None,
    progress_file: IO[str] | None = None,
) -> AnimationReport:
    """Render the result saved in ``result_dir`` to a video.

    Parameters
    ----------
    result_dir : path
    fmt : {"mp4", "gif"}
    fps : float
        Frames per simulated second, which is also the playback rate.
    out : path or None
        Output file (default: ``result_dir/animation.<fmt>``).
    progress : bool or None
        Show a tqdm bar (None: only on a terminal).
    progress_file : file or None
        Where the bar goes (default: stderr).

    Raises
    ------
    ConfigError
        For an unknown format, a bad fps, an unreadable result, or a missing imageio-ffmpeg.
    """
    from tqdm import tqdm

    if fmt not in FORMATS:
        raise ConfigError(f"--format: unknown format {fmt!r} (allowed: {', '.join(FORMATS)})")
    ffmpeg = _ffmpeg() if fmt == "mp4" else None
    scene = load_scene(result_dir)
    times = frame_times(scene.result.t, fps)
    path = Path(out) if out is not None else Path(result_dir) / f"animation.{fmt}"
    path.parent.mkdir(parents=True, exist_ok=True)
    frame = AnimationFrame(scene)
    stream = progress_file if progress_file is not None else sys.stderr
    disable = (not stream.isatty()) if progress is None else not progress
    bar = tqdm(total=len(times), desc=f"animate {fmt}", unit="frame", file=stream, disable=disable)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        if ffmpeg is not None:
            w, h = frame.canvas.get_width_height()
            writer = ffmpeg.write_frames(
                str(tmp),
                (w, h),
                fps=float(fps),
                codec="libx264",
                pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p",
                quality=7,
                macro_block_size=16,
                ffmpeg_log_level="error",
            )
            writer.send(None)  # start ffmpeg
            try:
                for t in times:
                    writer.send(frame.draw(float(t)).tobytes())
                    bar.update()
            finally:
                writer.close()
        else:
            from matplotlib.animation import PillowWriter

            gif = cast(Any, PillowWriter)(fps=float(fps))  # annotated int, works with float
            with gif.saving(frame.fig, str(tmp), dpi=_DPI):
                for t in times:
                    frame.draw(float(t))
                    gif.grab_frame()
                    bar.update()
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    finally:
        bar.close()
    w, h = frame.canvas.get_width_height()
    return AnimationReport(path, len(times), float(fps), (w, h))
