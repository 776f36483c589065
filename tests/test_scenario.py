"""Scenario schema, loader, overrides, builder and the piecewise quintic trajectory."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import pydantic
import pytest

from comanip.config.kinds import (
    Choice,
    Inertia,
    Integer,
    Kind,
    Real,
    Section,
    Text,
    Vector,
    config_error,
)
from comanip.errors import ConfigError
from comanip.payload import grasp_poses
from comanip.robots import grasp_pose, li_ge_wang_2008, task_jacobian
from comanip.scenario import (
    apply_overrides,
    build,
    builtin_scenarios,
    load_scenario,
    parse_override,
    parse_scenario,
    read_raw,
    scenario_to_dict,
    schema_reference,
    with_controller,
)
from comanip.scenario.build import build_robot
from comanip.trajectories import PiecewiseQuintic

DATA = Path(__file__).parent / "data"
DOCS = Path(__file__).parent.parent / "docs" / "scenario_format.md"

EXPLICIT_ROBOT = """
[scenario]
name = "explicit"
duration = 0.01

[[robots]]
heading = 1.5707963267948966
[robots.description.platform]
wheel_radius = 0.5
half_track = 0.5
mass = 6.0
com = [1.0, 0.0, 0.0]
inertia = [10.0, 10.0, 19.0]
[robots.description.mount]
p = [1.0, 0.0, 0.0]
[[robots.description.joints]]
name = "joint1"
kind = "revolute"
axis = [0.0, 0.0, 1.0]
[[robots.description.joints]]
name = "joint2"
kind = "revolute"
axis = [0.0, -1.0, 0.0]
origin = { p = [0.0, 0.0, 1.0] }
[[robots.description.links]]
name = "link1"
mass = 1.0
com = [0.0, 0.0, 0.5]
inertia = [1.0, 1.0, 1.0]
[[robots.description.links]]
name = "link2"
mass = 1.0
com = [0.5, 0.0, 0.0]
inertia = [1.0, 1.0, 1.0]
[robots.description.tip]
p = [1.0, 0.0, 0.0]

[[robots]]
preset = "li_ge_wang_2008"
heading = 1.5707963267948966

[payload]
mass = 1.0
inertia = [1.0, 1.0, 1.0]
initial_pose = [1.0, 1.1, 1.0, 0.0]
layout = { kind = "circle", n = 2, radius = 0.5, phase = 3.141592653589793 }

[trajectory]
kind = "hold"

