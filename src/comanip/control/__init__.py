"""Controllers of the cooperative transport (DESIGN §5): the protocol, the paper's adaptive VDC,
Zhu's VDC and the baselines.

A controller sees only :class:`comanip.signals.Measurement` s and returns
:class:`comanip.signals.Command` s (:class:`Controller`); it keeps its own state and exposes
:class:`ControllerDiagnostics` after each step. Build one by name with :data:`CONTROLLERS` /
:func:`make_controller` (accepted options in :data:`CONTROLLER_OPTIONS`) or directly from the
classes and settings below. The pure recursions are in :mod:`comanip.control.recursion`.

Reconfiguration at run time (a robot lost or added, :mod:`comanip.control.reconfig`): every
controller implements :class:`ReconfigurableController` (``set_grasp_active``,
``set_robot_commanded``, ``on_event``), which changes only the load distribution; a released
robot is stopped by :class:`SafeStop`.
"""

from __future__ import annotations

from comanip.control.base import (
    BodyEstimate,
    Controller,
    ControllerDiagnostics,
    ReconfigurableController,
    TruthEstimates,
    default_estimates,
    estimates_from_truth,
)
from comanip.control.baselines import GraspPD, PDSettings, make_fixed, make_oracle
from comanip.control.reconfig import GraspActivity, active_internal_part, active_load_share
from comanip.control.recursion import RobotRecursion, cut_power_flows, vdc_recursion
from comanip.control.registry import (
    CONTROLLER_DEFAULTS,
    CONTROLLER_DESCRIPTIONS,
    CONTROLLER_OPTIONS,
    CONTROLLERS,
    ESTIMATE_OPTIONS,
    EXTRA_OPTIONS,
    ControllerFactory,
    make_controller,
)
from comanip.control.safe_stop import SafeStop, SafeStopSettings
from comanip.control.vdc import PaperVDC, VDCSettings, ZhuSettings, ZhuVDC

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_DEFAULTS",
    "CONTROLLER_DESCRIPTIONS",
    "CONTROLLER_OPTIONS",
    "ESTIMATE_OPTIONS",
    "EXTRA_OPTIONS",
    "BodyEstimate",
    "Controller",
    "ControllerDiagnostics",
    "ControllerFactory",
    "GraspActivity",
    "GraspPD",
    "PDSettings",
    "PaperVDC",
    "ReconfigurableController",
    "RobotRecursion",
    "SafeStop",
    "SafeStopSettings",
    "TruthEstimates",
    "VDCSettings",
    "ZhuSettings",
    "ZhuVDC",
    "active_internal_part",
    "active_load_share",
    "cut_power_flows",
    "default_estimates",
    "estimates_from_truth",
    "make_controller",
    "make_fixed",
    "make_oracle",
    "vdc_recursion",
]
