r"""Controllers by name, built from a scenario's option table.

``CONTROLLERS[name](robots, payload, trajectory, options, truth=None) -> Controller`` for
``name`` in ``"paper"``, ``"zhu"``, ``"fixed"``, ``"oracle"``, ``"pd"``.

``options`` holds

* the scenario's controller table: the keys of :data:`CONTROLLER_OPTIONS` ``[name]`` (the
  defaults of the controller's options model in :mod:`comanip.config.controllers`, plus
  ``period``). The table is validated by that model -- types, ranges and the shapes that need
  no robots, one place for the scenario loader and this registry -- and the factories then read
  typed values; they check only the lengths the robots fix, and name ``controller.<key>``;
* optionally ``estimates`` -- ``(object BodyEstimate, per-robot tuples of BodyEstimate)`` as
  built by :func:`~comanip.control.base.estimates_from_truth` -- used as given; without it the
  estimates are built from the true parameters with the keys of :data:`ESTIMATE_OPTIONS`
  (``initial_factor`` 0.5, ``rho`` 10, ``low`` 0.1, ``high`` 3.0, ``margin`` 0.05: DESIGN §5);
  giving both is an error;
* optionally ``truth`` (a :class:`~comanip.control.base.TruthEstimates`, when not passed as the
  fifth argument), ``load_weights`` (α_i, one per robot, default equal) and ``f_int`` (internal
  wrench setpoint, N rows of k, default 0).

Any other key raises :class:`~comanip.errors.ConfigError` naming it and the allowed keys. The
true parameters (argument, else ``options["truth"]``, else read from the descriptions -- the
factory acts as a scenario builder here) serve only to build the default estimates and the
``oracle``; no controller reads them afterwards.

Table keys
----------
``paper``, ``fixed``, ``oracle``: ``period`` (s, 1e-3), ``lam`` (λ of eq. 9, 180), ``Gamma``
(the diagonal of Γ_i: a number, k values for every robot, or N lists of k; default the paper's
(200, 200, 200, 200), which stands for (200, 200, 200, 20, 20, 20) in the 6-DoF task: see
:data:`~comanip.config.controllers.GAMMA_6DOF`), ``max_condition`` (largest accepted condition
number of a task Jacobian, 1e8), ``gravity`` (9.81), ``feedback_sign`` (+1; -1 is the paper's
printed, destabilising ``- Γ s`` of eq. 23, kept to demonstrate the sign error),
``internal_force_gain`` (0: off; κ_f in (0, 1] adds an integral feedback of the measured grasp
wrenches' internal part, not in the paper: :class:`~comanip.control.vdc.VDCSettings`).
``fixed`` ignores ρ (no adaptation); ``oracle`` ignores θ̂(0) and ρ.

Redundant robots (more velocity coordinates than the task) in the 6-DoF task, every VDC
controller (the compiled 4-DoF step ignores them: docs/deviations.md (e)): ``posture``
(the arm posture of the null-space velocity: a number, one value per arm joint for every robot,
or N such lists; default the start configuration's arm joints), ``posture_gain`` (K_n, 1/s,
default 1: a time constant of 1 s, far slower than the task's λ = 180 1/s, so the self-motion
does not compete with tracking), ``null_damping`` (the rate c of the self-motion damping
``c M̂ N_M (ζ_r - ζ)``, 1/s, default 20: c T = 0.02 at 1 ms, far inside the zero-order hold's
limit c T < 2; it damps the self-motion that Γ s_i cannot see).
They have no effect on a robot whose task Jacobian is square (the reference robot).

``zhu``: ``period``, ``lam``, ``max_condition``, ``gravity`` as above; ``K_object`` (a number or
6 values: the diagonal of K_o on the object's body-frame velocity error, default 200),
``K_body`` (a number or 6 values for every body of every robot, default 200),
``joint_damping`` (a number, or one value per reduced velocity coordinate (v, ω, q̇_1..n) or N
such lists; default 50). Why these defaults: K_o and K_B at 200 match the paper's Γ = 200 in
units (N/(m/s), N·m/(rad/s)), so ``paper`` and ``zhu`` differ only in WHERE the feedback acts; a
joint damping of 50 damps the platform's heading (which no grasp-level term sees) without
dominating; all keep ``gain · T / inertia`` far below 1 at T = 1 ms for the reference robot (the
lightest direction, link 2 about joint 2, has 1.25 kg·m²), so the zero-order hold is harmless.

``pd``: ``period``, ``gravity``; ``Kp`` (a number or k values, default 5e4: N/m on x, y, z and
N·m/rad on yaw), ``Kd`` (default 600). Its gravity model and the object's weight share use the
initial estimates θ̂(0) (default 0.5 θ_true, the adaptive controller's starting point). Why these
gains: the gravity model is off by half the link and object weights, about 5 N at each grasp;
Kp = 5e4 N/m keeps the resulting steady-state error near 1e-4 m, DESIGN §6's scale; Kd = 600
damps critically an effective mass of about 1.8 kg (link 2 about joint 2 plus half the object:
2 √(Kp m)), and Kd T / m ≈ 0.3 keeps the zero-order hold stable.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from comanip.config.controllers import (
    CONTROLLER_OPTION_MODELS,
    GAMMA_4DOF,
    GAMMA_6DOF,
    ControllerOptions,
    PDOptions,
    VDCOptions,
    ZhuOptions,
)
from comanip.config.kinds import config_error
from comanip.control.base import (
    BodyEstimate,
    Controller,
    TruthEstimates,
    estimates_from_truth,
)
from comanip.control.baselines import GraspPD, PDSettings, make_fixed, make_oracle
from comanip.control.vdc import PaperVDC, VDCSettings, ZhuSettings, ZhuVDC
from comanip.errors import ConfigError
from comanip.payload import Payload
from comanip.robots.description import MobileManipulator
from comanip.trajectories import Trajectory

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_DEFAULTS",
    "CONTROLLER_DESCRIPTIONS",
    "CONTROLLER_OPTIONS",
    "ESTIMATE_OPTIONS",
    "EXTRA_OPTIONS",
    "ControllerFactory",
    "make_controller",
]

FloatArray = NDArray[np.float64]

ControllerFactory = Callable[
    [Sequence[MobileManipulator], Payload, Trajectory, Mapping[str, Any], TruthEstimates | None],
    Controller,
]

_DEFAULT_PERIOD = 1e-3
"""Controller period when the table gives none, s (a scenario always gives its own)."""


def _table(model: type[ControllerOptions]) -> dict[str, Any]:
    """``period`` and the options model's defaults as plain TOML-compatible values (optional
    options, default None, left out)."""
    out: dict[str, Any] = {"period": _DEFAULT_PERIOD}
    for key, value in _defaults(model).items():
        if value is not None:
            out[key] = list(value) if isinstance(value, tuple) else value
    return out


def _defaults(model: type[ControllerOptions]) -> dict[str, Any]:
    return {
        k: info.get_default(call_default_factory=True)
        for k, info in model.model_fields.items()
        if k != "name"
    }


CONTROLLER_OPTIONS: dict[str, dict[str, Any]] = {
    name: _table(model) for name, model in CONTROLLER_OPTION_MODELS.items()
}
"""Scenario-table keys of every controller and their defaults (TOML-compatible values), from
the options models of :mod:`comanip.config.controllers` (plus ``period``)."""

CONTROLLER_DEFAULTS = CONTROLLER_OPTIONS
"""Alias of :data:`CONTROLLER_OPTIONS`."""

ESTIMATE_OPTIONS: dict[str, float] = {
    "initial_factor": 0.5,
    "rho": 10.0,
    "low": 0.1,
    "high": 3.0,
    "margin": 0.05,
}
"""Keys that build DESIGN §5's estimates from ``truth`` when ``options`` has no ``estimates``."""

