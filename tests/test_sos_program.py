"""SOS programs with known answers, status honesty and certificate checks.

Tolerances: with a Gram margin ε the certified bound is below the true
minimum by at most ε·‖z(x*)‖² (evaluate the Gram identity at the minimiser);
Clarabel's default tolerances (1e-8) add at most 1e-7 on these well-scaled
problems.
"""

from __future__ import annotations

import itertools
import sys

import numpy as np
import pytest
import scipy.linalg
from processes import alive, recording_popen

from toolbox.errors import InfeasibleConstraintError, SOSError
from toolbox.sos import AffinePoly, SOSProgram, half_newton_basis

SOLVER_TOL = 1e-7


def _motzkin(x, y):
    return x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1


def test_known_decomposition_is_certified():
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    # explicit squares, plus 0.1 Σ b(x)² over the basis: strictly inside the SOS cone
    p = (
        (x**2 - 2 * x * y + 3) ** 2
        + (x + y) ** 2
        + 0.1 * (1 + x**2 + y**2 + x**4 + x**2 * y**2 + y**4)
    )
    con = prog.add_sos(p)
    res = prog.solve()
    assert res.status == "optimal" and res.certified, res.summary()
    # the returned Gram reproduces p at random points
    pts = np.random.default_rng(0).uniform(-2, 2, (20, 2))
    for px, py in pts:
        val = sum(
            float(np.asarray(b).ravel() @ Qb @ np.asarray(b).ravel())
            for Qb, b in zip(res.gram(con), _block_vectors(con, px, py), strict=True)
        )
        assert val == pytest.approx(p.numeric()(np.array([px, py]))[0, 0], rel=1e-7)


def _block_vectors(con, px, py):
    out = []
    for blk in con.blocks:
        out.append([px ** con.basis[k][1][0] * py ** con.basis[k][1][1] for k in blk])
    return out


def test_motzkin_is_not_sos_and_the_certificate_checks():
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    prog.add_sos(_motzkin(x, y))
    res = prog.solve()
    assert res.status == "infeasible"
    assert res.infeasibility["holds"], res.infeasibility
    assert not res.certified


def test_motzkin_minus_any_constant_is_not_sos():
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    g = prog.new_scalar("g")
    prog.add_sos(_motzkin(x, y) - g)
    prog.maximize(g)
    assert prog.solve().status == "infeasible"


def test_motzkin_multiple_is_sos_but_boundary():
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    con = prog.add_sos((x**2 + y**2 + 1) * _motzkin(x, y))
    res = prog.solve()
    assert res.status == "optimal"
    check = res.verify().checks[0]
    # the polynomial vanishes at (±1, ±1): every Gram matrix is singular there, so the
    # floating-point rule cannot certify it; it must say so rather than claim success
    assert check.residual < 1e-12 and check.lambda_min > -1e-6
    for px, py in itertools.product((1.0, -1.0), repeat=2):
        zs = _block_vectors(con, px, py)
        assert (
            sum(np.asarray(z) @ Q @ np.asarray(z) for Q, z in zip(res.gram(con), zs, strict=True))
            < 1e-6
        )
    assert res.certified == check.holds


@pytest.mark.parametrize("margin", [1e-6, 1e-4])
def test_univariate_bound(margin):
    prog = SOSProgram(["x"])
    (x,) = prog.x
    g = prog.new_scalar("g")
    prog.add_sos(x**4 - 2 * x**2 + 3 - g, margin=margin)
    prog.maximize(g)
    res = prog.solve()
    assert res.certified, res.summary()
    z2 = 3.0  # ‖(1, x, x²)‖² at x* = ±1
    assert 2.0 - margin * z2 - SOLVER_TOL <= res.objective <= 2.0 + SOLVER_TOL


def test_bivariate_bound():
    # x⁴ + y⁴ − 4xy + 1 has minimum −1 at ±(1, 1); p + 1 = (x² − y²)² + 2(xy − 1)²
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    g = prog.new_scalar("g")
    margin = 1e-7
    prog.add_sos(x**4 + y**4 - 4 * x * y + 1 - g, margin=margin)
    prog.maximize(g)
    res = prog.solve()
    assert res.certified, res.summary()
    assert -1 - margin * 6 - SOLVER_TOL <= res.objective <= -1 + SOLVER_TOL  # ‖z(1, 1)‖² = 6


