"""SumOfSquares 1.3.1 snippets (python sumofsquares_snippets.py {p1|p2|p3 L|motzkin} [solver])."""
exec(open(__file__.replace('sumofsquares_snippets.py', 'data_block.py')).read())  # gen_problem1/2/3
import sympy as sp
import picos
from SumOfSquares import SOSProblem

def _solve(prob, solver, **opts):
    # picos: by default raises picos.SolutionFailure if no primal solution is found; keep going instead
    t = time.perf_counter()
    try:
        sol = prob.solve(solver=solver, verbosity=0, primals=None, **opts)
    except picos.SolutionFailure as e:
        return None, time.perf_counter() - t, f'SolutionFailure: {e}'
    t = time.perf_counter() - t
    return sol, t, dict(claimed=sol.claimedStatus, primal=sol.primalStatus, dual=sol.dualStatus,
                        problem=sol.problemStatus, searchTime=sol.searchTime, info=sol.info if hasattr(sol,'info') else None)

# ---------------- Problem 1: max g s.t. p - g SOS ----------------
def problem1(solver='cvxopt', sparse=True):
    coeffs = gen_problem1()
    t0 = time.perf_counter()
    x = sp.symbols('x1:5'); g = sp.Symbol('g')
    p = sp.Add(*[c * x[0]**e[0] * x[1]**e[1] * x[2]**e[2] * x[3]**e[3] for e, c in coeffs.items()])
    prob = SOSProblem()
    # sparse=True -> Newton-polytope basis (81 monomials); sparse=False -> all 495 monomials of deg<=8
    con = prob.add_sos_constraint(p - g, list(x), sparse=sparse)
    prob.set_objective('max', prob.sym_to_var(g))
    t1 = time.perf_counter()
    sol, ts, st = _solve(prob, solver)
    t2 = time.perf_counter()
    return dict(build=t1 - t0, solve=t2 - t1, gram=len(con.basis), status=st,
                g=prob.sym_to_var(g).value if sol is not None else None)

# ---------------- Problem 2: M(x) matrix-SOS (feasibility) ----------------
def problem2(solver='cvxopt', sparse=True, **opts):
    # NOTE: with picos' default cvxopt_kktreg=1e-9 CVXOPT crashes here (ArithmeticError: 35 in
    # lapack.gesvd inside cvxopt.misc.update_scaling); pass cvxopt_kktreg=None to make it work.
    Md = gen_problem2()
    t0 = time.perf_counter()
    x1, x2 = sp.symbols('x1 x2')
    M = sp.zeros(6, 6)
    for (a, b), C in Md.items():
        M += sp.Matrix(C) * (x1**a * x2**b)
    prob = SOSProblem()
    con = prob.add_matrix_sos_constraint(M, [x1, x2], sparse=sparse)   # y^T M y SOS internally
    t1 = time.perf_counter()
    try:
        sol, ts, st = _solve(prob, solver, **opts)
    except ArithmeticError as e:
        sol, st = None, f'CVXOPT ArithmeticError: {e}'
    t2 = time.perf_counter()
    return dict(build=t1 - t0, solve=t2 - t1, gram=len(con.basis), status=st)

# ---------------- Problem 3: Step-I-like LMI/SOS ----------------
def problem3(L=4, solver='cvxopt', sparse=True, n=12):
    rules, Bn = gen_problem3(L, n)
    m = 2
    t0 = time.perf_counter()
    x1, x2 = sp.symbols('x1 x2')
    pv = sp.symbols(f'p0:{n*(n+1)//2}')
    P = sp.zeros(n, n); k = 0
    for i in range(n):
        for j in range(i, n):
            P[i, j] = P[j, i] = pv[k]; k += 1
    prob = SOSProblem()
    # P - 1e-3 I PSD: plain picos LMI on the picos variables mapped from the sympy symbols
    prob.add_constraint(prob.sp_mat_to_picos(P) - 1e-3 * picos.I(n) >> 0)
    Bs = sp.Matrix(Bn)
    grams, Nall = [], []
    for r, (A0, A1, A2) in enumerate(rules):
        N = [sp.Matrix(m, n, sp.symbols(f'n{r}_{d}_0:{m*n}')) for d in range(3)]; Nall.append(N)
        Nx = N[0] + x1 * N[1] + x2 * N[2]
        Ax = sp.Matrix(A0) + x1 * sp.Matrix(A1) + x2 * sp.Matrix(A2)
        T = Ax * P + Bs * Nx
        Mj = -(T + T.T) + (x1**2 + x2**2 - sp.Rational(1, 1000)) * sp.eye(n)
        con = prob.add_matrix_sos_constraint(Mj, [x1, x2], sparse=sparse)
        grams.append(len(con.basis))
    t1 = time.perf_counter()
    sol, ts, st = _solve(prob, solver)
    t2 = time.perf_counter()
    out = dict(build=t1 - t0, solve=t2 - t1, grams=grams, status=st)
    if sol is not None and prob.sym_to_var(pv[0]).value is not None:   # a-posteriori check
        val = lambda M: np.array([[float(prob.sym_to_var(e).value) for e in M.row(i)] for i in range(M.rows)])
        out['check(minEigP-1e-3, minEigMj)'] = check_problem3(rules, Bn, val(P), [[val(Nd) for Nd in N] for N in Nall])
    return out

# ---------------- Motzkin: is it SOS? (it is NOT) ----------------
def motzkin(solver='cvxopt', sparse=True):
    x, y = sp.symbols('x y')
    t0 = time.perf_counter()
    prob = SOSProblem()
    con = prob.add_sos_constraint(x**4*y**2 + x**2*y**4 - 3*x**2*y**2 + 1, [x, y], sparse=sparse)
    t1 = time.perf_counter()
    sol, ts, st = _solve(prob, solver)
    t2 = time.perf_counter()
    return dict(build=t1 - t0, solve=t2 - t1, gram=len(con.basis), status=st)

if __name__ == '__main__':
    which = sys.argv[1]; solver = sys.argv[2] if len(sys.argv) > 2 else 'cvxopt'
    if which == 'p1': print(problem1(solver))
    elif which == 'p1dense': print(problem1(solver, sparse=False))
    elif which == 'p2': print(problem2(solver))
    elif which == 'p2noreg': print(problem2(solver, cvxopt_kktreg=None))
    elif which == 'p3': print(problem3(int(sys.argv[3]) if len(sys.argv) > 3 else 4, solver))
    elif which == 'motzkin': print(motzkin(solver)); print(motzkin(solver, sparse=False))
