"""Progress of long computations, for whoever is watching (the CLI's bar).

The library reports and never prints.  A caller that wants to show progress
wraps the work in :func:`reporting` with a callback that takes the fraction
done; the long loops (building a conversion plan, prefiltering level by
level) call :func:`report`, which does nothing when nobody listens.  Work
made of parts maps each part's own 0..1 into its share with :func:`span`.
The callback lives in a :class:`contextvars.ContextVar`, so each thread and
task sees only its own.

Examples
--------
>>> seen = []
>>> with reporting(seen.append):
...     report(0.5)
...     with span(0.5, 1.0):
...         report(0.5)
>>> seen
[0.5, 0.75]
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

_LISTENER: ContextVar[Callable[[float], None] | None] = ContextVar(
    "lightprobe_progress", default=None
)


@contextmanager
def reporting(callback: Callable[[float], None]) -> Iterator[None]:
    """Send the fractions :func:`report` is given inside this block to ``callback``."""
    token = _LISTENER.set(callback)
    try:
        yield
    finally:
        _LISTENER.reset(token)


@contextmanager
def span(lo: float, hi: float) -> Iterator[None]:
    """Inside this block, a reported fraction ``f`` reaches the listener as
    ``lo + (hi - lo) f``: one part of a longer piece of work."""
    outer = _LISTENER.get()
    if outer is None:
        yield
        return
    token = _LISTENER.set(lambda f: outer(lo + (hi - lo) * f))
    try:
        yield
    finally:
        _LISTENER.reset(token)


def report(fraction: float) -> None:
    """Tell the listener, if any, that ``fraction`` (0..1) of the work is done."""
    listener = _LISTENER.get()
    if listener is not None:
        listener(min(max(float(fraction), 0.0), 1.0))
