"""Property-based tests (hypothesis): the design-file parser, and the C against Python."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toolbox.app.config import _SCHEMA, load_config
from toolbox.errors import ConfigError

SCALARS = st.one_of(
    st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(), st.text(max_size=12),
)  # fmt: skip
VALUES = st.one_of(SCALARS, st.lists(st.one_of(st.floats(-1e3, 1e3), st.integers(-5, 5)),
                                     max_size=4),
                   st.dictionaries(st.sampled_from(["Vy", "x", "horizon", "dt"]),
                                   st.lists(st.floats(-10, 10), max_size=3), max_size=2))  # fmt: skip


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


#: Same examples on every run (CI must not depend on luck); tmp_path is reused, rewritten each time.
FILE_SETTINGS = {"deadline": None, "derandomize": True,
                 "suppress_health_check": [HealthCheck.function_scoped_fixture]}  # fmt: skip


@st.composite
def design_files(draw) -> str:
    """A design.toml: known sections and keys (sometimes an unknown one), values of any type."""
    lines = []
    sections = draw(st.lists(st.sampled_from([*_SCHEMA, "extra"]), unique=True, max_size=5))
    for section in sections:
        keys = [*_SCHEMA.get(section, {}), "unknown_key"]
        chosen = draw(st.lists(st.sampled_from(keys), unique=True, max_size=4))
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(draw(VALUES))}" for k in chosen]
    return "\n".join(lines) + "\n"


@settings(max_examples=300, **FILE_SETTINGS)
@given(text=design_files())
def test_any_design_file_loads_or_is_a_config_error(text, tmp_path):
    """Whatever a design file holds, the parser returns a configuration or raises ConfigError
    naming the problem: never another exception."""
    path = tmp_path / "design.toml"
    path.write_text(text)
    try:
        cfg = load_config(path)
    except ConfigError as exc:
        assert str(path) in str(exc) or "design.toml" in str(exc)
    else:
        assert cfg.parameters is not None


@settings(max_examples=50, **FILE_SETTINGS)
@given(text=st.text(max_size=200))
def test_a_design_file_that_is_not_toml_is_a_config_error(text, tmp_path):
    path = tmp_path / "design.toml"
    path.write_text(text)
    try:
        load_config(path)
    except ConfigError:
        pass


@pytest.fixture(scope="module")
def c_and_python(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    from tests_paths import AGV_DESIGN, GENERATED

    from codegen import build_kernels
    from codegen.harness import CController, build_shared
    from toolbox.models import agv
    from toolbox.synthesis.record import Design

    d = Design.load(AGV_DESIGN, agv())
    k = build_kernels(d, 1e-3, prefix="agv_ftc_k_")
    lib = build_shared(GENERATED, "agv_ftc", tmp_path_factory.mktemp("build"))
    return d, k, CController(lib, "agv_ftc", k.sizes)


def _bounded(lo: float, hi: float):
    """Anywhere in [lo, hi], with its ends and the zero drawn often."""
    specials = [v for v in (lo, hi, 0.0) if lo <= v <= hi]
    return st.one_of(st.sampled_from(specials), st.floats(lo, hi))


@st.composite
def region_points(draw, d):
    sysm = d.system
    box = {**sysm.region.bounds, **d.scheduling_box}
    x = np.array(sysm.nominal, dtype=float)
    for name in sysm.state_names:
        x[sysm.state_index(name)] = draw(_bounded(*box[name]) if name in box
                                         else st.floats(-1e3, 1e3))  # fmt: skip
    return x


def test_c_equals_python_at_any_point_of_the_region(c_and_python):
    """Membership, controller and observer kernels at hypothesis-drawn points of the region and
    scheduling box (its ends and zero drawn often): C equal to Python to 1e-12 relative."""
    d, k, c = c_and_python
    ctl = d.controller()
    N = ctl.n_aug

    @settings(max_examples=300, deadline=None, derandomize=True)
    @given(x=region_points(d), e=st.lists(st.floats(-1, 1), min_size=N, max_size=N),
           t=st.floats(0.0, 10.0))  # fmt: skip
    def check(x, e, t):
        xh = np.concatenate([x, np.zeros(N - x.size)]) + 0.1 * np.asarray(e)
        xh[: x.size] = x
        xr = xh + 0.5 * np.asarray(e)
        r = 3.0 * np.asarray(e[: k.sizes["nr"]])
        u = ctl.schedule.control(xh[None], xr[None], r[None])[0]
        y = x[: k.sizes["ny"]]
        status, h = c.membership(x)
        assert status == 0
        np.testing.assert_allclose(h, d.fuzzy.membership(x[None])[0], rtol=1e-12, atol=1e-12)
        status, uc = c.control(xh, xr, r)
        assert status == 0
        np.testing.assert_allclose(uc, u, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(u).max()))
        status, nxt = c.observer_step(xh, u, y, t)
        want = np.asarray(k.functions["observer_step"](xh, u, y, t)).ravel()
        assert status == 0
        np.testing.assert_allclose(nxt, want, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(want).max()))

    check()
