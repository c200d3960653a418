"""Generated C against the Python reference: kernels, error paths, a 50 s closed loop."""

from __future__ import annotations

import ctypes
import filecmp
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen import build_kernels, generate
from codegen.check import check_kernels
from codegen.harness import CController, build_shared
from toolbox.models.agv_lane_change import double_lane_change
from toolbox.simulation.loop import ObserverBasedLoop
from toolbox.simulation.scenario import reference_input
from toolbox.simulation.sde import simulate_sde
from toolbox.synthesis.record import Design

ROOT = Path(__file__).parents[1]
AGV_DESIGN = ROOT / "examples" / "agv" / "design.json"
GENERATED = ROOT / "generated"
NAME = "agv_ftc"
DT = 1e-3

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


@pytest.fixture(scope="module")
def deployment(agv_system, tmp_path_factory):
    doc = Design.load(AGV_DESIGN, agv_system)
    kernels = build_kernels(doc, DT, prefix=f"{NAME}_k_")
    lib = build_shared(GENERATED, NAME, tmp_path_factory.mktemp("build"))
    return doc, doc.fuzzy, doc.parameters, kernels, CController(lib, NAME, kernels.sizes)


def test_committed_files_are_fresh(agv_system, tmp_path):
    """`spfs codegen examples/agv/design.json --out generated/` must reproduce the committed
    files byte for byte; a change of the design or of the generator makes this fail."""
    generate(Design.load(AGV_DESIGN, agv_system), tmp_path, dt=DT)
    for f in sorted(GENERATED.glob("agv_ftc*")):
        assert filecmp.cmp(f, tmp_path / f.name, shallow=False), f"{f.name} is stale: regenerate"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        p.name for p in GENERATED.glob("agv_ftc*")
    )


def test_kernels_match_the_python_reference(deployment):
    """Membership, controller, observer and reference steps at 10⁴ points, a tenth of them on
    the boundary of the region and of the scheduling box: relative error ≤ 1e-12."""
    doc, _, _, k, c = deployment
    worst = check_kernels(c, k, doc, samples=10_000, seed=12)
    assert all(v <= 1e-12 for v in worst.values()), worst


def test_non_finite_input_is_an_error_and_leaves_the_state_unchanged(deployment):
    c = deployment[-1]
    st, s = c.new_state(np.array([0, 0, 0, 15.0, 0, 0]), np.array([0, 0, 0, 15.0, 0, 0]))
    assert st == 0
    y, r = np.array([0.1, 0.0, 0.0]), np.zeros(6)
    assert c.step(s, y, r)[0] == 0
    before = (list(s.xhat), list(s.xr), s.steps)
    for bad_y, bad_r in ((np.array([np.nan, 0, 0]), r), (y, np.array([0, np.inf, 0, 0, 0, 0]))):
        assert c.step(s, bad_y, bad_r)[0] == -2
        assert (list(s.xhat), list(s.xr), s.steps) == before
    assert c.new_state(np.array([np.nan, 0, 0, 15, 0, 0]), np.zeros(6))[0] == -2
    assert c.membership(np.array([0, 0, np.inf, 15, 0, 0]))[0] == -2
    assert c.control(np.full(12, np.nan), np.zeros(12), np.zeros(6))[0] == -2
    assert c.control(np.zeros(12), np.zeros(12), np.full(6, np.nan))[0] == -2
    assert c.observer_step(np.zeros(12), np.array([np.nan, 0]), np.zeros(3))[0] == -2
    assert c.observer_step(np.zeros(12), np.zeros(2), np.zeros(3), np.inf)[0] == -2
    assert c.reference_step(np.zeros(12), np.full(6, -np.inf))[0] == -2
    null = ctypes.POINTER(ctypes.c_double)()
    assert c.lib.agv_ftc_step(ctypes.byref(s), null, null, null) == -1