[controller]
name = "paper"
"""


def _raw(name: str = "good_minimal.toml") -> dict[str, object]:
    raw, _ = read_raw(DATA / name)
    return raw


# --------------------------------------------------------------------------- built-in scenario
def test_builtin_brahmi2013_is_design_section_6() -> None:
    assert "brahmi2013" in builtin_scenarios()
    sc = load_scenario("brahmi2013")
    run = sc.scenario
    assert (run.duration, run.control_period, run.plant_step, run.integrator) == (
        12.0,
        1e-3,
        1e-3,
        "rk4",
    )
    assert run.n_steps == 12000 and run.substeps == 1
    assert [r.heading for r in sc.robots] == [math.pi / 2, math.pi / 2]
    assert sc.payload.initial_pose == (1.0, 1.1, 1.0, 0.0)
    traj = sc.trajectory
    assert (traj.start, traj.end, traj.duration) == ((1.0, 1.1, 1.0, 0.0), (1.0, 5.0, 1.2, 0.0), 10)
    assert (traj.amplitude, traj.axis, traj.cycles) == (0.2, 0, 1.0)
    assert sc.controller.name == "paper"
    assert sc.controller.options["lam"] == 180.0
    assert sc.controller.options["Gamma"] == (200.0, 200.0, 200.0, 200.0)
    est = sc.estimates
    assert (est.initial_factor, est.rho, est.low, est.high, est.margin) == (0.5, 10, 0.1, 3, 0.05)


def test_brahmi2013_assembles_as_design_says() -> None:
    """DESIGN §6: axle midpoints (-0.5, 0.1) and (2.5, 0.1), arms at (-π/2, 0) and (π/2, 0)."""
    built = build(load_scenario("brahmi2013", ["scenario.duration=0.01"]))
    q1, q2 = built.initial_state.q
    np.testing.assert_allclose(q1, [-0.5, 0.1, np.pi / 2, -np.pi / 2, 0.0], atol=1e-12)
    np.testing.assert_allclose(q2, [2.5, 0.1, np.pi / 2, np.pi / 2, 0.0], atol=1e-12)
    assert np.max(np.abs(built.plant.grasp_residual(built.initial_state))) < 1e-12
    # The controller receives the scenario's period and estimates, never the table's defaults.
    assert built.controller_options["period"] == 1e-3
    obj, _ = built.controller_options["estimates"]
    np.testing.assert_allclose(obj.theta0, 0.5 * built.payload.inertia.theta())


# --------------------------------------------------------------------------- round trip
def test_resolved_scenario_round_trips_through_dict_and_json() -> None:
    sc = load_scenario("brahmi2013")
    d = scenario_to_dict(sc)
    assert parse_scenario(d) == sc
    assert parse_scenario(json.loads(json.dumps(d))) == sc
    # Everything is filled in: the plant step, names, the preset's parameters, noise seed.
    assert d["scenario"]["plant_step"] == 1e-3
    assert d["robots"][0]["parameters"]["d"] == 1.0
    assert d["noise"]["seed"] == 0
    assert "wheel_torque_limit" not in d["robots"][0]["parameters"]  # None: no TOML null


def test_defaults_are_derived_from_other_sections() -> None:
    sc = load_scenario(DATA / "good_minimal.toml", ["scenario.seed=7"])
    assert sc.scenario.plant_step == sc.scenario.control_period
    assert sc.trajectory.start == sc.payload.initial_pose
    assert sc.noise.seed == 7
    assert [r.name for r in sc.robots] == ["robot1", "robot2"]


def test_preset_parameters_reach_the_robot_and_inf_means_no_limit() -> None:
    sc = load_scenario(
        DATA / "good_minimal.toml",
        ["robots[0].parameters = { d = 0.8, joint_torque_limits = [50.0, inf] }"],
    )
    robot = build_robot(sc.robots[0], 0)
    assert robot.mount.p[0] == 0.8
    assert robot.arm.joints[0].torque_limit == 50.0
    assert robot.arm.joints[1].torque_limit is None
    # The dict form writes the limit back as inf, and parses to the same scenario.
    d = scenario_to_dict(sc)
    assert d["robots"][0]["parameters"]["joint_torque_limits"] == [50.0, math.inf]
    assert parse_scenario(d) == sc


def test_explicit_description_equals_the_preset_and_layout_equals_grasps() -> None:
    sc = parse_scenario(__import__("tomllib").loads(EXPLICIT_ROBOT))
    explicit = build_robot(sc.robots[0], 0)
    preset = li_ge_wang_2008("ref")
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, 5)
        np.testing.assert_allclose(grasp_pose(explicit, q), grasp_pose(preset, q), atol=1e-14)
        np.testing.assert_allclose(task_jacobian(explicit, q), task_jacobian(preset, q), atol=1e-14)
    for a, b in zip(explicit.body_inertias(), preset.body_inertias(), strict=True):
        np.testing.assert_allclose(a.theta(), b.theta(), atol=1e-15)
    built = build(sc)
    ref = build(load_scenario("brahmi2013", ["scenario.duration=0.01"]))
    np.testing.assert_allclose(
        grasp_poses(built.payload, [1.0, 1.1, 1.0, 0.0]),
        grasp_poses(ref.payload, [1.0, 1.1, 1.0, 0.0]),
        atol=1e-15,
    )
    for qa, qb in zip(built.initial_state.q, ref.initial_state.q, strict=True):
        np.testing.assert_allclose(qa, qb, atol=1e-12)


def test_initial_offset_and_velocity_give_a_consistent_start() -> None:
    sc = load_scenario(
        DATA / "good_minimal.toml",
        [
            "payload.initial_offset=[0.001, -0.002, 0.0005, 0.001]",
            "payload.initial_velocity=[0.01, 0.02, -0.01, 0.05]",
        ],
    )
    built = build(sc)
    st = built.initial_state
    np.testing.assert_allclose(st.X_o, [1.001, 1.098, 1.0005, 0.001], atol=1e-15)
    # Robots are assembled on the offset pose, their velocities satisfy J ζ = W^T V_o.
    assert np.max(np.abs(built.plant.grasp_residual(st))) < 1e-12
    assert np.max(np.abs(built.plant.grasp_velocity_error(st))) < 1e-12
    # The trajectory still starts at initial_pose: an initial tracking error of the offset.
    X_d, _, _ = built.trajectory.evaluate(0.0)
    np.testing.assert_allclose(X_d, [1.0, 1.1, 1.0, 0.0])


# --------------------------------------------------------------------------- overrides
@pytest.mark.parametrize(
    ("text", "key", "value"),
    [
        ("scenario.duration=2.5", "scenario.duration", 2.5),
        ("scenario.seed=3", "scenario.seed", 3),
        ("controller.Gamma=[1, 2, 3, 4]", "controller.Gamma", [1, 2, 3, 4]),
        ("controller.name=zhu", "controller.name", "zhu"),
        ('controller.name="pd"', "controller.name", "pd"),
        ("scenario.record_power_flows=true", "scenario.record_power_flows", True),
        (" noise.q = 1e-4 ", "noise.q", 1e-4),
    ],
)
def test_parse_override_reads_toml_values(text: str, key: str, value: object) -> None:
    assert parse_override(text) == (key, value)


def test_overrides_create_tables_and_index_arrays() -> None:
    raw = _raw()
    out = apply_overrides(raw, ["noise.q=0.01", "robots[1].heading=0.5", "scenario.seed=4"])
    assert out["noise"] == {"q": 0.01}
    assert out["robots"][1]["heading"] == 0.5  # type: ignore[index]
    assert "noise" not in raw  # the input is not modified
    sc = parse_scenario(out)
    assert sc.noise.q == 0.01 and sc.robots[1].heading == 0.5 and sc.noise.seed == 4


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("robots[2].heading=1", r"--set robots\[2\]\.heading: index 2 out of range \(2 entries\)"),
        ("scenario", r"expected key=value"),
        ("=3", r"empty key"),
        ("robots.x-y=1", r"bad key path segment 'x-y'"),
        ("scenario.duration.x=1", r"scenario\.duration is a value, not a table"),
    ],
)
def test_bad_overrides_are_refused(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_scenario(DATA / "good_minimal.toml", [override])


def test_overrides_are_validated_like_the_file() -> None:
    with pytest.raises(ConfigError, match=r"robots\[1\]\.heading: expected a finite number"):
        load_scenario(DATA / "good_minimal.toml", ['robots[1].heading="north"'])
    with pytest.raises(ConfigError, match=r"controller\.Gama: unknown key"):
        load_scenario(DATA / "good_minimal.toml", ["controller.Gama=1"])


def test_with_controller_keeps_only_changed_options_it_accepts() -> None:
    sc = load_scenario(DATA / "good_minimal.toml", ["controller.lam=100", "controller.Gamma=300"])
    zhu, dropped = with_controller(sc, "zhu")
    assert zhu.controller.name == "zhu"
    assert zhu.controller.options["lam"] == 100.0  # carried over
    assert dropped == ["Gamma"]  # zhu has no Γ
    fixed, dropped = with_controller(sc, "fixed")
    assert fixed.controller.options["Gamma"] == 300.0 and dropped == []
    # Defaults of the old controller do not override the new one's.
    plain, dropped = with_controller(load_scenario(DATA / "good_minimal.toml"), "pd")
    assert dropped == [] and "lam" not in plain.controller.options
    with pytest.raises(ConfigError, match="--controller: unknown value"):
        with_controller(sc, "lqr")


# --------------------------------------------------------------------------- malformed files
def _bad_files() -> list[Path]:
    return sorted(DATA.glob("bad_*.toml"))


def test_there_are_enough_malformed_files() -> None:
    assert len(_bad_files()) >= 15


@pytest.mark.parametrize("path", _bad_files(), ids=lambda p: p.stem)
def test_malformed_file_is_refused_naming_the_key(path: Path) -> None:
    m = re.search(r"^# expect: (.+)$", path.read_text(encoding="utf-8"), re.MULTILINE)
    assert m, f"{path.name} has no '# expect:' line"
    expected = m.group(1)
    with pytest.raises(ConfigError) as info:
        build(load_scenario(path))
    text = str(info.value)
    assert "\n" not in text
    # Load errors carry the file; build errors (the start pose, the models) start at the key.
    message = text.removeprefix(f"{path}: ")
    if expected.startswith("line "):
        assert "not valid TOML" in message and expected in message, text
    else:
        assert message.startswith(f"{expected}: "), text


def test_unknown_key_lists_the_allowed_keys() -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario(DATA / "bad_unknown_key.toml")
    assert "scenario.durration: unknown key (allowed: name, description, duration" in str(
        info.value
    )


def test_missing_scenario_source() -> None:
    with pytest.raises(ConfigError, match="no such scenario file, and not a built-in"):
        load_scenario("no_such_scenario")
    with pytest.raises(ConfigError, match="no such scenario file"):
        load_scenario(DATA / "missing.toml")


# --------------------------------------------------------------------------- schema kinds
def _refusal(kind: Kind, value: object) -> str:
    """The one-line message for ``x = value`` in a table whose ``x`` has ``kind``."""
    model = pydantic.create_model("M", __base__=Section, x=(Annotated[Any, kind], ...))
    with pytest.raises(pydantic.ValidationError) as info:
        model.model_validate({"x": value})
    return str(config_error(info.value, {"x": value}, model))


@pytest.mark.parametrize(
    ("kind", "value", "message"),
    [
        (Real(gt=0.0), 0, "x: expected a finite number > 0, got 0"),
        (Real(), True, "x: expected a finite number, got true"),
        (Real(), "1", 'x: expected a finite number, got "1"'),
        (Real(), math.nan, "x: expected a finite number, got nan"),
        (Real(ge=0.0, le=1.0), 1.5, "x: expected a finite number >= 0 and <= 1, got 1.5"),
        (Real(ge=1e-6, le=1e5), 1e308, "x: expected a finite number >= 1e-6 and <= 100000, got"),
        (Real(gt=0.0, le=1e9, infinite_ok=True), -math.inf, "x: expected a finite number > 0"),
        (Real(), 10**400, "x: expected a finite number, got 1000"),
        (Integer(ge=1), 1.0, "x: expected an integer >= 1, got 1.0"),
        (Integer(ge=1), 0, "x: expected an integer >= 1, got 0"),
        (Integer(ge=1), True, "x: expected an integer >= 1, got true"),
        (Choice(("a", "b")), "c", 'x: unknown value "c" (allowed: a, b)'),
        (Text(), "", 'x: expected a non-empty string of at most 1000 characters, got ""'),
        (Vector(Real(), length=3), [1, 2], "x: expected an array of 3 finite numbers, got 2"),
        (Vector(Real(), length=2), [1, "a"], 'x[1]: expected a finite number, got "a"'),
        (Inertia(1e5), [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], "x[1][0]: the inertia tensor must be"),
        (Inertia(1e5), [1, 0, 1], "x[1]: expected a finite number > 0 and <= 100000, got 0"),
        (Inertia(1e5), [1, 1e308, 1], "x[1]: expected a finite number > 0 and <= 100000, got"),
    ],
)
def test_kinds_refuse_with_path_value_and_allowed(kind: Kind, value: object, message: str) -> None:
    text = _refusal(kind, value)
    assert text.startswith(message), text
    assert "\n" not in text


def test_kinds_store_floats_and_tuples() -> None:
    assert Inertia(1e5).check([1, 2, 3]) == ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 3.0))
    full = [[2.0, 0.1, 0.0], [0.1, 2.0, 0.0], [0.0, 0.0, 3.0]]
    assert Inertia(1e5).check(full) == tuple(tuple(r) for r in full)
    stored = Vector(Real()).check([1, 2.5])
    assert stored == (1.0, 2.5) and all(type(x) is float for x in stored)
    assert Real(gt=0.0, infinite_ok=True).check(math.inf) == math.inf


# --------------------------------------------------------------------------- docs
def test_format_reference_in_docs_matches_the_schema() -> None:
    text = DOCS.read_text(encoding="utf-8")
    begin = text.index("<!-- BEGIN GENERATED REFERENCE -->")
    end = text.index("<!-- END GENERATED REFERENCE -->")
    generated = text[begin:end]
    # The section tables are exact; controller tables only need every option named (their
    # defaults belong to comanip.control).
    assert schema_reference(controllers=False).strip() in generated
    from comanip.scenario import controller_names, controller_option_defaults

    for name in controller_names():
        assert f'`[controller] name = "{name}"`' in generated
        for key in controller_option_defaults(name):
            assert f"| `{key}` |" in generated


# --------------------------------------------------------------------------- trajectory
def test_piecewise_quintic_derivatives_match_finite_differences() -> None:
    W = np.array([[0.0, 0.0, 1.0, 0.0], [0.5, 1.0, 1.2, 0.3], [0.2, 2.0, 0.9, -0.2]])
    traj = PiecewiseQuintic(W, np.array([0.5, 2.0, 3.0]))
    rng = np.random.default_rng(11)
    h = 1e-6
    for t in rng.uniform(0.0, 3.5, 40):
        _, V, A = traj.evaluate(float(t))
        Xp, Vp, _ = traj.evaluate(float(t) + h)
        Xm, Vm, _ = traj.evaluate(float(t) - h)
        np.testing.assert_allclose(V, (Xp - Xm) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(A, (Vp - Vm) / (2 * h), atol=1e-6)


def test_piecewise_quintic_passes_waypoints_at_rest_and_holds_outside() -> None:
    W = np.array([[0.0, 0.0, 1.0, 0.0], [0.5, 1.0, 1.2, 0.3], [0.2, 2.0, 0.9, -0.2]])
    T = np.array([0.5, 2.0, 3.0])
    traj = PiecewiseQuintic(W, T)
    for tj, wj in zip([0.0, *T, 9.0], [W[0], *W, W[-1]], strict=True):
        X, V, A = traj.evaluate(float(tj))
        np.testing.assert_allclose(X, wj, atol=1e-15)
        np.testing.assert_allclose(V, 0.0, atol=1e-15)
        np.testing.assert_allclose(A, 0.0, atol=1e-12)
    # C²: velocity and acceleration are continuous across a waypoint.
    eps = 1e-9
    _, V1, A1 = traj.evaluate(2.0 - eps)
    _, V2, A2 = traj.evaluate(2.0 + eps)
    np.testing.assert_allclose(V1, V2, atol=1e-7)
    np.testing.assert_allclose(A1, A2, atol=1e-6)


def test_piecewise_quintic_refuses_bad_times() -> None:
    with pytest.raises(ConfigError, match="strictly increasing"):
        PiecewiseQuintic(np.zeros((2, 4)), np.array([1.0, 1.0]))
    with pytest.raises(ConfigError, match="one time per waypoint"):
        PiecewiseQuintic(np.zeros((3, 4)), np.array([0.0, 1.0]))


def test_the_papers_printed_sign_of_gamma_is_refused_by_the_controller() -> None:
    """The paper prints -Γ s; with s = V_r - V that destabilises (DESIGN §5), and the controller
    accepts only Γ >= 0: the scenario is refused when it is read, naming the key and the range;
    the registry refuses it too when a controller is built from a plain table."""
    with pytest.raises(ConfigError, match=r"good_minimal.toml: controller\.Gamma: expected .*>= 0"):
        load_scenario(DATA / "good_minimal.toml", ["controller.Gamma=-200"])
    built = build(load_scenario(DATA / "good_minimal.toml"))
    from comanip import control

    with pytest.raises(ConfigError, match=r"^controller\.Gamma: expected .*>= 0.*got -200"):
        control.make_controller(
            "paper", built.robots, built.payload, built.trajectory, {"Gamma": -200}
        )