def test_margin_that_cannot_hold_is_not_certified():
    # Rosenbrock: y² and x⁴ only arise from (y, x²) in the Gram, forcing a singular block,
    # so Gram ⪰ margin·I is infeasible; the engine must not report a certified bound
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    g = prog.new_scalar("g")
    prog.add_sos((1 - x) ** 2 + 100 * (y - x**2) ** 2 - g, margin=1e-6)
    prog.maximize(g)
    res = prog.solve()
    assert not res.certified


def test_dense_bound_with_known_minimum():
    # p = z(x)ᵀ A z(x) + 1.5 with A ⪰ 0 and A z(x*) = 0: min p = 1.5 at x*
    rng = np.random.default_rng(5)
    basis = list(itertools.product(range(3), repeat=2))
    xs = np.array([0.4, -0.7])
    z = np.array([np.prod(xs ** np.array(b)) for b in basis])
    B = rng.standard_normal((8, 9))
    B -= np.outer(B @ z, z) / (z @ z)
    A = B.T @ B
    coef = {}
    for i, bi in enumerate(basis):
        for j, bj in enumerate(basis):
            k = tuple(u + v for u, v in zip(bi, bj, strict=True))
            coef[k] = coef.get(k, 0.0) + A[i, j]
    prog = SOSProgram(["x", "y"])
    p = AffinePoly.constant([[1.5]], 2)
    for k, v in coef.items():
        p = p + AffinePoly.monomial(k, v)
    g = prog.new_scalar("g")
    margin = 1e-7
    con = prog.add_sos(p - g, margin=margin)
    prog.maximize(g)
    res = prog.solve()
    assert sum(con.block_sizes) == 9 and res.certified
    assert 1.5 - margin * (z @ z) - SOLVER_TOL <= res.objective <= 1.5 + SOLVER_TOL


def test_matrix_sos():
    prog = SOSProgram(["x"])
    (x,) = prog.x
    one = AffinePoly.constant([[1.0]], 1)
    M = AffinePoly.block([[x**2 + 1, x], [x, one]])  # yᵀMy = (x y1 + y2)² + y1²
    con = prog.add_matrix_sos(M)
    res = prog.solve()
    assert res.certified, res.summary()
    assert sorted(m for _, m in con.basis) == [(0,), (0,), (1,)]  # bipartite: y1·{1, x}, y2·{1}
    bad = SOSProgram(["x"])
    (x,) = bad.x
    bad.add_matrix_sos(AffinePoly.block([[x**2 + 1, 2 * x], [2 * x, one]]))  # det = 1 − 3x²
    r = bad.solve()
    assert r.status == "infeasible" and r.infeasibility["holds"]
    with pytest.raises(InfeasibleConstraintError, match="monomial x"):
        # no basis element of row 2 pairs with row 1 to give x: false as stated
        bad.add_matrix_sos(AffinePoly.block([[one, x], [x, one]]))


@pytest.mark.parametrize(
    "A",
    [
        np.array([[-1.0, 2.0], [-3.0, -4.0]]),
        # stiff: eigenvalues −1e3 and −1e-2, coupling 1e2, so P has entries from 5e-4 to 5e1;
        # the row scaling of the equations keeps this well conditioned
        np.array([[-1e3, 1e2], [0.0, -1e-2]]),
    ],
)
def test_lyapunov_search_matches_lyapunov_equation(A):
    prog = SOSProgram(["x1", "x2"])
    P = prog.new_symmetric(2, "P")
    Aa = AffinePoly.constant(A, 2)
    prog.add_equality(Aa.T @ P + P @ Aa + AffinePoly.identity(2, 2), name="lyap")
    prog.add_psd(P, name="P>0", margin=1e-6)
    res = prog.solve()
    assert res.certified, res.summary()
    expect = scipy.linalg.solve_continuous_lyapunov(A.T, -np.eye(2))
    np.testing.assert_allclose(res.value(P), expect, rtol=1e-6, atol=1e-7)


