"""One typed options model per controller: the ``[controller]`` table, selected by ``name``.

These models are the one place that checks a controller option's type, range and every shape
that can be told without the robots (a gain that is one number, k numbers or N lists of k); the
lengths that depend on the robots and the task (k, N, the robots' velocity coordinates) are
checked by :func:`~comanip.scenario.model.parse_scenario` against the scenario and by the
controller registry (:mod:`comanip.control.registry`, which validates a plain options table
through the same models). Their defaults are the controllers' defaults (see the registry's
docstring for why each).

This module imports only pydantic (no numpy, no controller code), so validating a scenario does
not load the controllers.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from comanip.config.kinds import Gain, Real, Section, Vector, refuse

__all__ = [
    "CONTROLLER_OPTION_MODELS",
    "GAIN_BOUND",
    "GAMMA_4DOF",
    "GAMMA_6DOF",
    "RESERVED_CONTROLLER_KEYS",
    "ControllerOptions",
    "ControllerSpec",
    "FixedOptions",
    "OracleOptions",
    "PDOptions",
    "PaperOptions",
    "VDCOptions",
    "ZhuOptions",
]

GRAVITY = 9.81
"""Gravity acceleration of the controllers' models, m/s² (comanip.spatial.GRAVITY)."""

GAMMA_4DOF = (200.0, 200.0, 200.0, 200.0)
"""Γ_i's default diagonal, the paper's (4-DoF task)."""

GAMMA_6DOF = (200.0, 200.0, 200.0, 20.0, 20.0, 20.0)
"""What the default Γ_i stands for in the 6-DoF task: the paper's 200 on the force rows, 20 on
the moment rows. Why 20: with a zero-order hold the grasp-level feedback needs ``Γ T / I < 2``
for the smallest effective inertia I it drives (a first-order loop ``s_{k+1} = (1 - Γ T / I)
s_k``); the moment rows act on the wrist and the object's share in rotation, of the order of
1e-2 kg·m² for a UR5-like wrist and a few kg of payload, where 200 N·m·s/rad at T = 1 ms
diverges (docs/sixdof_control.md)."""

GAIN_BOUND = 1e9
"""Largest magnitude of any gain or wrench setpoint: a gain of 1e9 (N/(m/s)) on a kilogram at
a millisecond period is already far beyond what a zero-order hold can keep stable."""

RESERVED_CONTROLLER_KEYS: dict[str, str] = {
    "period": "scenario.control_period",
    "initial_factor": "estimates.initial_factor",
    "rho": "estimates.rho",
    "low": "estimates.low",
    "high": "estimates.high",
    "margin": "estimates.margin",
    "estimates": "[estimates] (the scenario builder makes them)",
    "truth": "the robot and payload descriptions",
}
"""Controller options that come from elsewhere in the scenario (one source for each value): the
controller receives them from there, and ``[controller]`` refuses them."""

_GAIN = Real(ge=0.0, le=GAIN_BOUND)
_LAMBDA = Annotated[
    float,
    Real(ge=0.0, le=1e6),
    Field(description="λ of eq. 9, 1/s (s = V_r - V with V_r = V_d + λ (X_d - X)); <= 1e6"),
]
_MAX_CONDITION = Annotated[
    float,
    Real(ge=1.0, le=1e16),
    Field(
        description="largest accepted condition number of a task Jacobian (1 to 1e16: beyond "
        "1e16 double precision has no digit left)"
    ),
]
_GRAVITY = Annotated[
    float,
    Real(ge=0.0, le=100.0),
    Field(description="gravity of the controller's model, m/s² (0 to 100)"),
]
_LOAD_WEIGHTS = Annotated[
    tuple[float, ...] | None,
    Vector(Real(gt=0.0, le=1e6), min_length=1),
    Field(description="load share weights α_i, one per robot, in (0, 1e6] (default: equal)"),
]
_F_INT = Annotated[
    float | tuple[Any, ...] | None,
    Gain(Real(ge=-GAIN_BOUND, le=GAIN_BOUND)),
    Field(description="internal wrench setpoint, N rows of k, |·| <= 1e9 (default: 0)"),
]


_POSTURE = Annotated[
    float | tuple[Any, ...] | None,
    Gain(Real(ge=-1e3, le=1e3)),
    Field(
        description="redundant robots, 6-DoF task only: the arm posture the null-space "
        "velocity moves toward, rad or m: one number for every joint, one value per arm joint "
        "for every robot, or N such "
        "lists; each in [-1e3, 1e3] (default: the start configuration's arm joints)"
    ),
]
_POSTURE_GAIN = Annotated[
    float,
    Real(ge=0.0, le=1e6),
    Field(
        description="redundant robots, 6-DoF task only: K_n of the null-space posture velocity "
        "(I - J⁺J) K_n (q_posture - q_arm), 1/s, in [0, 1e6] (0: minimum-norm ζ_r)"
    ),
]
_NULL_DAMPING = Annotated[
    float,
    _GAIN,
    Field(
        description="redundant robots, 6-DoF task only: rate c of the self-motion damping "
        "c M̂ N_M (ζ_r - ζ) (M̂ the estimated reduced mass matrix, N_M the inertia-weighted "
        "null-space projector), "
        "1/s, in [0, 1e9] (0: off; c T < 2 for stability)"
    ),
]