EXTRA_OPTIONS: tuple[str, ...] = ("estimates", "truth", "load_weights", "f_int")
"""Keys a factory accepts besides the table and estimate keys (set by a scenario builder)."""

CONTROLLER_DESCRIPTIONS: dict[str, str] = {
    "paper": "adaptive VDC of Brahmi et al. 2013, corrected (grasp-level Γ, projected adaptation)",
    "zhu": "Zhu's classic adaptive VDC: per-body K_B feedback and joint damping",
    "fixed": "the paper's VDC with adaptation off at the initial estimates",
    "oracle": "the paper's VDC at the true parameters, no adaptation",
    "pd": "grasp-level PD plus gravity compensation with the initial estimates",
}
"""One line per controller (``comanip list``)."""


def _merged(name: str, options: Mapping[str, Any]) -> dict[str, Any]:
    optional = dict.fromkeys(k for k in CONTROLLER_OPTION_MODELS[name].model_fields if k != "name")
    allowed = {
        **optional,  # the options whose default is None (not in the table)
        **CONTROLLER_OPTIONS[name],
        **ESTIMATE_OPTIONS,
        **dict.fromkeys(EXTRA_OPTIONS),
    }
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ConfigError(
            f"controller {name!r}: unknown option {unknown[0]!r} (value {options[unknown[0]]!r});"
            f" allowed keys: {', '.join(sorted(allowed))}"
        )
    if options.get("estimates") is not None:
        clash = sorted(set(options) & set(ESTIMATE_OPTIONS))
        if clash:
            raise ConfigError(
                f"controller {name!r}: option {clash[0]!r} conflicts with 'estimates' (explicit "
                "estimates are used as given); pass one or the other"
            )
    return {**allowed, **options}


