"""Load a plant from a model reference: a built-in name or ``path/to/model.py:function``.

The function takes no arguments and returns a
:class:`toolbox.model.system.StochasticSystem`. The same file may define
``make_scenario(**settings)`` returning a :class:`toolbox.simulation.scenario.Scenario`
for ``spfs simulate``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from toolbox.arguments import checked
from toolbox.errors import ModelError
from toolbox.model.system import StochasticSystem

__all__ = [
    "BUILTIN_MODELS",
    "load_module",
    "load_system",
    "model_file_sha256",
    "resolve_reference",
]

#: Built-in models, by name.
BUILTIN_MODELS = {"agv": "toolbox.models.agv:agv"}


def load_module(path: str | Path) -> ModuleType:
    """Import a Python file as a module (once per resolved path).

    Parameters
    ----------
    path : str | Path
        The Python file.

    Returns
    -------
    ModuleType

    Raises
    ------
    ModelError
        When the file does not exist or raises while importing.
    """
    path = Path(path).resolve()
    if path.is_dir():
        raise ModelError(f"model file {path} is a directory, not a Python file")
    if not path.is_file():
        raise ModelError(f"model file {path} does not exist")
    name = "spfs_user_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None:  # not a .py file: no loader for it
        raise ModelError(
            f"model file {path} is not a Python file (.py); a model reference is "
            "'path/model.py:function'"
        )
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise ModelError(f"importing {path} failed: {type(exc).__name__}: {exc}") from exc
    return module


def _split(ref: str) -> tuple[str, str]:
    if ref in BUILTIN_MODELS:
        return tuple(BUILTIN_MODELS[ref].split(":"))  # type: ignore[return-value]
    if ":" not in ref:
        raise ModelError(
            f"model reference '{ref}' is neither a built-in model ({', '.join(BUILTIN_MODELS)}) "
            "nor 'path/to/model.py:function'"
        )
    target, func = ref.rsplit(":", 1)
    return target, func


def resolve_reference(ref: str, what: str = "model"):
    """The function a reference names: ``"path/to/model.py:function"``, ``"package.module:function"``
    or (a model) a built-in name. The one reader of references: the plant, the scenario
    factory, and a simulation worker's copy of both.

    Parameters
    ----------
    ref : str
    what : str
        What the reference is for, as messages name it (``"model"``, ``"scenario"``).

    Raises
    ------
    ModelError
        Unknown name, a file that does not exist or is not Python, a module that does not
        import, or no such function in it.
    """
    target, func = _split(ref) if what == "model" else _split_any(ref, what)
    if target.endswith(".py"):
        module = load_module(target)
    elif Path(target).exists():  # a file, but not Python
        raise ModelError(f"{what} reference '{ref}': {target} is not a Python file (.py); a "
                         f"{what} reference is 'path/file.py:function'")  # fmt: skip
    else:
        try:
            module = importlib.import_module(target)
        except ImportError as exc:
            raise ModelError(f"{what} reference '{ref}': no module '{target}' ({exc}); a {what} "
                             "reference is 'path/file.py:function'") from exc  # fmt: skip
    fn = getattr(module, func, None)
    if not callable(fn):
        raise ModelError(f"{target} has no function '{func}' ({what} reference '{ref}')")
    return fn


def _split_any(ref: str, what: str) -> tuple[str, str]:
    if ":" not in ref:
        raise ModelError(f"{what} reference '{ref}' is not 'path/file.py:function' or "
                         "'package.module:function'")  # fmt: skip
    target, func = ref.rsplit(":", 1)
    return target, func


@checked("toolbox.load_system", ref="'agv' or 'path/model.py:function'")
def load_system(ref: str) -> StochasticSystem:
    """The plant named by ``ref``: ``"agv"`` or ``"path/to/model.py:make_system"``.

    Parameters
    ----------
    ref : str
        ``"agv"`` or ``"path/to/model.py:function"``.

    Returns
    -------
    StochasticSystem
        The plant (1).

    Raises
    ------
    ModelError
        Unknown name, missing file or function, or a function that fails or
        does not return a StochasticSystem.
    """
    fn = resolve_reference(ref, "model")
    try:
        system = fn()
    except Exception as exc:
        raise ModelError(f"{ref}() failed: {type(exc).__name__}: {exc}") from exc
    if not isinstance(system, StochasticSystem):
        raise ModelError(
            f"{ref}() returned {type(system).__name__}, not a StochasticSystem "
            "(build one with toolbox.model.system.StochasticSystem)"
        )
    return system


def model_file_sha256(ref: str) -> str | None:
    """SHA-256 of the model file a reference names, or None for a built-in model.

    Parameters
    ----------
    ref : str
        A model reference, as :func:`load_system` takes it.

    Returns
    -------
    str | None

    Raises
    ------
    ModelError
        When the file does not exist.
    """
    target, _ = _split(ref)
    if not target.endswith(".py"):
        return None
    path = Path(target)
    if not path.is_file():
        raise ModelError(f"model file {path} does not exist")
    return hashlib.sha256(path.read_bytes()).hexdigest()