def test_the_c_input_contract_flags_what_the_design_does_not_cover(deployment):
    """A finite but huge input gave an absurd command with return code 0, and 1e308 raised
    FE_INVALID inside a kernel. An input beyond AGV_FTC_MAX_ABS is now E_RANGE (−4) with
    nothing changed, before any kernel runs; an estimate outside the region × scheduling box
    takes the step but returns W_REGION (1), never 0, and nothing is clipped."""
    doc, _fm, _, kernels, c = deployment
    lo, hi = kernels.contract["x_lo"], kernels.contract["x_hi"]
    box = {**doc.system.region.bounds, **doc.scheduling_box}
    for j, name in enumerate(doc.system.state_names):
        assert (lo[j], hi[j]) == tuple(box.get(name, (-np.inf, np.inf)))
    x0 = np.array([0, 0, 0, 15.0, 0, 0])
    st, s = c.new_state(x0, x0)
    y, r = np.array([0.1, 0.0, 0.0]), np.zeros(6)
    before = (list(s.xhat), list(s.xr), s.steps)
    for big_y, big_r in ((np.array([1e200, 0, 0]), r), (y, np.array([0, 0, 0, 1e308, 0, 0]))):
        assert c.step(s, big_y, big_r)[0] == -4
        assert (list(s.xhat), list(s.xr), s.steps) == before
    assert c.new_state(np.array([0, 0, 0, 1e308, 0, 0]), x0)[0] == -4
    assert c.step(s, y, r)[0] == 0  # inside: OK
    outside = np.array([0, 0, 0, 25.0, 0, 0])  # Vx = 25 m/s, above the region's 20
    st, s = c.new_state(outside, outside)
    st, u = c.step(s, y, r)
    assert st == 1 and s.steps == 1 and np.all(np.isfinite(u))
    st2, u2 = c.control(np.r_[outside, np.zeros(6)], np.r_[outside, np.zeros(6)], r)
    assert st2 == 0 and np.allclose(u, u2, rtol=1e-12, atol=0)  # the command as computed


class _CInTheLoop(ObserverBasedLoop):
    """The proposed loop with the generated C as observer, controller and reference model."""

    c: CController | None = None

    def drift(self, t, Z, xi):
        X, Xh, Xr = self.split(Z)
        terms = self.plant.terms_at(X)  # the plant's terms once per step, not once per use
        y = self.plant.output(t, X, xi["n"], terms)
        st, s = self.c.new_state(np.zeros(6), np.zeros(6))
        s.steps = round(t / DT)  # the C observer's clock: t = steps·Δt
        ctypes.memmove(s.xhat, Xh[0].ctypes.data, Xh[0].nbytes)
        ctypes.memmove(s.xr, Xr[0].ctypes.data, Xr[0].nbytes)
        st, u = self.c.step(s, y[0], self.r(t))
        assert st == 0
        dxh = (np.array(s.xhat) - Xh[0]) / DT
        dxr = (np.array(s.xr) - Xr[0]) / DT
        dx = self.plant.drift(t, X, u[None], xi["v"], terms)
        self._cache = (Z, self.plant.stacked("h", Z, terms), self.plant.stacked("o", Z, terms))
        return np.hstack([dx, dxh[None], dxr[None]])


def test_closed_loop_with_the_c_code_matches_python(deployment):
    """50 s of the AGV lane change on the same noise: C observer + controller against Python."""
    _, fm, params, k, c = deployment
    sc = double_lane_change(dt=DT)
    mats = params.matrices(6, 12, 2, 3, 3)
    r = reference_input(sc.desired, mats["A_r"], mats["B_r"])
    args = (fm, params.leaky_faults, k.schedule, k.reference, r, sc.f_a, sc.f_s, sc.v_std, sc.n_std)
    py, cl = ObserverBasedLoop(*args), _CInTheLoop(*args)
    cl.c = c
    xd0 = sc.desired(0.0)[0]
    z0 = np.concatenate([sc.x0, sc.xhat0, np.zeros(6), xd0, np.zeros(6)])
    runs = []
    for loop in (py, cl):
        res = simulate_sde(
            loop.drift, loop.diffusion, loop.jump, z0, DT, sc.n_steps, fm.system.jump_intensity,
            n_paths=1, seed=77, extra_sources=loop.sources, record_every=50,
        )  # fmt: skip
        assert not res.events
        runs.append(res.x[0])
    scale = np.max(np.abs(runs[0]), axis=0)
    assert np.max(np.abs(runs[1] - runs[0]) / np.maximum(scale, 1.0)) <= 1e-9