def test_polynomial_lyapunov_function():
    # dx1 = -x1 + x2, dx2 = -x1 - x2 - x2³: V = x1² + x2² gives dV = -2x1² - 2x2² - 2x2⁴
    prog = SOSProgram(["x1", "x2"])
    x1, x2 = prog.x
    V = prog.new_poly(degree=2, min_degree=2, name="V")  # a x1² + b x1x2 + c x2²
    a, b, c = (AffinePoly.decision(2, (1, 1), [k]) for k in range(3))
    f1, f2 = -x1 + x2, -x1 - x2 - x2**3
    dV = (2 * x1 * a + x2 * b) * f1 + (x1 * b + 2 * x2 * c) * f2
    prog.add_sos(V - 0.1 * (x1**2 + x2**2), name="V pd")
    prog.add_sos(-dV - 0.1 * (x1**2 + x2**2), name="-dV")
    prog.add_equality(a + c - 2.0, name="normalise")
    res = prog.solve()
    assert res.certified, res.summary()
    Vn, dVn = res.value(V), res.value(dV)
    pts = np.random.default_rng(1).uniform(-3, 3, (2000, 2))
    assert np.all(Vn(pts)[:, 0, 0] > 0) and np.all(dVn(pts)[:, 0, 0] < 0)


def test_unstable_system_has_no_lyapunov_function():
    A = np.array([[0.5, 1.0], [0.0, -1.0]])
    prog = SOSProgram(["x"])
    P = prog.new_symmetric(2)
    Aa = AffinePoly.constant(A, 1)
    prog.add_psd(P - AffinePoly.identity(2, 1))
    prog.add_psd(-(Aa.T @ P + P @ Aa))
    assert prog.solve().status == "infeasible"


def test_regional_bound_by_s_procedure():
    # min x³ on [-1, 2] is -1; x³ is unbounded below globally, so the multipliers are needed
    prog = SOSProgram(["x"])
    (x,) = prog.x
    g = prog.new_scalar("g")
    region = prog.box_multipliers({"x": (-1.0, 2.0)})
    prog.add_sos_on(x**3 - g, region, multiplier_degree=2, margin=1e-7)
    prog.maximize(g)
    res = prog.solve()
    assert res.certified, res.summary()
    assert -1.0 - 1e-5 <= res.objective <= -1.0 + SOLVER_TOL
    glob = SOSProgram(["x"])
    (x,) = glob.x
    g2 = glob.new_scalar("g")
    glob.add_sos(x**3 - g2)
    glob.maximize(g2)
    assert glob.solve().status == "infeasible"  # odd degree: not SOS for any g


def test_optimal_but_unverified_is_not_certified():
    prog = SOSProgram(["x"])
    (x,) = prog.x
    g = prog.new_scalar("g")
    prog.add_sos(x**4 - 2 * x**2 + 3 - g)  # no margin: the optimum is on the boundary
    prog.maximize(g)
    res = prog.solve()
    assert res.status == "optimal"
    assert not res.certified and res.verdict == "not certified"


def test_unbounded_objective():
    prog = SOSProgram(["x"])
    (x,) = prog.x
    g = prog.new_scalar("g")
    prog.add_sos(x**2 + 1)
    prog.maximize(g)
    res = prog.solve()
    assert res.status == "unbounded" and not res.certified


def test_backends_agree():
    out = []
    for backend in ("clarabel", "cvxpy-clarabel", "cvxpy-scs"):
        prog = SOSProgram(["x", "y"])
        x, y = prog.x
        g = prog.new_scalar("g")
        prog.add_sos((1 - x) ** 2 + (y - x**2) ** 2 + x**2 * y**2 + 0.5 - g, margin=1e-6)
        prog.maximize(g)
        r = prog.solve(backend=backend)
        assert r.status in ("optimal", "inaccurate")
        out.append(r.objective)
    assert out[1] == pytest.approx(out[0], abs=1e-6)
    assert out[2] == pytest.approx(out[0], abs=1e-3)  # SCS is first order: 1e-4 accuracy by default