def _plain(value: Any) -> Any:
    """Arrays and numpy scalars as the plain lists and numbers a scenario table holds."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


# The validated options of the last tables (_typed): a study builds the same few controllers
# run after run, and the validation is a fair part of building one.
_TYPED: dict[str, ControllerOptions] = {}
_TYPED_KEPT = 64


def _typed(name: str, opts: Mapping[str, Any]) -> ControllerOptions:
    """The table's options validated by the controller's options model (types, ranges and the
    shapes that need no robots); a refusal names ``controller.<key>``.

    The model is frozen and validating is a pure function of the plain table, so the model of
    a table of plain values (numbers but NaN, strings, lists: their ``repr`` tells 1 from 1.0
    and 0.0 from -0.0) is kept, keyed on the table's ``repr``; a refusal is not kept."""
    model = CONTROLLER_OPTION_MODELS[name]
    raw = {"name": name, **{k: _plain(v) for k, v in opts.items() if k in model.model_fields}}
    raw = {k: v for k, v in raw.items() if v is not None}
    key = repr(raw) if all(_plain_leaves(v) for v in raw.values()) else None
    typed = None if key is None else _TYPED.get(key)
    if typed is not None and type(typed) is model:
        return typed
    try:
        typed = model.model_validate(raw)
    except ValidationError as exc:
        raise config_error(exc, raw, model, "controller") from None
    if key is not None:
        if len(_TYPED) >= _TYPED_KEPT:
            _TYPED.clear()
        _TYPED[key] = typed
    return typed


def _plain_leaves(value: Any) -> bool:
    """Whether ``value`` is a bool, int, str, float other than NaN, or a list of those (what
    ``repr`` writes out in full, one way)."""
    if type(value) is list:
        return all(_plain_leaves(v) for v in value)
    if type(value) is float:
        return value == value  # not NaN
    return type(value) in (bool, int, str)


def _number(opts: Mapping[str, Any], key: str, name: str) -> float:
    value = opts[key]
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ConfigError(f"controller {name!r}: option {key!r} must be a number, got {value!r}")
    return float(value)


def _per_robot(value: Any, key: str, sizes: Sequence[int]) -> tuple[FloatArray, ...]:
    """A number, one vector for every robot, or one vector per robot (the options model
    checked the values; this checks the lengths the robots fix)."""
    arr = np.array(value, dtype=float)
    N = len(sizes)
    if arr.ndim == 0:
        return tuple(np.full(n, float(arr)) for n in sizes)
    if arr.ndim == 1 and all(arr.shape == (n,) for n in sizes):
        return tuple(arr.copy() for _ in sizes)
    if arr.ndim == 2 and arr.shape[0] == N and all(arr.shape[1] == n for n in sizes):
        return tuple(row.copy() for row in arr)
    raise ConfigError(
        f"controller.{key}: expected a number, a list of {sizes[0]} values or {N} such lists "
        f"(one per robot), got shape {arr.shape}"
    )


