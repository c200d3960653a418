"""The design file, ``design.toml``: everything between a user's model and a design.json.

Schema (version 1, documented in ``docs/design-toml.md``); every section and
key is optional and defaults to :class:`toolbox.synthesis.parameters.DesignParameters`:

.. code-block:: text

    schema_version = 1
    [model]       mode = "sector" | "operating-points", reduction = "auto" | "simplex" | "box"
    [faults]      alpha, beta (lists, k = len − 1), h, leak = "auto" | x | [actuator, sensor],
                  treatment = "leak" | "matched"
    [reference]   A, B, virtual_A (scalar, diagonal list or matrix)
    [weights]     Q_T, Q_E, R
    [design]      rho = number | "min", gains, scales, margin, observer_disk = [q, r] | false,
                  feedforward = "inversion" | "none" | "free" (or a bool), step1_decay,
                  lyapunov_degree, basis_degree, observer_polish, observer_objective,
                  lyapunov_structure = "diagonal" | "coupled", recertify = true | false,
                  alternations (rounds of the gains and P̄ in turn, 0 = none),
                  alternate = "K1" | "K1+L",
                  verification_samples, seed, memberships = "independent" | "shared",
                  scaling = "auto" | "none",
                  [design.scheduling_bounds] name = [lo, hi]
    [observer]    kind = "hinf" | "kalman", process, measurement (lists), q_a, q_s,
                  startup_q_s, startup_window = [t0, t1] (start-up gains)
    [simulation]  runs, seed, scenario = "path.py:function" | built-in name,
                  window = [t0, t1] (s, the metrics' RMS window),
                  [simulation.settings] keyword arguments of the scenario function

An unknown section or key, or a value of the wrong type, raises
:class:`toolbox.errors.ConfigError` naming the file, the section and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from toolbox.augmented.faults import FaultModelSpec
from toolbox.errors import ConfigError, SynthesisError, ToolboxError
from toolbox.fuzzy.fuzzy_model import DEFAULT_MODE, DEFAULT_REDUCTION
from toolbox.synthesis.parameters import MINIMISE, DesignParameters

__all__ = ["CONFIG_SCHEMA_VERSION", "DesignConfig", "load_config"]

CONFIG_SCHEMA_VERSION = 1

_NUMBER = (int, float)
_MATRIX = (int, float, list)
_SCHEMA: dict[str, dict[str, tuple]] = {
    "model": {"mode": (str,), "reduction": (str,)},
    "faults": {
        "alpha": (list,),
        "beta": (list,),
        "h": _NUMBER,
        "leak": (int, float, list, str),
        "treatment": (str,),
    },
    "reference": {"A": _MATRIX, "B": _MATRIX, "virtual_A": _MATRIX},
    "weights": {"Q_T": _MATRIX, "Q_E": _MATRIX, "R": _MATRIX},
    "design": {
        "rho": (int, float, str),
        "gains": (str,),
        "scales": (list,),
        "margin": _NUMBER,
        "observer_disk": (list, bool),
        "feedforward": (bool, str),
        "step1_decay": _NUMBER,
        "lyapunov_degree": (int,),
        "basis_degree": (int,),
        "observer_polish": (int, float, bool),
        "observer_objective": (str,),
        "lyapunov_structure": (str,),
        "recertify": (bool,),
        "alternations": (int,),
        "alternate": (str,),
        "verification_samples": (int,),
        "seed": (int,),
        "scheduling_bounds": (dict,),
        "memberships": (str,),
        "scaling": (str,),
        "noise_levels": (str, dict),
    },
    "observer": {
        "kind": (str,),
        "process": (list,),
        "measurement": (list,),
        "q_a": _NUMBER,
        "q_s": _NUMBER,
        "startup_q_s": _NUMBER,
        "startup_window": (list,),
    },
    "simulation": {
        "runs": (int,),
        "seed": (int,),
        "scenario": (str,),
        "settings": (dict,),
        "window": (list,),
    },
}
_CHOICES = {
    ("model", "mode"): ("operating-points", "sector"),
    ("model", "reduction"): ("auto", "simplex", "box"),
    ("design", "gains"): ("auto", "scheduled", "pdc", "common"),
    ("faults", "treatment"): ("leak", "matched"),
    ("observer", "kind"): ("hinf", "kalman"),
    ("design", "feedforward"): (True, False, "inversion", "none", "free"),
    ("design", "memberships"): ("independent", "shared"),
    ("design", "scaling"): ("auto", "none"),
    ("design", "alternate"): ("K1", "K1+L"),
}


@dataclass
class DesignConfig:
    """A validated design file.

    Attributes
    ----------
    path : Path
    mode, reduction : str
        Fuzzy model construction (:func:`toolbox.fuzzy.fuzzy_model.polynomial_fuzzy_model`).
    parameters : DesignParameters
    simulation : dict
        ``runs``, ``seed``, ``scenario`` (a reference resolved against the
        file's folder) and ``settings``.
    """

    path: Path
    mode: str = DEFAULT_MODE
    reduction: str = DEFAULT_REDUCTION
    parameters: DesignParameters = field(default_factory=DesignParameters)
    simulation: dict[str, Any] = field(default_factory=dict)


def _fail(path: Path, where: str, msg: str) -> ConfigError:
    return ConfigError(f"{path.name}: {where}: {msg}")


def _check_types(path: Path, data: dict) -> None:
    for section, body in data.items():
        if section == "schema_version":
            continue
        if section not in _SCHEMA:
            raise _fail(path, f"[{section}]", f"unknown section; known: {', '.join(_SCHEMA)}")
        if not isinstance(body, dict):
            raise _fail(path, section, "must be a table ([section])")
        for key, value in body.items():
            where = f"[{section}] {key}"
            if key not in _SCHEMA[section]:
                known = ", ".join(_SCHEMA[section])
                raise _fail(path, where, f"unknown key; known in [{section}]: {known}")
            types = _SCHEMA[section][key]
            if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
                names = " or ".join(t.__name__ for t in types)
                raise _fail(path, where, f"must be {names}, got {value!r}")
            choices = _CHOICES.get((section, key))
            if choices and value not in choices:
                shown = ", ".join(repr(c) if not isinstance(c, str) else c for c in choices)
                raise _fail(path, where, f"must be one of {shown}, got {value!r}")


def _rho(path: Path, value) -> float | str:
    if value in ("min", MINIMISE):
        return MINIMISE
    if isinstance(value, str) or not (math.isfinite(value) and value > 0):
        raise _fail(path, "[design] rho", f'must be a positive number or "min", got {value!r}')
    return float(value)


def _parameters(path: Path, data: dict) -> DesignParameters:
    try:
        return _parameters_of(path, data)
    except (TypeError, ValueError) as exc:  # a value of a type the schema's check let through
        raise _fail(path, "[faults]/[design]", f"a value has the wrong form ({exc})") from exc


def _parameters_of(path: Path, data: dict) -> DesignParameters:
    base = DesignParameters()
    f, d = data.get("faults", {}), data.get("design", {})
    opts: dict[str, Any] = {}
    if {"alpha", "beta", "h"} & set(f):
        try:
            opts["faults"] = FaultModelSpec(
                alpha=tuple(float(a) for a in f.get("alpha", base.faults.alpha)),
                beta=tuple(float(b) for b in f.get("beta", base.faults.beta)),
                h=float(f["h"]) if "h" in f else base.faults.h,
            )
        except ToolboxError as exc:  # a NaN coefficient: name the file and the table
            raise _fail(path, "[faults]", str(exc)) from exc
        if len(opts["faults"].alpha) != len(opts["faults"].beta):
            raise _fail(path, "[faults] alpha, beta", "must have the same length k + 1")
    if "leak" in f:
        leak = f["leak"]
        if isinstance(leak, list):
            if len(leak) != 2 or not all(isinstance(v, _NUMBER) for v in leak):
                raise _fail(
                    path, "[faults] leak", f"must be a number or [actuator, sensor], got {leak!r}"
                )
            opts["fault_leak"] = tuple(float(v) for v in leak)
        elif leak == "auto":
            opts["fault_leak"] = leak
        elif isinstance(leak, _NUMBER):
            opts["fault_leak"] = float(leak)
        else:
            raise _fail(
                path,
                "[faults] leak",
                f'must be "auto", a number or [actuator, sensor], got {leak!r}',
            )
    if "treatment" in f:
        opts["fault_treatment"] = f["treatment"]
    ref = data.get("reference", {})
    for key, name in (("A", "reference_A"), ("B", "reference_B"), ("virtual_A", "virtual_A")):
        if key in ref:
            opts[name] = ref[key]
    opts.update(data.get("weights", {}))
    obs = dict(data.get("observer", {}))
    if "kind" in obs:
        opts["observer"] = obs.pop("kind")
    if obs:
        opts["kalman_noise"] = obs
    renames = {"gains": "gain_scheduling"}
    try:
        _design_options(path, d, opts, renames)
        return replace(base, **opts)
    except (SynthesisError, TypeError, ValueError) as exc:
        raise _fail(path, "[design]/[faults]/[weights]/[observer]", str(exc)) from exc


def _design_options(path: Path, d: dict, opts: dict, renames: dict) -> None:
    """The [design] table into DesignParameters keywords (``opts``, updated)."""
    for key, value in d.items():
        if key == "basis_degree":
            if value != 0:
                raise _fail(path, "[design] basis_degree", f"{value}: only 0 is implemented "
                            "(constant gain coefficients per rule or scheduling corner; the "
                            "scheduled gains are still polynomial in x̂ through the corner "
                            "weights)")  # fmt: skip
            continue
        if key == "rho":
            opts["rho"] = _rho(path, value)
        elif key == "observer_disk":
            if value is True:
                raise _fail(path, "[design] observer_disk",
                            "must be [q, r] (poles in the disk |s + q| < r) or false, got true")  # fmt: skip
            opts[key] = None if value is False else tuple(value)
        elif key == "observer_polish":
            opts[key] = None if value is False else value
        elif key == "scales":
            opts[key] = tuple(value)
        elif key == "scheduling_bounds":
            opts[key] = {k: tuple(v) for k, v in value.items()}
        else:
            opts[renames.get(key, key)] = value


def load_config(path: str | Path) -> DesignConfig:
    """Read and validate a design file.

    Parameters
    ----------
    path : str | Path
        The design file (``design.toml``, docs/design-toml.md).

    Returns
    -------
    DesignConfig
        The fuzzy model's mode and reduction, the design parameters and the ``[simulation]`` table.

    Raises
    ------
    ConfigError
        Missing file, bad TOML, unknown section or key, wrong type or value.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"design file {path} is a directory; give the design.toml in it")
    if not path.is_file():
        raise ConfigError(f"design file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path.name}: not valid TOML ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start})") from exc
    version = data.get("schema_version", CONFIG_SCHEMA_VERSION)
    if version != CONFIG_SCHEMA_VERSION:
        raise _fail(path, "schema_version", f"{version!r} is not supported (this toolbox reads 1)")
    _check_types(path, data)
    model = data.get("model", {})
    sim = dict(data.get("simulation", {}))
    if "scenario" in sim and ".py:" in sim["scenario"]:
        target, func = sim["scenario"].rsplit(":", 1)
        sim["scenario"] = f"{(path.parent / target).resolve()}:{func}"
    for key in ("runs",):
        if key in sim and sim[key] < 1:
            raise _fail(path, f"[simulation] {key}", f"must be ≥ 1, got {sim[key]}")
    if "window" in sim:
        w = sim["window"]
        if not (len(w) == 2 and all(isinstance(v, _NUMBER) and not isinstance(v, bool) for v in w)
                and 0 <= w[0] < w[1]):  # fmt: skip
            raise _fail(path, "[simulation] window",
                        f"must be [t0, t1] with 0 ≤ t0 < t1 (s), got {w!r}")  # fmt: skip
        sim["window"] = [float(v) for v in w]
    return DesignConfig(
        path=path,
        mode=model.get("mode", DEFAULT_MODE),
        reduction=model.get("reduction", DEFAULT_REDUCTION),
        parameters=_parameters(path, data),
        simulation=sim,
    )
