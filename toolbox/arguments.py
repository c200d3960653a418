"""The Python API's arguments checked against their annotations.

A wrong argument of a public entry point (``toolbox.design(plant)``, ``simulate(d, "lane
change")``, ``batch_size="8"``) is named with what it should be, as a :class:`ToolboxError`,
instead of failing deep inside as an ``AttributeError`` or being silently taken (a string
is truthy). :func:`checked` reads the annotations the function already has; a meta-test
(``tests/test_api_arguments.py``) gives every parameter of every entry point a wrong value.
"""

from __future__ import annotations

import collections.abc as cabc
import functools
import inspect
import numbers
import os
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolbox.errors import ToolboxError

__all__ = ["checked"]


@dataclass(frozen=True)
class _Spec:
    """What an annotation accepts, and how a message says it."""

    accepts: Callable[[object], bool]
    text: str


def checked(where: str, **hints: str):
    """Check a public function's arguments against its annotations before it runs.

    Parameters
    ----------
    where : str
        How messages name the function (``"toolbox.design"``).
    **hints : str
        Per parameter, how to get the right thing (appended to its message).

    Returns
    -------
    callable
        A decorator; the function keeps its name, signature and docstring.

    Notes
    -----
    Annotations are read when the function is first called (they may name classes
    imported after it is defined). Classes, ``X | None``, ``bool``, ``int``, ``float``,
    ``str``, paths, callables, mappings, sequences, tuples and ``np.ndarray`` (array-like
    numbers) are checked; other annotations accept anything.
    """

    def decorate(fn):
        sig = inspect.signature(fn)
        specs = functools.cache(lambda: _specs(fn, sig))

        @functools.wraps(fn)
        def call(*args, **kwargs):
            try:
                bound = sig.bind(*args, **kwargs)
            except TypeError as exc:
                raise ToolboxError(f"{where}: {exc}") from None
            for name, value in bound.arguments.items():
                spec = specs().get(name)
                if spec is not None and not spec.accepts(value):
                    hint = f"; {hints[name]}" if name in hints else ""
                    raise ToolboxError(f"{where}: {name} must be {spec.text}, got "
                                       f"{type(value).__name__}{hint}")  # fmt: skip
            return fn(*args, **kwargs)

        return call

    return decorate


def _specs(fn, sig: inspect.Signature) -> dict[str, _Spec]:
    """The specs of the annotated parameters (an annotation that does not resolve is skipped)."""
    out = {}
    for name, par in sig.parameters.items():
        if par.annotation is inspect.Parameter.empty:
            continue
        try:
            # a decorated function's annotations name classes of its own module
            hint = (eval(par.annotation, inspect.unwrap(fn).__globals__)
                    if isinstance(par.annotation, str) else par.annotation)  # fmt: skip
        except Exception:
            continue
        spec = _spec(hint)
        if spec is not None:
            out[name] = spec
    return out


def _spec(hint) -> _Spec | None:
    """The spec of one annotation, or None when it is not one this module checks."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        parts = [_spec(a) for a in args]
        if any(p is None for p in parts):
            return None
        return _Spec(lambda v, parts=parts: any(p.accepts(v) for p in parts),
                     " or ".join(p.text for p in parts))  # fmt: skip
    if hint is type(None):
        return _Spec(lambda v: v is None, "None")
    simple = _SIMPLE.get(hint)
    if simple is not None:
        return simple
    if origin is not None and origin in _GENERIC:
        return _GENERIC[origin](args)
    if isinstance(hint, type):
        article = "an" if hint.__name__[0] in "AEIOU" else "a"
        return _Spec(lambda v, hint=hint: isinstance(v, hint), f"{article} {hint.__name__}")
    return None


def _number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _array(v) -> bool:
    if v is None or isinstance(v, (str, bytes, dict)):
        return False
    try:
        np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def _sequence(args) -> _Spec:
    item = _spec(args[0]) if args else None
    text = "a sequence" + (f" of {item.text}" if item else "")
    return _Spec(lambda v: isinstance(v, cabc.Sequence) and not isinstance(v, (str, bytes))
                 and (item is None or all(item.accepts(x) for x in v)), text)  # fmt: skip


def _tuple(args) -> _Spec:
    if not args or args[-1] is Ellipsis:
        return _sequence(args[:1])
    items = [_spec(a) for a in args]
    text = f"a tuple of {len(args)} ({', '.join(i.text if i else 'anything' for i in items)})"
    return _Spec(lambda v: isinstance(v, (tuple, list)) and len(v) == len(items)
                 and all(i is None or i.accepts(x) for i, x in zip(items, v, strict=True)),
                 text)  # fmt: skip


_SIMPLE = {
    bool: _Spec(lambda v: isinstance(v, (bool, np.bool_)), "True or False"),
    int: _Spec(
        lambda v: isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_)),
        "a whole number",
    ),
    float: _Spec(_number, "a number"),
    str: _Spec(lambda v: isinstance(v, str), "a str"),
    Path: _Spec(lambda v: isinstance(v, (str, os.PathLike)), "a path"),
    os.PathLike: _Spec(lambda v: isinstance(v, (str, os.PathLike)), "a path"),
    np.ndarray: _Spec(_array, "an array of numbers"),
}
_GENERIC = {
    cabc.Callable: lambda args: _Spec(callable, "callable"),
    cabc.Mapping: lambda args: _Spec(lambda v: isinstance(v, cabc.Mapping), "a mapping"),
    dict: lambda args: _Spec(lambda v: isinstance(v, dict), "a dict"),
    cabc.Sequence: _sequence,
    list: _sequence,
    tuple: _tuple,
}