def _vector(value: Any, key: str, size: int) -> FloatArray:
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        return np.full(size, float(arr))
    if arr.shape == (size,):
        return arr
    raise ConfigError(
        f"controller.{key}: expected a number or {size} values, got shape {arr.shape}"
    )


def _gamma(value: Any, k: int) -> Any:
    """Γ_i's diagonal(s): the options' value, where the default (the paper's 4-DoF value)
    stands for :data:`~comanip.config.controllers.GAMMA_6DOF` in the 6-DoF task."""
    if k == 6 and _plain(value) == list(GAMMA_4DOF):
        return list(GAMMA_6DOF)
    return value


def _posture(value: Any, robots: Sequence[MobileManipulator]) -> tuple[FloatArray, ...] | None:
    """The null-space posture per robot (None: the controller takes the start configuration)."""
    if value is None:
        return None
    return _per_robot(value, "posture", [r.n_joints for r in robots])


def _optional(value: Any, key: str, shape: tuple[int, ...]) -> FloatArray | None:
    """An optional array of a fixed shape (load weights: N; internal wrenches: N × k)."""
    if value is None:
        return None
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise ConfigError(f"controller.{key}: expected shape {shape}, got shape {arr.shape}")
    return arr


def _truth(
    opts: Mapping[str, Any],
    truth: TruthEstimates | None,
    robots: Sequence[MobileManipulator],
    payload: Payload,
) -> TruthEstimates:
    """The true parameters: the argument, else ``options["truth"]``, else the descriptions."""
    if truth is None:
        truth = opts.get("truth")
    if truth is None:
        truth = TruthEstimates.from_models(robots, payload)
    if not isinstance(truth, TruthEstimates):
        raise ConfigError(f"truth must be a TruthEstimates, got {type(truth).__name__}")
    truth.check_against(robots)
    return truth


def _estimates(
    opts: Mapping[str, Any],
    name: str,
    truth: TruthEstimates | None,
    robots: Sequence[MobileManipulator],
    payload: Payload,
) -> tuple[BodyEstimate, tuple[tuple[BodyEstimate, ...], ...]]:
    given = opts.get("estimates")
    if given is not None:
        try:
            obj, bodies = given
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"controller {name!r}: option 'estimates' must be (object BodyEstimate, per-robot "
                f"tuples of BodyEstimate), got {type(given).__name__}"
            ) from exc
        return obj, tuple(tuple(b) for b in bodies)
    try:
        return estimates_from_truth(
            _truth(opts, truth, robots, payload),
            initial_factor=_number(opts, "initial_factor", name),
            rho=_number(opts, "rho", name),
            low=_number(opts, "low", name),
            high=_number(opts, "high", name),
            margin=_number(opts, "margin", name),
        )
    except ConfigError as exc:
        raise ConfigError(f"controller {name!r}: {exc}") from exc


def _vdc_settings(
    name: str,
    robots: Sequence[MobileManipulator],
    payload: Payload,
    options: Mapping[str, Any],
    truth: TruthEstimates | None,
) -> VDCSettings:
    opts = _merged(name, options)
    typed = _typed(name, opts)
    assert isinstance(typed, VDCOptions)
    obj, bodies = _estimates(opts, name, truth, robots, payload)
    k, N = payload.task_dim, len(robots)
    return VDCSettings(
        period=_number(opts, "period", name),
        lam=typed.lam,
        Gamma=_per_robot(_gamma(typed.Gamma, k), "Gamma", [k] * N),
        object_estimate=obj,
        body_estimates=bodies,
        load_weights=_optional(typed.load_weights, "load_weights", (N,)),
        f_int=_optional(typed.f_int, "f_int", (N, k)),
        adapt=True,
        max_condition=typed.max_condition,
        gravity=typed.gravity,
        feedback_sign=typed.feedback_sign,
        internal_force_gain=typed.internal_force_gain,
        posture=_posture(typed.posture, robots),
        posture_gain=typed.posture_gain,
        null_damping=typed.null_damping,
    )


def _paper(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    trajectory: Trajectory,
    options: Mapping[str, Any],
    truth: TruthEstimates | None = None,
) -> Controller:
    """``paper``: :class:`PaperVDC` (keys: module docstring)."""
    return PaperVDC(
        robots, payload, trajectory, _vdc_settings("paper", robots, payload, options, truth)
    )


