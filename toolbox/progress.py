"""Progress lines: each stage writes to its module's logger, an entry point hands them on.

Every module of the pipeline logs its progress lines (``[design] Step I: …``) at INFO to
``logging.getLogger(__name__)``, under the ``"toolbox"`` logger. The entry points a user calls
(:func:`toolbox.design`, :func:`toolbox.simulate`, :func:`codegen.generate`, ...) take a
``log`` callable and run inside :func:`progress_to`, which hands each line to it; the
outermost entry point's ``log`` receives the lines of every stage it calls, so a stage never
carries a ``log`` argument. ``log=None`` keeps a call quiet; the lines still reach the
``logging`` handlers a user configured.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import inspect
import logging
from collections.abc import Callable, Iterator

ROOT = "toolbox"
_UNSET = object()
#: The sink of the entry point running in this context (thread, task): a callable, None
#: (quiet) or _UNSET (no entry point).
_SINK: contextvars.ContextVar = contextvars.ContextVar("toolbox_progress_sink", default=_UNSET)


class _Dispatch(logging.Handler):
    """Hands a record to the sink of the entry point running in the record's context."""

    def emit(self, record: logging.LogRecord) -> None:
        sink = _SINK.get()
        if sink is not _UNSET and sink is not None:
            sink(record.getMessage())


_HANDLER = _Dispatch(logging.INFO)
_root = logging.getLogger(ROOT)
if not any(isinstance(h, _Dispatch) for h in _root.handlers):
    _root.addHandler(_HANDLER)


@contextlib.contextmanager
def progress_to(sink: Callable[[str], None] | None) -> Iterator[None]:
    """Hand the toolbox's progress lines to ``sink`` while the block runs.

    Parameters
    ----------
    sink : callable or None
        Receives each line (``print``, ``lines.append``); None drops them. Inside another
        entry point's block the outer sink stays in place.

    Yields
    ------
    None
    """
    if _SINK.get() is not _UNSET:
        yield
        return
    token = _SINK.set(sink)
    level = _root.level
    if sink is not None and _root.getEffectiveLevel() > logging.INFO:
        _root.setLevel(logging.INFO)  # the lines are INFO records
    try:
        yield
    finally:
        _root.setLevel(level)
        _SINK.reset(token)


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Drop the progress lines of the block (a stage run for its value, not its story).

    Yields
    ------
    None
    """
    token = _SINK.set(None)
    try:
        yield
    finally:
        _SINK.reset(token)


def reports_progress(fn: Callable) -> Callable:
    """Run an entry point inside :func:`progress_to` of its ``log`` argument.

    Parameters
    ----------
    fn : callable
        A function with a ``log`` parameter (a callable or None); its stages log to their
        module loggers, and the lines reach ``log``.

    Returns
    -------
    callable
        ``fn``, wrapped.
    """
    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def entry(*args, **kwargs):
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        with progress_to(bound.arguments["log"]):
            return fn(*args, **kwargs)

    return entry
