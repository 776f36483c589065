"""Typed configuration: strict types, physical ranges, step-count limits, one-line messages,
the controllers' options models, and the JSON Schema of scenario files."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from comanip import control
from comanip.config.controllers import CONTROLLER_OPTION_MODELS
from comanip.errors import ConfigError
from comanip.scenario import (
    build,
    builtin_scenarios,
    controller_names,
    controller_option_defaults,
    load_scenario,
    parse_scenario,
    read_raw,
    scenario_json_schema,
    scenario_to_dict,
)
from comanip.scenario.model import MAX_CONTROL_STEPS

DATA = Path(__file__).parent / "data"
GOOD = DATA / "good_minimal.toml"


def _refusal(*overrides: str) -> str:
    with pytest.raises(ConfigError) as info:
        load_scenario(GOOD, list(overrides))
    text = str(info.value)
    assert "\n" not in text
    return text.removeprefix(f"{GOOD}: ")


# --------------------------------------------------------------------------- absurd values
@pytest.mark.parametrize(
    ("override", "key", "allowed"),
    [
        ("scenario.duration=1e308", "scenario.duration", "<= 1e6"),
        ("scenario.control_period=1e-300", "scenario.control_period", ">= 1e-6"),
        ("scenario.control_period=2.0", "scenario.control_period", "<= 1"),
        ("payload.mass=1e308", "payload.mass", "<= 100000"),
        ("payload.mass=1e-9", "payload.mass", ">= 1e-6"),
        ("payload.inertia=[1.0, 1e308, 1.0]", "payload.inertia[1]", "<= 100000"),
        (
            "payload.inertia=[[1e308, 0, 0], [0, 1, 0], [0, 0, 1]]",
            "payload.inertia[0][0]",
            "<= 100000",
        ),
        ("payload.initial_pose=[1e308, 1.1, 1.0, 0.0]", "payload.initial_pose[0]", "<= 1000"),
        ("trajectory.end=[1.0, -1e308, 1.0, 0.0]", "trajectory.end[1]", ">= -1000"),
        ("robots[1].heading=1e308", "robots[1].heading", "<= 1000"),
        ("robots[0].parameters={platform_mass = 1e308}", "robots[0].parameters.platform_mass", ""),
        ("robots[0].parameters={d = 1e308}", "robots[0].parameters.d", "<= 1000"),
        ("controller.Gamma=1e308", "controller.Gamma", "<= 1e9"),
        ("controller.Gamma=[1, 2, 3, 1e308]", "controller.Gamma[3]", "<= 1e9"),
        ("controller.lam=1e308", "controller.lam", "<= 1e6"),
        ("estimates.rho=1e308", "estimates.rho", "<= 1e9"),
        ("noise.q=1e308", "noise.q", "<= 10"),
        ("guards.max_abs=1e308", "guards.max_abs", "<= 1e12"),
        ("plant.gravity=1e308", "plant.gravity", "<= 100"),
    ],
)
def test_absurd_values_are_refused_naming_the_key_and_the_range(
    override: str, key: str, allowed: str
) -> None:
    text = _refusal(override)
    assert text.startswith(f"{key}: expected a finite number"), text
    assert allowed in text, text
    assert "got " in text


def test_integer_ranges() -> None:
    text = _refusal("scenario.record_every=1000000000")
    assert text == "scenario.record_every: expected an integer >= 1 and <= 1e8, got 1000000000"


def test_absurd_gains_of_other_controllers_are_refused() -> None:
    text = _refusal("controller={name = 'pd', Kp = 1e308}")
    assert text.startswith("controller.Kp: expected a finite number >= 0 and <= 1e9"), text
    text = _refusal("controller={name = 'zhu', K_object = [1, 2, 3, 4, 5, 1e308]}")
    assert text.startswith("controller.K_object[5]: expected a finite number"), text
    text = _refusal("controller={name = 'zhu', K_body = [1, 2, 3]}")
    assert text.startswith("controller.K_body: expected"), text
    assert "array of 6" in text and "got 3 elements" in text


def test_the_step_count_is_bounded() -> None:
    # Exactly the maximum is allowed; one control period more is not.
    ok = load_scenario(GOOD, [f"scenario.duration={MAX_CONTROL_STEPS * 1e-3}"])
    assert ok.scenario.n_steps == MAX_CONTROL_STEPS
    text = _refusal(f"scenario.duration={(MAX_CONTROL_STEPS + 1) * 1e-3}")
    assert text.startswith("scenario.duration: ") and "control steps, more than the 1e8" in text
    text = _refusal("scenario.duration=1e4", "scenario.plant_step=1e-6")
    assert text.startswith("scenario.plant_step: ") and "plant steps, more than the 1e9" in text


@pytest.mark.parametrize(
    ("event", "message"),
    [
        ("{kind = 'release', time = -1.0, robot = 0}", "expected a finite number >= 0"),
        ("{kind = 'release', time = nan, robot = 0}", "got nan"),
        ("{kind = 'release', time = inf, robot = 0}", "got inf"),
        ("{kind = 'release', time = 0.5, robot = 0}", "expected a time within the run [0, 0.1]"),
    ],
)
def test_events_at_impossible_times_are_refused(event: str, message: str) -> None:
    text = _refusal(f"events=[{event}]")
    assert text.startswith("events[0].time: "), text
    assert message in text, text


# --------------------------------------------------------------------------- strict types
@pytest.mark.parametrize(
    ("override", "key", "message"),
    [
        ("payload.mass=true", "payload.mass", "got true"),
        ('payload.mass="1.0"', "payload.mass", 'got "1.0"'),
        ("scenario.seed=1.0", "scenario.seed", "expected an integer"),
        ("scenario.seed=true", "scenario.seed", "expected an integer"),
        ("payload.task_dim=4.0", "payload.task_dim", "expected an integer"),
        ("robots[0].attached=1", "robots[0].attached", "expected true or false, got 1"),
        ("scenario.name=1", "scenario.name", "expected a non-empty string"),
        ("controller.Gamma=true", "controller.Gamma", "got true"),
        ("controller.Gamma=[1, 2, true, 4]", "controller.Gamma[2]", "got true"),
        ('controller.lam="180"', "controller.lam", 'got "180"'),
        ("payload.grasps[0].position=[0, 0, false]", "payload.grasps[0].position[2]", "got false"),
    ],
)
def test_strict_types(override: str, key: str, message: str) -> None:
    text = _refusal(override)
    assert text.startswith(f"{key}: "), text
    assert message in text, text


def test_integers_stay_integers_and_numbers_become_floats() -> None:
    sc = load_scenario(GOOD, ["scenario.duration=1", "controller.Gamma=[1, 2, 3, 4]"])
    assert type(sc.scenario.duration) is float and sc.scenario.duration == 1.0
    assert type(sc.scenario.seed) is int
    assert all(type(g) is float for g in sc.controller.options["Gamma"])


# --------------------------------------------------------------------------- messages
def test_unknown_keys_and_values_list_what_is_allowed() -> None:
    text = _refusal("payload.mas=1.0")
    assert text.startswith("payload.mas: unknown key (allowed: mass, inertia, task_dim"), text
    text = _refusal("controller.Kp=1.0")
    assert text.startswith("controller.Kp: unknown key for controller 'paper' (allowed: name,")
    text = _refusal("scenario.integrator=euler")
    assert text == 'scenario.integrator: unknown value "euler" (allowed: rk4, semi_implicit_euler)'
    text = _refusal("trajectory.kind=spline")
    assert text.startswith('trajectory.kind: unknown value "spline" (allowed: hold, piecewise')
    text = _refusal("controller.name=lqr")
    assert text == 'controller.name: unknown value "lqr" (allowed: fixed, oracle, paper, pd, zhu)'
    text = _refusal("events=[{kind = 'explode', time = 0.05}]")
    assert text.startswith('events[0].kind: unknown value "explode" (allowed: attach, payload')
    text = _refusal("events=[{time = 0.05, robot = 0}]")
    assert text == "events[0].kind: missing required key (allowed: attach, payload_change, release)"


def test_keys_inside_tagged_unions_have_no_tag_in_their_path() -> None:
    text = _refusal("trajectory.amplitude=1e308")
    assert text.startswith("trajectory.amplitude: expected a finite number"), text
    text = _refusal("events=[{kind = 'attach', time = 0.05, robot = 0, tolerance = -1.0}]")
    assert text.startswith("events[0].tolerance: expected a finite number > 0"), text
    text = _refusal("events=[{kind = 'attach', time = 0.05}]")
    assert text == "events[0].robot: missing required key (robot index (0-based))"


def test_missing_keys_say_what_they_are() -> None:
    raw, _ = read_raw(GOOD)
    del raw["payload"]["mass"]  # type: ignore[attr-defined]
    with pytest.raises(ConfigError) as info:
        parse_scenario(raw)
    assert str(info.value) == "payload.mass: missing required key (object mass, kg (1e-6 to 1e5))"


def test_long_values_are_shortened() -> None:
    text = _refusal("payload.initial_pose=[" + ", ".join(["1.0"] * 200) + "]")
    assert text.startswith("payload.initial_pose: expected an array of at least 1 finite")
    assert "got 200 elements" in text and len(text) < 250, text


def test_wrong_table_shapes() -> None:
    assert _refusal("robots=5") == "robots: expected an array of tables, got 5"
    assert _refusal("payload.layout=3").startswith("payload.layout: expected a table, got 3")
    text = _refusal("controller.period=0.002")
    assert text.startswith("controller.period: set by scenario.control_period"), text


# --------------------------------------------------------------------------- controller options
def test_every_controller_has_an_options_model_with_the_registrys_defaults() -> None:
    assert set(CONTROLLER_OPTION_MODELS) == set(control.CONTROLLERS) == set(controller_names())
    for name in controller_names():
        table = control.CONTROLLER_OPTIONS[name]
        defaults = controller_option_defaults(name)
        for key, value in table.items():
            if key == "period":
                continue
            stored = defaults[key]
            assert (list(stored) if isinstance(stored, tuple) else stored) == value, (name, key)


def test_with_controller_switches_to_the_other_options_model() -> None:
    sc = load_scenario(GOOD, ["controller.lam=90"])
    for name in controller_names():
        switched = parse_scenario(scenario_to_dict(sc) | {"controller": {"name": name}})
        assert type(switched.controller) is CONTROLLER_OPTION_MODELS[name]


def test_registry_validates_a_plain_table_through_the_options_model() -> None:
    built = build(load_scenario(GOOD))
    args = (built.robots, built.payload, built.trajectory)
    # numpy arrays (what the scenario builder passes) are accepted like lists
    c = control.make_controller("paper", *args, {"Gamma": np.array([100.0, 100.0, 100.0, 100.0])})
    assert c.period == 1e-3
    with pytest.raises(ConfigError, match=r"^controller\.lam: expected a finite number >= 0"):
        control.make_controller("zhu", *args, {"lam": -1.0})
    with pytest.raises(ConfigError, match=r"^controller\.f_int: expected shape \(2, 4\)"):
        control.make_controller("paper", *args, {"f_int": [[0.0, 0.0, 0.0, 0.0]]})
    with pytest.raises(ConfigError, match=r"^controller\.joint_damping: expected a number"):
        control.make_controller("zhu", *args, {"joint_damping": [1.0, 2.0]})


def test_a_gain_of_the_wrong_length_for_the_robots_is_refused_by_build() -> None:
    sc = load_scenario(GOOD, ["controller={name = 'zhu', joint_damping = [1.0, 2.0]}"])
    with pytest.raises(ConfigError, match=r"^controller\.joint_damping: expected a number, a list"):
        build(sc)


# --------------------------------------------------------------------------- JSON Schema
def test_json_schema_describes_sections_unions_and_ranges() -> None:
    schema = scenario_json_schema()
    json.dumps(schema)  # plain JSON
    assert set(schema["required"]) == {"scenario", "robots", "payload", "trajectory", "controller"}
    assert schema["additionalProperties"] is False
    defs = schema["$defs"]
    run = defs["RunSpec"]["properties"]
    assert run["duration"]["exclusiveMinimum"] == 0.0 and run["duration"]["maximum"] == 1e6
    assert run["integrator"]["enum"] == ["rk4", "semi_implicit_euler"]
    ctrl = schema["properties"]["controller"]
    assert ctrl["discriminator"]["propertyName"] == "name"
    assert set(ctrl["discriminator"]["mapping"]) == set(controller_names())
    traj = schema["properties"]["trajectory"]
    assert set(traj["discriminator"]["mapping"]) == {
        "quintic_sinusoid",
        "piecewise_quintic",
        "pose_waypoints",
        "hold",
    }
    assert defs["PaperOptions"]["additionalProperties"] is False
    parameters = defs["RobotSpec"]["properties"]["parameters"]
    assert parameters["additionalProperties"] is False
    assert parameters["properties"]["platform_mass"]["maximum"] == 1e5


def test_json_schema_accepts_the_keys_of_every_builtin_scenario() -> None:
    """Every key a built-in scenario file uses is a property of the schema's section."""
    defs = scenario_json_schema()["$defs"]
    sections = {
        "scenario": "RunSpec",
        "payload": "PayloadSpec",
        "estimates": "EstimatesSpec",
        "noise": "NoiseSpec",
        "plant": "PlantSpec",
        "guards": "GuardsSpec",
    }
    for name in builtin_scenarios():
        raw, _ = read_raw(name)
        for section, model in sections.items():
            for key in raw.get(section, {}):
                assert key in defs[model]["properties"], (name, section, key)
        for robot in raw["robots"]:
            assert set(robot) <= set(defs["RobotSpec"]["properties"])
        options = f"{raw['controller']['name'].capitalize()}Options".replace("Pd", "PD")
        assert set(raw["controller"]) <= set(defs[options]["properties"])


