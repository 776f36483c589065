"""comanip replay: the scene rebuilt from a saved result, the page, and the page in Chromium."""

from __future__ import annotations

import base64
import io
import json
import os
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from _viz_runs import RELEASE_TIME, RELEASED_ROBOT, result_dir
from comanip.cli import main
from comanip.errors import ConfigError
from comanip.replay import render_page, replay_data, write_replay
from comanip.robots.kinematics import grasp_pose
from comanip.viz.chromium import Chromium, find_chromium
from comanip.viz.geometry import frame_times, load_scene


@pytest.fixture(scope="session")
def brahmi_dir() -> Path:
    return result_dir("brahmi2013")


@pytest.fixture(scope="session")
def fails_dir() -> Path:
    return result_dir("three_robots_one_fails")


@pytest.fixture(scope="session")
def brahmi_page(brahmi_dir: Path) -> Path:
    return write_replay(brahmi_dir)


@pytest.fixture(scope="session")
def fails_page(fails_dir: Path) -> Path:
    return write_replay(fails_dir)


def _f32(b64: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), dtype="<f4")


# ----------------------------------------------------------------------------- geometry
def test_frame_times_span_the_run_at_the_rate() -> None:
    t = np.linspace(0.0, 12.0, 12001)
    ft = frame_times(t, 30.0)
    assert len(ft) == 360
    assert ft[0] == 0.0 and ft[-1] == 12.0
    with pytest.raises(ConfigError, match="--fps"):
        frame_times(t, 0.0)
    with pytest.raises(ConfigError, match="samples"):
        frame_times(t[:1], 30.0)


def test_scene_tips_are_the_recorded_grasp_points(brahmi_dir: Path) -> None:
    """Kinematics on the saved q puts every tip on the grasp point of the saved object pose."""
    scene = load_scene(brahmi_dir)
    res = scene.result
    for k in (0, res.n_samples // 2, res.n_samples - 1):
        grasps = scene.grasp_points(k)
        for i in range(scene.n_robots):
            pose = scene.robot_pose(i, k)
            np.testing.assert_allclose(pose.tip, grasps[i], atol=1e-4)
            # the chain of points ends at the kinematics' grasp frame
            np.testing.assert_allclose(pose.tip, grasp_pose(scene.robots[i], res.q[i][k])[:3])
    # The platform moved: the recorded run is not a still picture.
    assert np.linalg.norm(res.q[0][-1, :2] - res.q[0][0, :2]) > 0.3


def test_scene_knows_the_release(fails_dir: Path) -> None:
    scene = load_scene(fails_dir)
    assert [(e.kind, e.robot) for e in scene.events] == [("release", RELEASED_ROBOT)]
    assert scene.events[0].time == pytest.approx(RELEASE_TIME)
    before = scene.sample_at(RELEASE_TIME - 0.05)
    after = scene.sample_at(RELEASE_TIME + 0.05)
    assert not scene.released(RELEASED_ROBOT, before)
    assert scene.released(RELEASED_ROBOT, after)
    assert not scene.released(0, after)


# ----------------------------------------------------------------------------- the page
def test_page_data_has_a_frame_per_instant(brahmi_dir: Path) -> None:
    scene = load_scene(brahmi_dir)
    data = replay_data(scene, fps=40.0)
    duration = float(scene.result.t[-1] - scene.result.t[0])
    n = data["n_frames"]
    assert n == round(duration * 40.0)
    assert len(_f32(data["times_b64"])) == n
    for r, robot in zip(data["robots"], scene.robots, strict=True):
        assert len(_f32(r["base_b64"])) == 7 * n
        assert r["n_points"] == robot.n_joints + 2
        assert len(_f32(r["points_b64"])) == 3 * r["n_points"] * n
    last = _f32(data["robots"][0]["points_b64"]).reshape(n, -1, 3)[-1, -1]
    np.testing.assert_allclose(last, scene.grasp_points(scene.result.n_samples - 1)[0], atol=1e-4)
    assert len(_f32(data["error_b64"])) == n * scene.result.error.shape[1]


def test_page_is_self_contained(brahmi_page: Path) -> None:
    text = brahmi_page.read_text(encoding="utf-8")
    assert "MeshCat" in text  # the viewer is inlined...
    assert not re.search(r"<script[^>]*\bsrc=", text)  # ...and nothing is loaded
    assert not re.search(r"<link[^>]*\bhref=", text)
    assert not re.search(r"(?:src|href)\s*=\s*[\"']https?:", text)
    assert "__COMANIP_DATA__" not in text and "/*COMANIP_VIEWER_JS*/" not in text
    data = re.search(
        r'<script id="comanip-data" type="application/json">(.*?)</script>', text, re.S
    )
    assert data is not None
    assert json.loads(data.group(1))["title"].startswith("brahmi2013")


def test_twelve_seconds_of_frames_stay_small(brahmi_dir: Path) -> None:
    """A 12 s run at the default 50 fps has 600 frames: the short run written with 600 frames
    has the same arrays, so the same size."""
    scene = load_scene(brahmi_dir)
    duration = float(scene.result.t[-1] - scene.result.t[0])
    page = render_page(scene, fps=600 / duration)
    assert len(page.encode("utf-8")) < 20e6


def test_cli_replay_writes_the_file(brahmi_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.html"
    stdout = io.StringIO()
    code = main(["replay", str(brahmi_dir), "--out", str(out), "--fps", "20"], stdout=stdout)
    assert code == 0
    assert out.is_file() and str(out) in stdout.getvalue()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["replay", "{missing}"], "not a comanip result directory"),
        (["replay", "{result}", "--fps", "0"], "--fps"),
    ],
)
def test_cli_replay_errors_exit_2(
    args: list[str], message: str, brahmi_dir: Path, tmp_path: Path
) -> None:
    argv = [a.format(missing=tmp_path / "nothing", result=brahmi_dir) for a in args]
    err = io.StringIO()
    assert main(argv, stdout=io.StringIO(), stderr=err) == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and message in lines[0]


