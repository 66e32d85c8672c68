"""Progress of long loops: library code reports ``(done, total, label)``, a front end renders it.

The library never draws anything: a loop (the inverse's windows, the gain sweep, the
simulation's chunks) calls :func:`report` after each step, which does nothing unless a
front end has installed a sink with :func:`reporting`. The command line installs one that
draws a rich progress bar per label, with the count, the elapsed time and an ETA::

    from rail_ocp.io import progress

    for k, window in enumerate(windows, start=1):
        solve(window)
        progress.report(k, len(windows), "inverse", f"window {k}")

The sink lives in a :class:`contextvars.ContextVar`, so a thread or a forked helper process
that never installed one reports nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

__all__ = ["Sink", "bar_columns", "report", "reporting"]

Sink = Callable[[float, float, str, str], None]
"""A receiver of progress: ``sink(done, total, label, detail)``; ``done`` grows towards ``total``."""

_sink: ContextVar[Sink | None] = ContextVar("rail_ocp_progress_sink", default=None)


def report(done: float, total: float, label: str, detail: str = "") -> None:
    """Tell the installed sink (if any) that ``done`` of ``total`` units of ``label`` are done.

    Parameters
    ----------
    done
        Units finished so far (windows, gains, metres of route).
    total
        Units in all; a step may report a new total when the count changes.
    label
        What is counted, e.g. ``"inverse"``, ``"gain sweep"``, ``"simulation"``; one bar per
        label. A ``done`` below the last one reported starts the bar again (a second run).
    detail
        Shown beside the label, e.g. ``"window 63"``.
    """
    sink = _sink.get()
    if sink is not None:
        sink(float(done), float(total), label, detail)


@contextmanager
def reporting(sink: Sink) -> Iterator[None]:
    """Send every :func:`report` made inside the ``with`` block to ``sink``."""
    token = _sink.set(sink)
    try:
        yield
    finally:
        _sink.reset(token)


def bar_columns(label: str, *extra: str) -> tuple[Any, ...]:
    """The columns of every rich progress bar the toolkit draws: ``label`` (a rich
    ``TextColumn`` template), the bar, the count, ``extra`` text columns, the elapsed time
    and the ETA."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return (
        TextColumn(label),
        BarColumn(),
        MofNCompleteColumn(),
        *(TextColumn(text) for text in extra),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
