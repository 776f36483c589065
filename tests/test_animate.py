"""comanip animate and the robots of Fig. 3: the shared drawing on matplotlib 3-D axes."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_hex
from PIL import Image

from _viz_runs import RELEASE_TIME, RELEASED_ROBOT, result_dir
from comanip.animate import AnimationFrame, write_animation
from comanip.cli import main
from comanip.plots import _figure_instants, fig_path
from comanip.results import load_result
from comanip.viz.geometry import ROBOT_COLOURS, load_scene
from comanip.viz.mpl3d import RELEASED_COLOUR


@pytest.fixture(scope="session")
def brahmi_dir() -> Path:
    return result_dir("brahmi2013")


@pytest.fixture(scope="session")
def fails_dir() -> Path:
    return result_dir("three_robots_one_fails")


def _duration(directory: Path) -> float:
    t = load_result(directory).t
    return float(t[-1] - t[0])


def test_gif_has_duration_times_fps_frames(brahmi_dir: Path, tmp_path: Path) -> None:
    fps = 10.0
    report = write_animation(brahmi_dir, "gif", fps=fps, out=tmp_path / "a.gif", progress=False)
    with Image.open(report.path) as im:
        n = im.n_frames
        durations = []
        for k in range(n):
            im.seek(k)
            durations.append(im.info["duration"])
    assert n == report.n_frames == round(_duration(brahmi_dir) * fps)
    assert all(d == pytest.approx(1000.0 / fps, abs=10) for d in durations)


def test_mp4_has_duration_times_fps_frames(fails_dir: Path, tmp_path: Path) -> None:
    import imageio_ffmpeg

    fps = 20.0
    err = io.StringIO()
    report = write_animation(
        fails_dir, "mp4", fps=fps, out=tmp_path / "a.mp4", progress=True, progress_file=err
    )
    reader = imageio_ffmpeg.read_frames(str(report.path))
    meta = next(reader)
    n = sum(1 for _ in reader)
    assert n == report.n_frames == round(_duration(fails_dir) * fps)
    assert meta["fps"] == pytest.approx(fps)
    assert tuple(meta["size"]) == report.size_px
    assert f"{n}/{n}" in err.getvalue()  # the tqdm bar ran to the end


def _projected(frame: AnimationFrame, points: np.ndarray) -> np.ndarray:
    """Display pixels of 3-D points under the axes' current projection."""
    from mpl_toolkits.mplot3d import proj3d

    xs, ys, _ = proj3d.proj_transform(points[:, 0], points[:, 1], points[:, 2], frame.ax.get_proj())
    return np.asarray(frame.ax.transData.transform(np.column_stack([xs, ys])))


def test_last_frame_puts_the_tips_on_the_recorded_grasp_points(brahmi_dir: Path) -> None:
    """Acceptance 3: the robot tips of the last frame (from q through the kinematics) are within
    a pixel of the recorded grasp points (from the object pose) projected the same way."""
    scene = load_scene(brahmi_dir)
    frame = AnimationFrame(scene)
    frame.draw(float(scene.result.t[-1]))
    k = scene.result.n_samples - 1
    drawn = frame.tip_pixels()
    expected = _projected(frame, scene.grasp_points(k))
    error = np.linalg.norm(drawn - expected, axis=1)
    assert error.max() < 1.0, error
    # Not trivially true: the tips are apart on the picture, and the start frame's tips differ.
    assert np.linalg.norm(drawn[0] - drawn[1]) > 50.0
    frame.draw(float(scene.result.t[0]))
    assert np.linalg.norm(frame.tip_pixels() - drawn, axis=1).min() > 5.0


def test_animation_greys_the_released_robot(fails_dir: Path) -> None:
    scene = load_scene(fails_dir)
    frame = AnimationFrame(scene)
    frame.draw(RELEASE_TIME - 0.05)
    arm = frame.robots[RELEASED_ROBOT].tip_line()
    assert to_hex(arm.get_color()) == ROBOT_COLOURS[RELEASED_ROBOT]
    frame.draw(RELEASE_TIME + 0.05)
    assert to_hex(arm.get_color()) == RELEASED_COLOUR
    assert to_hex(frame.robots[0].tip_line().get_color()) == ROBOT_COLOURS[0]
    assert "release" in frame.title.get_text()


def test_cli_animate(brahmi_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "v.gif"
    stdout = io.StringIO()
    argv = ["--quiet", "animate", str(brahmi_dir), "--format", "gif", "--fps", "5"]
    code = main([*argv, "--out", str(out)], stdout=stdout, stderr=io.StringIO())
    assert code == 0 and out.is_file()
    assert f"{round(_duration(brahmi_dir) * 5)} frames" in stdout.getvalue()
    err = io.StringIO()
    code = main(["animate", str(brahmi_dir), "--format", "avi"], stdout=stdout, stderr=err)
    assert code == 2 and "--format" in err.getvalue() and "mp4, gif" in err.getvalue()


def _line_colours(fig: object) -> list[str]:
    ax = fig.axes[0]  # type: ignore[attr-defined]
    return [to_hex(line.get_color()) for line in ax.get_lines()]


def test_fig3_draws_the_robots_at_the_instants(fails_dir: Path, brahmi_dir: Path) -> None:
    result = load_result(fails_dir)
    instants = _figure_instants(result)
    assert instants[0] == result.t[0] and instants[-1] == result.t[-1]
    assert any(abs(t - RELEASE_TIME) < 1e-9 for t in instants)
    fig = fig_path(result)
    labels = [t.get_text() for t in fig.axes[0].texts]
    assert len(labels) == len(instants)  # one time label per drawn instant
    colours = _line_colours(fig)
    # The released robot is grey at the instants after its release and in colour before.
    assert RELEASED_COLOUR in colours
    assert ROBOT_COLOURS[RELEASED_ROBOT] in colours
    # A run without events has no grey robot.
    assert RELEASED_COLOUR not in _line_colours(fig_path(load_result(brahmi_dir)))