def _comanip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "comanip.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_cli_schema_prints_and_writes_the_schema(tmp_path: Path) -> None:
    proc = _comanip("schema")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == json.loads(json.dumps(scenario_json_schema()))
    out = tmp_path / "scenario.schema.json"
    proc = _comanip("schema", "--out", str(out))
    assert proc.returncode == 0 and json.loads(out.read_text(encoding="utf-8"))["properties"]
    proc = _comanip("schema", "--out", str(tmp_path / "missing" / "x.json"))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "cannot write" in proc.stderr


@pytest.mark.parametrize("path", sorted(DATA.glob("bad_range_*.toml")), ids=lambda p: p.stem)
def test_cli_validate_refuses_absurd_files_with_exit_2(path: Path) -> None:
    proc = _comanip("validate", str(path))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("comanip: error: ") and proc.stderr.count("\n") == 1
    assert "Traceback" not in proc.stderr


# --------------------------------------------------------------------------- speed
def test_validating_the_builtin_scenario_is_fast() -> None:
    raw, _ = read_raw("brahmi2013")
    parse_scenario(raw)
    start = time.perf_counter()
    for _ in range(20):
        parse_scenario(raw)
    per_parse = (time.perf_counter() - start) / 20
    # Measured about 1 ms on the reference machine; 50 ms leaves room for a loaded CI box.
    assert per_parse < 0.05, per_parse