class ControllerOptions(Section):
    """Base of the ``[controller]`` models: ``name`` selects the model; the other fields are
    the controller's options (:attr:`options`)."""

    name: str = Field(description="the controller (`comanip list`)")

    @model_validator(mode="before")
    @classmethod
    def _refuse_reserved_keys(cls, raw: Any) -> Any:
        if isinstance(raw, dict):
            for key in raw:
                if key in RESERVED_CONTROLLER_KEYS:
                    raise refuse(
                        key,
                        f"set by {RESERVED_CONTROLLER_KEYS[key]}, not in [controller] (one "
                        "source for each value)",
                    )
        return raw

    @property
    def options(self) -> dict[str, Any]:
        """The options (every field but ``name``), by key, unset optional ones as None."""
        return {k: getattr(self, k) for k in type(self).model_fields if k != "name"}


class VDCOptions(ControllerOptions):
    """The options shared by the paper's VDC and its fixed and oracle variants."""

    lam: _LAMBDA = 180.0
    Gamma: Annotated[
        float | tuple[Any, ...],
        Gain(_GAIN),
        Field(
            description="the diagonal of Γ_i, N·s/m and N·m·s/rad: one number, k values for "
            "every robot, or N lists of k; each in [0, 1e9] (Γ >= 0: the paper's printed -Γ s "
            "destabilises). The default is the paper's 4-DoF value; for the 6-DoF task it "
            "stands for (200, 200, 200, 20, 20, 20)"
        ),
    ] = GAMMA_4DOF
    max_condition: _MAX_CONDITION = 1e8
    gravity: _GRAVITY = GRAVITY
    feedback_sign: Annotated[
        float,
        Real(ge=-1.0, le=1.0),
        Field(
            description="+1 (the stable law) or -1 (the paper's printed, destabilising sign of "
            "eq. 23, kept to demonstrate the sign error)"
        ),
    ] = 1.0
    internal_force_gain: Annotated[
        float,
        Real(ge=0.0, le=1.0),
        Field(
            description="κ_f in [0, 1]: integral feedback of the measured grasp wrenches' "
            "internal part (0: off; not in the paper)"
        ),
    ] = 0.0
    load_weights: _LOAD_WEIGHTS = None
    f_int: _F_INT = None
    posture: _POSTURE = None
    posture_gain: _POSTURE_GAIN = 1.0
    null_damping: _NULL_DAMPING = 20.0

    @model_validator(mode="after")
    def _sign_is_plus_or_minus_one(self) -> VDCOptions:
        if self.feedback_sign not in (1.0, -1.0):
            raise refuse(
                "feedback_sign",
                f"expected +1 (the stable law) or -1 (the paper's printed sign), got "
                f"{self.feedback_sign:g}",
            )
        return self


class PaperOptions(VDCOptions):
    """``name = "paper"``: the adaptive VDC of Brahmi et al. 2013, corrected."""

    name: Literal["paper"] = Field(description="the controller (`comanip list`)")


class FixedOptions(VDCOptions):
    """``name = "fixed"``: the paper's VDC without adaptation, at the initial estimates."""

    name: Literal["fixed"] = Field(description="the controller (`comanip list`)")


class OracleOptions(VDCOptions):
    """``name = "oracle"``: the paper's VDC at the true parameters, no adaptation."""

    name: Literal["oracle"] = Field(description="the controller (`comanip list`)")


class ZhuOptions(ControllerOptions):
    """``name = "zhu"``: Zhu's classic adaptive VDC (per-body K_B feedback, joint damping)."""

    name: Literal["zhu"] = Field(description="the controller (`comanip list`)")
    lam: _LAMBDA = 180.0
    K_object: Annotated[
        float | tuple[Any, ...],
        Gain(_GAIN, lengths=(6,)),
        Field(
            description="diagonal of K_o on the object's body-frame velocity error: one "
            "number or 6, each in [0, 1e9]"
        ),
    ] = (200.0,) * 6
    K_body: Annotated[
        float | tuple[Any, ...],
        Gain(_GAIN, lengths=(6,)),
        Field(description="diagonal of K_B for every body of every robot: one number or 6"),
    ] = (200.0,) * 6
    joint_damping: Annotated[
        float | tuple[Any, ...],
        Gain(_GAIN),
        Field(
            description="one number, one value per reduced velocity coordinate (v, ω, "
            "q̇_1..n), or N such lists; each in [0, 1e9]"
        ),
    ] = 50.0
    max_condition: _MAX_CONDITION = 1e8
    gravity: _GRAVITY = GRAVITY
    load_weights: _LOAD_WEIGHTS = None
    f_int: _F_INT = None
    posture: _POSTURE = None
    posture_gain: _POSTURE_GAIN = 1.0
    null_damping: _NULL_DAMPING = 20.0


class PDOptions(ControllerOptions):
    """``name = "pd"``: grasp-level PD plus gravity compensation with the initial estimates."""

    name: Literal["pd"] = Field(description="the controller (`comanip list`)")
    Kp: Annotated[
        float | tuple[Any, ...],
        Gain(_GAIN),
        Field(description="N/m on x, y, z and N·m/rad on yaw: one number or k, in [0, 1e9]"),
    ] = (5e4, 5e4, 5e4, 5e4)
    Kd: Annotated[
        float | tuple[Any, ...],
        Gain(_GAIN),
        Field(description="N·s/m and N·m·s/rad: one number or k, in [0, 1e9]"),
    ] = (600.0, 600.0, 600.0, 600.0)
    gravity: _GRAVITY = GRAVITY
    load_weights: _LOAD_WEIGHTS = None


CONTROLLER_OPTION_MODELS: dict[str, type[ControllerOptions]] = {
    "paper": PaperOptions,
    "zhu": ZhuOptions,
    "fixed": FixedOptions,
    "oracle": OracleOptions,
    "pd": PDOptions,
}
"""The options model of every controller, by name."""

ControllerSpec = Annotated[
    PaperOptions | ZhuOptions | FixedOptions | OracleOptions | PDOptions,
    Field(discriminator="name"),
]
"""``[controller]``: a controller name and its options (all filled in)."""
