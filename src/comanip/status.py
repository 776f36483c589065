"""How a run ended: a status code, its message and where it happened.

In the spirit of the status codes of MuJoCo's ``minimize.py``: every run ends with exactly one
:class:`RunStatus`, carried with its details by a :class:`RunOutcome`; ``metrics.json``,
``meta.json`` and the command line's exit codes are derived from it.

=====================  ===========================================================  =========
status                 meaning                                                      exit code
=====================  ===========================================================  =========
COMPLETED              every control step was taken                                 0
DIVERGED               a guard fired (non-finite or too large state, torque or      3
                       grasp residual); ``quantity`` names it
PLANT_SINGULAR         the plant met a closed-chain singularity                     3
CONTROLLER_SINGULAR    the controller's task Jacobian (or another solve) was        3
                       singular
EVENT_FAILED           a scheduled event could not be applied                       3
INTERRUPTED            stopped by SIGINT (Ctrl-C) or SIGTERM                        130 / 143
=====================  ===========================================================  =========
"""

from __future__ import annotations

import enum
import signal
from dataclasses import dataclass
from typing import Any

__all__ = ["RunOutcome", "RunStatus"]


class RunStatus(enum.Enum):
    """How a run ended (module docstring)."""

    COMPLETED = "completed"
    DIVERGED = "diverged"
    PLANT_SINGULAR = "plant_singular"
    CONTROLLER_SINGULAR = "controller_singular"
    EVENT_FAILED = "event_failed"
    INTERRUPTED = "interrupted"

    @property
    def success(self) -> bool:
        """True only for :attr:`COMPLETED`."""
        return self is RunStatus.COMPLETED

    @property
    def description(self) -> str:
        """One line on what the status means."""
        return _DESCRIPTIONS[self]


_DESCRIPTIONS = {
    RunStatus.COMPLETED: "every control step was taken",
    RunStatus.DIVERGED: "a divergence guard fired",
    RunStatus.PLANT_SINGULAR: "the plant met a closed-chain singularity",
    RunStatus.CONTROLLER_SINGULAR: "the controller met a singular configuration",
    RunStatus.EVENT_FAILED: "a scheduled event could not be applied",
    RunStatus.INTERRUPTED: "the run was interrupted",
}

# The ``failure.kind`` strings of meta.json before the status enum (kept so that older result
# folders and the event tables read the same).
_LEGACY_KIND = {
    RunStatus.DIVERGED: "diverged",
    RunStatus.PLANT_SINGULAR: "singular",
    RunStatus.CONTROLLER_SINGULAR: "singular",
    RunStatus.EVENT_FAILED: "event",
    RunStatus.INTERRUPTED: "interrupted",
}


@dataclass(frozen=True)
class RunOutcome:
    """The end of a run.

    Attributes
    ----------
    status : RunStatus
    message : str
        One line: what happened, at which time and step (``"completed"`` for a full run).
    time : float or None
        Simulation time at which the run stopped early (None when completed).
    step : int or None
        Control step index at which it stopped.
    quantity : str
        What tripped a guard (``zeta[1]``, ``grasp_residual[0]``, ``tau[1]``), the singular
        solve (``kkt``, ``task_jacobian``), the failed event's kind, or the signal's name.
    signal : int or None
        The signal that interrupted the run (``signal.SIGINT`` or ``signal.SIGTERM``).
    """

    status: RunStatus
    message: str
    time: float | None = None
    step: int | None = None
    quantity: str = ""
    signal: int | None = None

    @property
    def success(self) -> bool:
        """True when the run completed."""
        return self.status.success

    def failure(self) -> dict[str, Any] | None:
        """The ``meta["failure"]`` entry: None for a completed run."""
        if self.status.success:
            return None
        return {
            "kind": _LEGACY_KIND[self.status],
            "status": self.status.value,
            "time": self.time,
            "step": self.step,
            "quantity": self.quantity,
            "signal": None if self.signal is None else signal.Signals(self.signal).name,
        }

    def to_dict(self) -> dict[str, Any]:
        """Plain form for metrics.json / meta.json."""
        return {
            "status": self.status.value,
            "success": self.success,
            "message": self.message,
            "time": self.time,
            "step": self.step,
            "quantity": self.quantity,
            "signal": None if self.signal is None else signal.Signals(self.signal).name,
        }
