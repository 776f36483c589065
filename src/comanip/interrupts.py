"""Signals during a run: SIGINT (Ctrl-C) and SIGTERM stop it politely and keep its data.

While :func:`stop_on_signals` is active, the first SIGINT or SIGTERM sets a
:class:`~comanip.sim.StopRequest`; the loop stops at the next control step (within one step's
time), records the state reached and returns a result whose status is ``interrupted``. A second
signal raises :class:`Interrupted` at once (for a loop stuck inside one long step).

Outside a run, :func:`raise_on_sigterm` turns SIGTERM into :class:`Interrupted` (a
KeyboardInterrupt), so that the command line ends the same way for both signals: no traceback,
exit code 128 + the signal number.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from types import FrameType
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the command line imports this module at start-up: keep it light
    from comanip.sim import StopRequest

__all__ = ["Interrupted", "exit_code_of", "raise_on_sigterm", "stop_on_signals"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A SIGINT or SIGTERM outside a run's polite stop.

    Attributes
    ----------
    signum : int
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def exit_code_of(signum: int) -> int:
    """The shell's convention: 128 + the signal number (130 for SIGINT, 143 for SIGTERM)."""
    return 128 + int(signum)


def _raise(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signum)


@contextlib.contextmanager
def raise_on_sigterm() -> Iterator[None]:
    """SIGTERM raises :class:`Interrupted` inside the block (SIGINT keeps raising
    KeyboardInterrupt). Only in the main thread; elsewhere a no-op."""
    try:
        old = signal.signal(signal.SIGTERM, _raise)
    except ValueError:  # not the main thread: signals are not ours to handle
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def stop_on_signals(stop: StopRequest) -> Iterator[StopRequest]:
    """Inside the block the first SIGINT/SIGTERM requests ``stop``; a second one raises
    :class:`Interrupted`. Only in the main thread; elsewhere a no-op."""

    def handler(signum: int, frame: FrameType | None) -> None:
        if stop.requested:
            raise Interrupted(signum)
        stop.request(signum)

    try:
        old = {s: signal.signal(s, handler) for s in _SIGNALS}
    except ValueError:
        yield stop
        return
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)