@pytest.mark.parametrize(
    "build,match",
    [
        (lambda p: p.add_sos(AffinePoly.constant([[-1.0]], 1)), "not ≥ 0"),
        (
            lambda p: p.add_equality(AffinePoly.constant([[1.0]], 1)),
            "no decision variables and is false",
        ),
        (lambda p: p.add_sos(p.x[0] ** 3), "no decision variables and is false"),
    ],
)
def test_constant_false_constraints(build, match):
    prog = SOSProgram(["x"])
    with pytest.raises(InfeasibleConstraintError, match=match):
        build(prog)


def test_newton_polytope_of_motzkin():
    assert half_newton_basis([(4, 2), (2, 4), (2, 2), (0, 0)]) == [(0, 0), (1, 1), (1, 2), (2, 1)]


def test_sign_symmetry_splits_blocks():
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    con = prog.add_sos(x**4 + y**4 + x**2 * y**2 + 1)
    assert len(con.blocks) > 1 and sum(con.block_sizes) == len(con.basis)
    assert prog.solve().certified


def test_the_solver_child_starts_with_ctrl_c_ignored():
    """A Ctrl-C while the solver child still imported its modules killed it with its own
    traceback (seen in CI under load). The child now starts with SIGINT ignored: raising SIGINT
    as its very first act must leave it alive (exit code 0; it was 1, KeyboardInterrupt). The
    parent's handler, whatever it was (ignored too, when the suite runs as a background job),
    is put back."""
    import signal
    import subprocess

    from toolbox.sos.interrupt import _start_ignoring_interrupts

    before = signal.getsignal(signal.SIGINT)
    proc = _start_ignoring_interrupts(
        lambda: subprocess.Popen(
            [sys.executable, "-c", "import signal; signal.raise_signal(signal.SIGINT)"]
        )
    )
    assert proc.wait(timeout=60) == 0
    assert signal.getsignal(signal.SIGINT) is before  # the parent's restored


def test_a_ctrl_c_while_the_problem_is_handed_to_the_solver_child_is_not_lost(
    monkeypatch, ctrl_c_raises
):
    """The problem was pickled into the child's start, with SIGINT ignored: a Ctrl-C in that
    time was lost and the design ran on (the flaky Ctrl-C test of test_cli). It now goes
    through a pipe once the child exists, where a Ctrl-C raises at once and ends the child."""
    import os
    import signal
    import time

    from toolbox.sos import interrupt

    started, framed = recording_popen(monkeypatch), []
    real = interrupt._framed

    def framing(blob):
        framed.append(blob)
        if len(framed) == 2:  # the problem, as it is handed over
            os.kill(os.getpid(), signal.SIGINT)
        return real(blob)

    monkeypatch.setattr(interrupt, "_framed", framing)
    with pytest.raises(KeyboardInterrupt):
        interrupt.interruptible(time.sleep, 5.0)
    assert len(framed) == 2 and len(started) == 1
    assert started[0].poll() is not None  # the child is ended, not left to finish


