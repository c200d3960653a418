"""Every parameter of every public entry point refuses a wrong value by name.

A meta-test in python-control's way: the entry points and their parameters are read from
the package, not listed by hand, so a new one is covered (or fails here) without a new test.
Wrong types once came back as 23 raw AttributeError or TypeError, or were silently taken
(``baseline="no"`` is truthy, ``batch_size="8"`` was ignored).
"""

from __future__ import annotations

import copy
import inspect

import pytest
from tests_paths import AGV_DESIGN

import codegen
import toolbox
from toolbox.errors import ToolboxError
from toolbox.models import agv
from toolbox.models.agv_lane_change import double_lane_change
from toolbox.synthesis.record import Design

#: Functions of the façade and the methods that read a design: the Python API's entry points.
ENTRY_POINTS = {
    **{name: getattr(toolbox, name) for name in toolbox.__all__
       if inspect.isfunction(getattr(toolbox, name))},
    "Design.load": Design.load,
    "Design.from_dict": Design.from_dict,
    "codegen.generate": codegen.generate,
}  # fmt: skip


class _Wrong:
    """No annotation of the API accepts this."""


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    """A right value for every required parameter of the entry points, by name."""
    plant = agv()
    doc = Design.read(AGV_DESIGN)
    fm = toolbox.fuzzy_model(plant, mode=doc["model"]["mode"], reduction=doc["model"]["reduction"])
    d = Design.from_dict(copy.deepcopy(doc), fm, "agv", verify=False)
    from test_operating_point import tank

    return {
        "system": plant, "ctl": d.controller(), "fm": fm, "ref": "agv", "design": d,
        "scenario": double_lane_change(horizon=0.2), "path": AGV_DESIGN, "model": fm, "doc": doc,
        "point": toolbox.find_operating_point(tank(), y={0: 4.0}, guess={"q": 1.0}),
        "out": tmp_path_factory.mktemp("c"), "dt": 1e-3,
    }  # fmt: skip


def _cases():
    for name, fn in ENTRY_POINTS.items():
        for param in inspect.signature(fn).parameters:
            if param not in ("self", "cls"):
                yield name, param


def test_every_entry_point_checks_its_arguments():
    """Each is wrapped by toolbox.arguments.checked (its annotations are read at the call)."""
    assert len(ENTRY_POINTS) >= 10
    unchecked = [name for name, fn in ENTRY_POINTS.items() if not hasattr(fn, "__wrapped__")]
    assert not unchecked, unchecked


@pytest.mark.parametrize(("name", "param"), list(_cases()), ids=[f"{n}-{p}" for n, p in _cases()])
def test_a_wrong_argument_is_named(name, param, valid):
    fn = ENTRY_POINTS[name]
    kwargs = {}
    for other, spec in inspect.signature(fn).parameters.items():
        if other == param:
            kwargs[other] = _Wrong()
        elif spec.default is inspect.Parameter.empty and other not in ("self", "cls"):
            kwargs[other] = valid[other]
    with pytest.raises(
        ToolboxError, match=rf"{name.split('.')[-1]}: {param} must be .*, got _Wrong"
    ):
        fn(**kwargs)


@pytest.mark.parametrize(("name", "param"), [
    ("simulate", "baseline"), ("Design.from_dict", "verify"), ("codegen.generate", "check"),
])  # fmt: skip
def test_a_string_is_not_taken_for_true(name, param, valid):
    """A str is truthy: "no" once ran the baseline."""
    fn = ENTRY_POINTS[name]
    kwargs = {p: valid[p] for p, s in inspect.signature(fn).parameters.items()
              if s.default is inspect.Parameter.empty and p not in ("self", "cls")}  # fmt: skip
    with pytest.raises(ToolboxError, match=rf"{param} must be True or False, got str"):
        fn(**kwargs, **{param: "no"})
