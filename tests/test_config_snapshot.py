"""The resolved form of every built-in scenario is pinned (tests/data/resolved/*.json).

The snapshots were written by the scenario loader *before* it moved to pydantic models, so they
pin behaviour across that refactor: the same numbers (every default, every derived value, every
controller option) must keep reaching the simulation. Regenerate them only for a deliberate
change of a built-in scenario or a default, with ``python tests/test_config_snapshot.py``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

from comanip.errors import ConfigError
from comanip.scenario import (
    builtin_scenarios,
    controller_names,
    load_scenario,
    scenario_to_dict,
    with_controller,
)

SNAPSHOTS = Path(__file__).parent / "data" / "resolved"


def _resolved(name: str) -> dict[str, Any]:
    """The resolved scenario, and its controller table under every other controller (what
    ``comanip compare`` runs)."""
    sc = load_scenario(name)
    others = {}
    for controller in controller_names():
        try:
            switched, dropped = with_controller(sc, controller)
        except ConfigError as exc:
            # A controller whose defaults do not fit the scenario (e.g. 4-DoF gains on a 6-DoF
            # task) is refused; the refusal is pinned too.
            others[controller] = {"refused": str(exc)}
            continue
        others[controller] = {
            "controller": scenario_to_dict(switched)["controller"],
            "dropped": dropped,
        }
    return {"resolved": scenario_to_dict(sc), "with_controller": others}


def _canonical(value: Any) -> str:
    # repr-exact floats (json writes the shortest repr that round-trips), inf as Infinity.
    return json.dumps(value, indent=1, sort_keys=False, allow_nan=True) + "\n"


def _sorted(value: Any) -> str:
    return json.dumps(value, sort_keys=True, allow_nan=True)


@pytest.mark.parametrize("name", sorted(builtin_scenarios()))
def test_builtin_scenario_resolves_to_its_snapshot(name: str) -> None:
    # Key order within a table is not behaviour; values and their types (1.0 vs 1) are.
    expected = json.loads((SNAPSHOTS / f"{name}.json").read_text(encoding="utf-8"))
    assert _sorted(_resolved(name)) == _sorted(expected)


def test_every_builtin_scenario_has_a_snapshot() -> None:
    assert {p.stem for p in SNAPSHOTS.glob("*.json")} == set(builtin_scenarios())


if __name__ == "__main__":  # pragma: no cover - regenerates the snapshots
    SNAPSHOTS.mkdir(parents=True, exist_ok=True)
    for scenario_name in builtin_scenarios():
        (SNAPSHOTS / f"{scenario_name}.json").write_text(
            _canonical(_resolved(scenario_name)), encoding="utf-8"
        )
    sys.exit(0)