_ORPHAN_SCRIPT = """
import sys, time
from toolbox.sos import interrupt
real = interrupt.subprocess.Popen
def popen(*args, **kwargs):
    proc = real(*args, **kwargs)
    print(proc.pid, flush=True)
    return proc
interrupt.subprocess.Popen = popen
interrupt.interruptible(time.sleep, 120.0)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_solver_child_ends_when_its_parent_is_killed():
    """SIGKILL (or a scheduler's SIGTERM) gives the parent no chance to end its child: the
    child notices that its parent is gone and ends itself, so no solve runs on as an orphan."""
    import os
    import signal
    import subprocess
    import time

    proc = subprocess.Popen([sys.executable, "-c", _ORPHAN_SCRIPT], stdout=subprocess.PIPE,
                            text=True)  # fmt: skip
    child = int(proc.stdout.readline())
    time.sleep(1.0)
    assert alive(child)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 10.0
    while alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive(child)


def test_a_solver_child_that_dies_is_reported_with_its_exit_code():
    """A child killed on its way (out of memory, most often) gives SolverProcessError."""
    import os

    from toolbox.sos.errors import SolverProcessError
    from toolbox.sos.interrupt import interruptible

    with pytest.raises(SolverProcessError, match=r"exit code 3"):
        interruptible(os._exit, 3)


def _slow_solver(seconds: float) -> int:
    """A stand-in for Clarabel in a child: its iteration table on stdout, one row at a time."""
    import time

    for k in range(5):
        print(
            f"  {k}  +{k + 1}.0000e+02  -1.0000e+00  {k + 1}.00e-03  1.00e-04  1.00e-05", flush=True
        )
        time.sleep(seconds / 5)
    return 42


def test_a_long_solve_reports_elapsed_time_iteration_objective_and_gap():
    """Under a heartbeat a solve in a child writes its table to a file the waiting parent reads;
    one in a worker thread reports the time only."""
    import re
    import time

    from toolbox.sos.interrupt import heartbeat, interruptible

    lines: list[str] = []
    with heartbeat(lines.append, every=0.4):
        assert interruptible(_slow_solver, 2.5, separate=True) == 42
    assert len(lines) >= 3 and all(re.match(r"solving: \d+ s", line) for line in lines), lines
    last = re.search(r"iteration (\d), objective ([0-9.e+]+), gap", lines[-1])
    assert last, lines
    assert float(last.group(2)) == (int(last.group(1)) + 1) * 100.0  # the row, parsed
    threaded: list[str] = []
    with heartbeat(threaded.append, every=0.2):
        interruptible(time.sleep, 0.7, separate=False)
    assert threaded and all(re.fullmatch(r"solving: \d+ s", line) for line in threaded), threaded


def test_without_a_heartbeat_the_solvers_output_is_not_captured(capfd):
    from toolbox.sos.interrupt import interruptible

    assert interruptible(_slow_solver, 0.1, separate=True) == 42
    assert "+5.0000e+02" in capfd.readouterr().out  # the child's table reached the terminal


def _lmi_program():
    """min t  s.t.  P ⪯ 4I,  [[tI, I], [I, P]] ⪰ 0  (so t ≥ λmax(P⁻¹) ≥ 1/4)."""
    prog = SOSProgram(["_"])
    P, t = prog.new_symmetric(2, "P"), prog.new_scalar("t")
    eye = AffinePoly.identity(2, 1)
    prog.add_psd(4 * eye - P, name="P ⪯ 4I", margin=1e-6)
    prog.add_psd(AffinePoly.block([[t * eye, eye], [eye, P]]), name="t ⪰ P⁻¹", margin=1e-6)
    prog.minimize(t)
    return prog, t


def test_the_dsdp_backend_solves_an_lmi_program_to_the_same_optimum_with_a_checked_certificate():
    results = {}
    for backend in ("clarabel", "dsdp"):
        prog, t = _lmi_program()
        res = prog.solve(backend=backend)
        assert res.status == "optimal" and res.certified, (backend, res.solver_status)
        results[backend] = res.value(t)
    assert results["dsdp"] == pytest.approx(0.25, rel=1e-4)
    assert results["dsdp"] == pytest.approx(results["clarabel"], rel=1e-5)


def test_a_dsdp_minimum_short_of_its_tolerance_is_accepted_only_when_its_duality_gap_closes():
    """DSDP stopped early (DSDP_UNKNOWN): its multipliers' dual objective bounds the minimum
    from below, and the point is taken as a minimum only when the gap is ≤ GAP_ACCEPT."""
    from toolbox.sos.lmi import GAP_ACCEPT

    prog, t = _lmi_program()
    best = prog.solve(backend="clarabel").value(t)
    seen = set()
    for iterations in range(3, 15):
        prog, t = _lmi_program()
        res = prog.solve(backend="dsdp", max_iter=iterations)
        text = res.solver_status
        primal = res.value(t)
        dual = float(text.split("(dual ")[1].split(",")[0])
        gap = (primal - dual) / max(1.0, abs(primal))
        assert dual <= best + 1e-7 <= primal + 2e-7, (iterations, text)  # a lower bound
        if text.startswith("DSDP_UNKNOWN"):
            accepted = res.status == "optimal"
            assert accepted == (gap <= GAP_ACCEPT), (iterations, text)
            seen.add(accepted)
    assert seen == {True, False}  # both sides of the test were met


def test_the_dsdp_backend_reports_infeasibility_and_refuses_unknown_settings():
    prog = SOSProgram(["_"])
    P = prog.new_symmetric(2, "P")
    eye = AffinePoly.identity(2, 1)
    prog.add_psd(P - 2 * eye, name="P ⪰ 2I")
    prog.add_psd(eye - P, name="P ⪯ I")
    assert prog.solve(backend="dsdp").status == "infeasible"
    prog, _ = _lmi_program()
    with pytest.raises(SOSError, match="unknown dsdp setting 'tol'"):
        prog.solve(backend="dsdp", tol=1e-3)


@pytest.mark.parametrize("backend", ["clarabel", "dsdp"])
def test_a_polynomial_bound_through_the_dual_form_is_certified(backend):
    """max γ s.t. x⁴ − 3x² + x + 5 − γ SOS; dsdp takes a general SOS program through its
    moment LMI and hands back the Gram matrix, which verify() checks like any other."""
    prog = SOSProgram(["x"])
    x = prog.x[0]
    g = prog.new_scalar("g")
    prog.add_sos(x**4 - 3 * x**2 + x + 5 - g, name="p − γ", margin=1e-9)
    prog.maximize(g)
    res = prog.solve(backend=backend)
    xs = np.linspace(-3, 3, 200001)
    true_min = float(np.min(xs**4 - 3 * xs**2 + xs + 5))
    assert res.status == "optimal" and res.certified, res.solver_status
    assert res.value(g) == pytest.approx(true_min, abs=1e-5)  # univariate: SOS is exact


def test_point_sets_the_named_decisions_and_refuses_what_is_not_a_variable():
    prog, t = _lmi_program()
    P = next(v.expr for v in prog.variables if v.name == "P")
    value = np.array([[2.0, 0.5], [0.5, 3.0]])
    d = prog.point({"P": value, "t": 0.7})
    np.testing.assert_array_equal(P.numeric(d).coeffs.sum(axis=0), value)
    assert t.numeric(d).coeffs.sum() == 0.7
    assert prog.point({}).tolist() == [0.0] * prog.n_dec
    with pytest.raises(SOSError, match="'Q' is not a variable"):
        prog.point({"Q": value})
    with pytest.raises(SOSError, match="has shape"):
        prog.point({"P": np.eye(3)})


@pytest.mark.parametrize(
    "start",
    [
        {"P": [[2.0, 0.0], [0.0, 2.0]], "t": 1.0},  # feasible
        {"P": [[9.0, 4.0], [4.0, -1.0]], "t": -3.0},
    ],
)  # infeasible
def test_dsdp_from_a_start_solves_the_same_program(start):
    """DSDP begins at the start (the program moved to z = d − start): the same minimum, its
    certificate checked, and its multipliers' dual objective on the program's own scale."""
    prog, t = _lmi_program()
    best = prog.solve(backend="clarabel").value(t)  # 1/4 and the margins
    prog, t = _lmi_program()
    warm = prog.solve(backend="dsdp", start=prog.point(start))
    assert warm.status == "optimal" and warm.certified, warm.solver_status
    assert warm.value(t) == pytest.approx(best, rel=1e-5)  # as cold DSDP against Clarabel
    for iterations in (6, 200):  # the dual bounds the same minimum, not that of t − t₀
        prog, t = _lmi_program()
        res = prog.solve(backend="dsdp", max_iter=iterations, start=prog.point(start))
        dual = float(res.solver_status.split("(dual ")[1].split(",")[0])
        assert dual <= best + 1e-7 <= res.value(t) + 2e-7, (iterations, res.solver_status)
    with pytest.raises(SOSError, match="start: a finite vector"):
        prog.solve(backend="dsdp", start=np.zeros(prog.n_dec + 1))