def test_replay_without_meshcat_says_what_to_install(
    brahmi_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "meshcat" else real(name, *a)
    )
    with pytest.raises(ConfigError, match=r"comanip\[viz\]"):
        write_replay(brahmi_dir, brahmi_dir / "never.html")
    assert not (brahmi_dir / "never.html").exists()


# ----------------------------------------------------------------------------- in Chromium
READY = "window.comanipReplay && window.comanipReplay.ready"


@pytest.fixture(scope="module")
def browser() -> Iterator[Chromium]:
    if find_chromium() is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is missing (the Makefile's test targets install it)")
        pytest.skip("no Chromium on this machine (make test installs Debian's chromium)")
    with Chromium(1000, 700) as b:
        yield b


def _pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def test_page_loads_clean_and_shows_the_motion(browser: Chromium, brahmi_page: Path) -> None:
    """Acceptance 1: no console error with the network off, a non-blank canvas, and the frame at
    t = T differs from the frame at t = 0."""
    url = brahmi_page.resolve().as_uri()
    browser.console_errors.clear()
    browser.open(url + "#t=0", READY)
    assert browser.evaluate("comanipReplay.frame") == 0
    assert browser.evaluate("comanipReplay.playing") is False  # a #t= link opens paused
    first = _pixels(browser.screenshot())
    T = browser.evaluate("comanipReplay.times[comanipReplay.times.length - 1]")
    browser.evaluate(f"location.hash = 't={T}'")
    browser.wait_for("comanipReplay.frame === comanipReplay.times.length - 1", timeout=20)
    browser.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    last = _pixels(browser.screenshot())
    assert browser.console_errors == []
    # The 3-D view is the page's canvas; the overlay and the controls are HTML over it.
    canvas = browser.evaluate(
        "(() => { const r = document.querySelector('#meshcat-pane canvas')"
        ".getBoundingClientRect(); return [r.width, r.height]; })()"
    )
    assert canvas[0] > 500 and canvas[1] > 400
    assert first.std(axis=(0, 1)).max() > 10.0  # not blank: shapes, floor, sky
    changed = np.abs(last - first).max(axis=2) > 30.0
    assert changed.mean() > 0.01, "the robots moved 0.5 m but the picture did not change"


def test_page_marks_the_release_and_greys_the_robot(browser: Chromium, fails_page: Path) -> None:
    """Acceptance 2: the release is on the slider, and the robot is drawn differently after."""
    browser.console_errors.clear()
    browser.open(fails_page.resolve().as_uri() + f"#t={RELEASE_TIME - 0.05}", READY)
    markers = browser.evaluate(
        "Array.from(document.querySelectorAll('.event-marker')).map(m => "
        "({kind: m.dataset.kind, time: +m.dataset.time, robot: +m.dataset.robot, "
        "fraction: +m.dataset.fraction, title: m.title}))"
    )
    assert len(markers) == 1
    m = markers[0]
    assert m["kind"] == "release" and m["robot"] == RELEASED_ROBOT
    assert m["time"] == pytest.approx(RELEASE_TIME)
    times = browser.evaluate("comanipReplay.times")
    assert m["fraction"] == pytest.approx((RELEASE_TIME - times[0]) / (times[-1] - times[0]))
    before = browser.evaluate(f"comanipReplay.appearance({RELEASED_ROBOT})")
    other_before = browser.evaluate("comanipReplay.appearance(0)")
    shot_before = _pixels(browser.screenshot())
    browser.evaluate(f"comanipReplay.seek({RELEASE_TIME + 0.05})")
    after = browser.evaluate(f"comanipReplay.appearance({RELEASED_ROBOT})")
    other_after = browser.evaluate("comanipReplay.appearance(0)")
    assert before["released"] is False and after["released"] is True
    assert after["color"] != before["color"] and after["opacity"] < before["opacity"]
    assert after["graspVisible"] is False
    assert other_after == other_before  # the robots that hold on look the same
    browser.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    shot_after = _pixels(browser.screenshot())
    assert (np.abs(shot_after - shot_before).max(axis=2) > 30.0).mean() > 0.001
    text = browser.evaluate("document.getElementById('robots').textContent")
    assert "released" in text
    assert browser.console_errors == []


def test_driver_sees_errors_and_no_network(browser: Chromium, tmp_path: Path) -> None:
    """The checks above could fail: a console error, an uncaught exception and a request to the
    network (which must not get through) are all reported."""
    page = tmp_path / "bad.html"
    page.write_text(
        "<html><body><script>"
        "console.error('boom');"
        "window.fetched = 'pending';"
        "fetch('http://example.com/x.js').then(() => { window.fetched = 'yes'; },"
        " () => { window.fetched = 'no'; });"
        "setTimeout(() => { throw new Error('late'); }, 0);"
        "</script></body></html>",
        encoding="utf-8",
    )
    browser.console_errors.clear()
    browser.open(page.resolve().as_uri(), "window.fetched !== 'pending'")
    assert browser.evaluate("window.fetched") == "no"
    browser.wait_for("true")
    joined = " | ".join(browser.console_errors)
    assert "boom" in joined and "late" in joined


@pytest.mark.slow
def test_shipped_scenario_shows_the_release_at_5_s(browser: Chromium) -> None:
    """Acceptance 2 on three_robots_one_fails as shipped (release of robot 1 at 5 s)."""
    page = write_replay(result_dir("three_robots_one_fails_5s"))
    browser.console_errors.clear()
    browser.open(page.resolve().as_uri() + "#t=4.9", READY)
    marker = browser.evaluate(
        "(() => { const m = document.querySelector('.event-marker.event-release');"
        " return m && [+m.dataset.time, +m.dataset.robot]; })()"
    )
    assert marker == [pytest.approx(5.0), RELEASED_ROBOT]
    assert browser.evaluate(f"comanipReplay.appearance({RELEASED_ROBOT}).released") is False
    browser.evaluate("comanipReplay.seek(5.1)")
    after = browser.evaluate(f"comanipReplay.appearance({RELEASED_ROBOT})")
    assert after["released"] is True and after["opacity"] < 1.0
    assert browser.evaluate("comanipReplay.appearance(0).released") is False
    assert browser.console_errors == []


def test_a_diverged_run_freezes_on_its_last_finite_sample(brahmi_dir: Path) -> None:
    import dataclasses

    from comanip.results import load_result
    from comanip.viz.geometry import scene_from_result

    res = load_result(brahmi_dir)
    n = res.n_samples
    q0 = res.q[0].copy()
    q0[n - 10 :] = np.nan
    X_o = res.X_o.copy()
    X_o[n - 5 :] = np.inf
    broken = dataclasses.replace(res, q=(q0, *res.q[1:]), X_o=X_o, success=False)
    scene = scene_from_result(broken)
    assert scene.sample_at(float(res.t[-1])) == n - 11
    assert scene.sample_at(float(res.t[n - 12])) == n - 12
    data = replay_data(scene, fps=20.0)
    assert data["title"].endswith("(FAILED)")
    assert np.all(np.isfinite(_f32(data["robots"][0]["base_b64"])))
    assert np.all(np.isfinite(_f32(data["object"]["pose_b64"])))