def test_c_example_builds_and_replays_a_logged_run(deployment, tmp_path):
    """examples/c: make, then run on a measurement log written from Python; its u must match."""
    c = deployment[-1]
    build = tmp_path / "build"
    res = subprocess.run(
        ["make", "-C", str(ROOT / "examples" / "c"), f"BUILD={build}"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    rng = np.random.default_rng(5)
    steps = 200
    xhat0 = np.array([0.0, 0.0, 0.0, 15.0, 0.0, 0.0])
    y = np.column_stack([15 * DT * np.arange(steps), 0.05 * rng.standard_normal((steps, 2))])
    r = np.tile([0.0, 0.0, 0.0, 15.0, 0.0, 0.0], (steps, 1))
    r[:, 0] = 15 * DT * np.arange(steps) + 7.5
    log = tmp_path / "log.txt"
    lines = [" ".join(f"{v:.17g}" for v in xhat0)]
    lines += [" ".join(f"{v:.17g}" for v in (*y[j], *r[j])) for j in range(steps)]
    log.write_text("\n".join(lines) + "\n")
    out = subprocess.run([str(build / "agv_ftc_replay"), str(log)], capture_output=True, text=True,
                         check=True).stdout.split("\n")  # fmt: skip
    got = np.array([[float(v) for v in line.split()] for line in out if line.strip()])
    _, s = c.new_state(xhat0, xhat0)
    want = np.array([c.step(s, y[j], r[j])[1] for j in range(steps)])
    assert got.shape == want.shape
    assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))
    # a malformed or cut-short last line is an error, not a silent end (it used to exit 0)
    for tail in ("1.0 2.0 oops", "1.0 2.0"):
        log.write_text("\n".join([*lines, tail]) + "\n")
        bad = subprocess.run([str(build / "agv_ftc_replay"), str(log)], capture_output=True,
                             text=True, check=False)  # fmt: skip
        assert bad.returncode == 2 and f"sample {steps + 1}: malformed" in bad.stderr, bad.stderr
    # a NaN on the 11th sample line is reported as sample 11, as a malformed line is (it said 10)
    nan_lines = list(lines)
    nan_lines[11] = " ".join(["nan", *nan_lines[11].split()[1:]])
    log.write_text("\n".join(nan_lines) + "\n")
    bad = subprocess.run([str(build / "agv_ftc_replay"), str(log)], capture_output=True,
                         text=True, check=False)  # fmt: skip
    assert bad.returncode == 1 and "sample 11: agv_ftc_step returned -2" in bad.stderr, bad.stderr


def test_kernels_run_under_fp_traps_and_ubsan_on_the_region_and_its_boundary(deployment, tmp_path):
    """Every kernel at 2000 points of the region and scheduling box (a tenth on the boundary),
    at every combination of lower bound, upper bound and zero of the bounded states (θ = 0
    among them), with FE_DIVBYZERO/FE_INVALID/FE_OVERFLOW trapping and UBSan's
    float-divide-by-zero: no division by zero anywhere (sin θ/θ computed both branches)."""
    import itertools

    from codegen.check import check_points

    doc, fm, _, _, _ = deployment
    sysm = fm.system
    box = {**sysm.region.bounds, **doc.scheduling_box}
    names = sorted(box)
    corners = []
    for values in itertools.product(*[(box[v][0], box[v][1], 0.0) for v in names]):
        x = np.array(sysm.nominal, dtype=float)
        for v, val in zip(names, values, strict=True):
            lo, hi = box[v]
            x[sysm.state_index(v)] = val if lo <= val <= hi else lo
        corners.append(x)
    pts = np.vstack([check_points(fm, doc.scheduling_box, 2000, np.random.default_rng(3)),
                     np.array(corners)])  # fmt: skip
    assert np.any(pts[:, sysm.state_index("theta")] == 0.0)
    exe = tmp_path / "traps"
    flags = ["-std=c99", "-O0", "-g", "-fsanitize=undefined,float-divide-by-zero",
             "-fno-sanitize-recover=all"]  # fmt: skip
    res = subprocess.run(["gcc", *flags, "-I", str(GENERATED), str(ROOT / "tests" / "c" / "fp_traps.c"),
                          str(GENERATED / "agv_ftc.c"), str(GENERATED / "agv_ftc_kernels.c"), "-lm",
                          "-o", str(exe)], capture_output=True, text=True, check=False)  # fmt: skip
    if res.returncode != 0 and "sanitize" in res.stderr:
        pytest.skip(f"this gcc has no UBSan: {res.stderr[:200]}")
    assert res.returncode == 0, res.stderr
    text = "\n".join(" ".join(f"{v:.17g}" for v in p) for p in pts) + "\n"
    run = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=False)
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])
    assert run.stdout.strip() == f"ok {len(pts)}" and "runtime error" not in run.stderr