def _fixed(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    trajectory: Trajectory,
    options: Mapping[str, Any],
    truth: TruthEstimates | None = None,
) -> Controller:
    """``fixed``: PaperVDC without adaptation at θ̂(0) (:func:`make_fixed`)."""
    return make_fixed(
        robots, payload, trajectory, _vdc_settings("fixed", robots, payload, options, truth)
    )


def _oracle(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    trajectory: Trajectory,
    options: Mapping[str, Any],
    truth: TruthEstimates | None = None,
) -> Controller:
    """``oracle``: PaperVDC at the true parameters, no adaptation (:func:`make_oracle`)."""
    settings = _vdc_settings("oracle", robots, payload, options, truth)
    opts = _merged("oracle", options)
    return make_oracle(robots, payload, trajectory, settings, _truth(opts, truth, robots, payload))


def _zhu(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    trajectory: Trajectory,
    options: Mapping[str, Any],
    truth: TruthEstimates | None = None,
) -> Controller:
    """``zhu``: :class:`ZhuVDC` (keys: module docstring)."""
    name = "zhu"
    opts = _merged(name, options)
    typed = _typed(name, opts)
    assert isinstance(typed, ZhuOptions)
    obj, bodies = _estimates(opts, name, truth, robots, payload)
    K_body = _vector(typed.K_body, "K_body", 6)
    N, k = len(robots), payload.task_dim
    settings = ZhuSettings(
        period=_number(opts, "period", name),
        lam=typed.lam,
        object_estimate=obj,
        body_estimates=bodies,
        K_object=_vector(typed.K_object, "K_object", 6),
        K_bodies=tuple(np.tile(K_body, (r.n_bodies, 1)) for r in robots),
        joint_damping=_per_robot(typed.joint_damping, "joint_damping", [r.n_dof for r in robots]),
        load_weights=_optional(typed.load_weights, "load_weights", (N,)),
        f_int=_optional(typed.f_int, "f_int", (N, k)),
        adapt=True,
        max_condition=typed.max_condition,
        gravity=typed.gravity,
        posture=_posture(typed.posture, robots),
        posture_gain=typed.posture_gain,
        null_damping=typed.null_damping,
    )
    return ZhuVDC(robots, payload, trajectory, settings)


def _pd(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    trajectory: Trajectory,
    options: Mapping[str, Any],
    truth: TruthEstimates | None = None,
) -> Controller:
    """``pd``: :class:`GraspPD` (keys: module docstring)."""
    name = "pd"
    opts = _merged(name, options)
    typed = _typed(name, opts)
    assert isinstance(typed, PDOptions)
    obj, bodies = _estimates(opts, name, truth, robots, payload)
    k = payload.task_dim
    settings = PDSettings(
        period=_number(opts, "period", name),
        Kp=_vector(typed.Kp, "Kp", k),
        Kd=_vector(typed.Kd, "Kd", k),
        object_theta=obj.theta0,
        body_thetas=tuple(np.array([e.theta0 for e in robot]) for robot in bodies),
        load_weights=_optional(typed.load_weights, "load_weights", (len(robots),)),
        gravity=typed.gravity,
    )
    return GraspPD(robots, payload, trajectory, settings)


CONTROLLERS: dict[str, ControllerFactory] = {
    "paper": _paper,
    "zhu": _zhu,
    "fixed": _fixed,
    "oracle": _oracle,
    "pd": _pd,
}
"""Controller factories by name: ``factory(robots, payload, trajectory, options, truth)``."""


def make_controller(
    name: str,
    robots: Sequence[MobileManipulator],
    payload: Payload,
    trajectory: Trajectory,
    options: Mapping[str, Any] | None = None,
    truth: TruthEstimates | None = None,
) -> Controller:
    """Build a controller by name; ``truth`` defaults to the descriptions' true inertias.

    Raises
    ------
    ConfigError
        For an unknown name (the message lists the known ones) or option.
    """
    if name not in CONTROLLERS:
        raise ConfigError(
            f"unknown controller {name!r}; known controllers: {', '.join(sorted(CONTROLLERS))}"
        )
    return CONTROLLERS[name](robots, payload, trajectory, dict(options or {}), truth)
