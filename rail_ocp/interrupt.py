"""Ctrl-C inside CasADi: a ``KeyboardInterrupt``, never a solver failure.

CasADi checks for signals inside CVODES, Ipopt and its root finders. When Python's SIGINT
handler raises there, CasADi catches the exception and reports a failure of its own: an
integrator raises ``RuntimeError`` (``CV_RHSFUNC_FAIL``), Ipopt returns the status
``NonIpopt_Exception_Thrown``, a root finder with ``error_on_fail`` off returns its last
iterate. Code that retries or reports such failures would then swallow the interrupt.

:func:`interruptible` marks a call into CasADi: while it runs, a SIGINT handler records the
signal (and raises as Python's own does); when the call ends, a recorded signal becomes a
``KeyboardInterrupt``, whatever CasADi made of it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = ["interruptible"]

_state = {"depth": 0, "pending": False}


def _make_handler(previous: Any) -> Any:
    def handler(signum: int, frame: FrameType | None) -> None:
        _state["pending"] = True
        previous(signum, frame)  # Python's default raises KeyboardInterrupt

    return handler


@contextmanager
def interruptible() -> Iterator[None]:
    """Run a call into CasADi so that Ctrl-C during it raises ``KeyboardInterrupt``.

    A ``RuntimeError`` raised by the call, or a normal return, after a SIGINT arrived
    becomes ``KeyboardInterrupt``. Nested uses share one handler. Outside the main thread
    (where no handler can be installed), or where SIGINT is ignored or has a handler that
    is not a Python callable, the call runs unchanged.

    Examples
    --------
    >>> with interruptible():
    ...     sol = solver(x0=w0, lbx=lbw, ubx=ubw)  # doctest: +SKIP
    """
    install = False
    if _state["depth"] == 0 and threading.current_thread() is threading.main_thread():
        previous = signal.getsignal(signal.SIGINT)
        if callable(previous):
            _state["pending"] = False
            signal.signal(signal.SIGINT, _make_handler(previous))
            install = True
    _state["depth"] += 1
    try:
        yield
    except RuntimeError:
        if _state["pending"]:
            raise KeyboardInterrupt from None
        raise
    else:
        if _state["pending"]:
            raise KeyboardInterrupt
    finally:
        _state["depth"] -= 1
        if install:
            signal.signal(signal.SIGINT, previous)
            _state["pending"] = False
