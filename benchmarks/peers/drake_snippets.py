"""drake 1.51.1 snippets (python drake_snippets.py {p1|p1auto|p2|p2auto|p3 L|motzkin} [clarabel|scs|csdp])."""
exec(open(__file__.replace('drake_snippets.py', 'data_block.py')).read())  # gen_problem1/2/3
from pydrake.solvers import (MathematicalProgram, ClarabelSolver, ScsSolver, CsdpSolver)
from pydrake.symbolic import Polynomial, Monomial, Expression

SOLVERS = dict(clarabel=ClarabelSolver, scs=ScsSolver, csdp=CsdpSolver)

def _solve(prog, solver):
    s = SOLVERS[solver]()
    t = time.perf_counter()
    res = s.Solve(prog)          # no initial guess / default options
    t = time.perf_counter() - t
    d = res.get_solver_details()
    st = dict(is_success=res.is_success(), solution_result=str(res.get_solution_result()),
              solver=res.get_solver_id().name())
    if solver == 'clarabel':
        st.update(clarabel_status=d.status, iterations=d.iterations, clarabel_solve_time=d.solve_time)
    return res, st

def _mono(vars_, exps):
    return Monomial({v: int(e) for v, e in zip(vars_, exps) if e})

# ---------------- Problem 1: max g s.t. p - g SOS ----------------
def problem1(solver='clarabel', auto_basis=False):
    coeffs = gen_problem1()
    t0 = time.perf_counter()
    prog = MathematicalProgram()
    x = prog.NewIndeterminates(4, 'x')
    g = prog.NewContinuousVariables(1, 'g')[0]
    d = {_mono(x, e): Expression(c) for e, c in coeffs.items()}
    d[Monomial()] = d[Monomial()] - g                      # p - g
    p = Polynomial(d)
    if auto_basis:   # drake picks the basis from the Newton polytope of p
        Q, basis = prog.AddSosConstraint(p)
    else:            # explicit basis: 81 monomials with exponents in {0,1,2}^4
        basis = np.array([_mono(x, e) for e in itertools.product(range(3), repeat=4)])
        Q = prog.AddSosConstraint(p, basis)
    prog.AddLinearCost(-g)                                # maximize g
    t1 = time.perf_counter()
    res, st = _solve(prog, solver)
    t2 = time.perf_counter()
    return dict(build=t1 - t0, solve=t2 - t1, gram=len(basis), status=st,
                g=res.GetSolution(g) if res.is_success() else None)

# ---------------- Problem 2: M(x) matrix-SOS (no matrix-SOS API in drake: use y^T M y) ----------------
def problem2(solver='clarabel', auto_basis=False):
    Md = gen_problem2()
    t0 = time.perf_counter()
    prog = MathematicalProgram()
    x = prog.NewIndeterminates(2, 'x')
    y = prog.NewIndeterminates(6, 'y')
    d = {}
    for (a, b), C in Md.items():
        for i in range(6):
            for j in range(i, 6):
                c = C[i, j] if i == j else C[i, j] + C[j, i]
                mono = Monomial({x[0]: a, x[1]: b, y[i]: 1, y[j]: 1} if i != j else {x[0]: a, x[1]: b, y[i]: 2}) \
                    if (a or b) else (Monomial({y[i]: 1, y[j]: 1}) if i != j else Monomial(y[i], 2))
                d[mono] = d.get(mono, 0.0) + c
    p = Polynomial({k: Expression(v) for k, v in d.items()})
    if auto_basis:
        Q, basis = prog.AddSosConstraint(p)
    else:   # basis y_i * x^a, |a| <= 2  (36 monomials)
        xm = [Monomial(), Monomial(x[0]), Monomial(x[1]), Monomial(x[0], 2), Monomial({x[0]: 1, x[1]: 1}), Monomial(x[1], 2)]
        basis = np.array([Monomial(y[i]) * m for i in range(6) for m in xm])
        Q = prog.AddSosConstraint(p, basis)
    t1 = time.perf_counter()
    res, st = _solve(prog, solver)
    t2 = time.perf_counter()
    return dict(build=t1 - t0, solve=t2 - t1, gram=len(basis), status=st)

# ---------------- Problem 3: Step-I-like LMI/SOS ----------------
def problem3(L=4, solver='clarabel', auto_basis=False, n=12):
    rules, B = gen_problem3(L, n)
    m = 2
    t0 = time.perf_counter()
    prog = MathematicalProgram()
    x = prog.NewIndeterminates(2, 'x')
    y = prog.NewIndeterminates(n, 'y')
    P = prog.NewSymmetricContinuousVariables(n, 'P')
    prog.AddPositiveSemidefiniteConstraint(P - 1e-3 * np.eye(n))
    xm = [Monomial(), Monomial(x[0]), Monomial(x[1])]
    basis = np.array([Monomial(y[i]) * mm for i in range(n) for mm in xm])      # 36 monomials
    yy = [[(Monomial(y[i]) * Monomial(y[j])) for j in range(n)] for i in range(n)]
    Nall = []
    for r, (A0, A1, A2) in enumerate(rules):
        N = [prog.NewContinuousVariables(m, n, f'N{r}_{k}') for k in range(3)]; Nall.append(N)
        # M_j(x) = C0 + x1 C1 + x2 C2 + (x1^2 + x2^2) I, Ck affine in (P, N) (numpy object arrays)
        C = []
        for k, Ak in enumerate((A0, A1, A2)):
            T = Ak @ P + B @ N[k]
            C.append(-(T + T.T))
        C[0] = C[0] - 1e-3 * np.eye(n)
        d = {}
        for k, xmono in enumerate(xm):
            for i in range(n):
                for j in range(i, n):
                    d[xmono * yy[i][j]] = C[k][i, j] if i == j else 2 * C[k][i, j]
        for i in range(n):
            d[Monomial(x[0], 2) * yy[i][i]] = Expression(1.0)
            d[Monomial(x[1], 2) * yy[i][i]] = Expression(1.0)
        p = Polynomial(d)                      # y^T M_j(x) y
        if auto_basis:
            prog.AddSosConstraint(p)
        else:
            prog.AddSosConstraint(p, basis)
    t1 = time.perf_counter()
    res, st = _solve(prog, solver)
    t2 = time.perf_counter()
    out = dict(build=t1 - t0, solve=t2 - t1, status=st)
    if res.is_success():
        out['check(minEigP-1e-3, minEigMj)'] = check_problem3(
            rules, B, res.GetSolution(P), [[res.GetSolution(Nk) for Nk in N] for N in Nall])
    return out

# ---------------- Motzkin: is it SOS? (it is NOT) ----------------
def motzkin(solver='clarabel'):
    t0 = time.perf_counter()
    prog = MathematicalProgram()
    x = prog.NewIndeterminates(2, 'x')
    X, Y = x[0], x[1]
    e = X**4 * Y**2 + X**2 * Y**4 - 3 * X**2 * Y**2 + 1
    Q, basis = prog.AddSosConstraint(Polynomial(e, x))    # automatic (Newton polytope) basis
    t1 = time.perf_counter()
    res, st = _solve(prog, solver)
    t2 = time.perf_counter()
    out = dict(build=t1 - t0, solve=t2 - t1, gram=len(basis), status=st)
    # same with the full degree-3 basis (10 monomials)
    from pydrake.symbolic import MonomialBasis
    prog2 = MathematicalProgram(); x2 = prog2.NewIndeterminates(2, 'x')
    e2 = x2[0]**4 * x2[1]**2 + x2[0]**2 * x2[1]**4 - 3 * x2[0]**2 * x2[1]**2 + 1
    prog2.AddSosConstraint(Polynomial(e2, x2), MonomialBasis(x2, 3))
    res2, st2 = _solve(prog2, solver)
    out['full_basis_status'] = st2
    return out

if __name__ == '__main__':
    which = sys.argv[1]; solver = sys.argv[2] if len(sys.argv) > 2 else 'clarabel'
    if which == 'p1': print(problem1(solver))
    elif which == 'p1auto': print(problem1(solver, auto_basis=True))
    elif which == 'p2': print(problem2(solver))
    elif which == 'p2auto': print(problem2(solver, auto_basis=True))
    elif which == 'p3': print(problem3(int(sys.argv[3]) if len(sys.argv) > 3 else 4, solver))
    elif which == 'p3auto': print(problem3(int(sys.argv[3]) if len(sys.argv) > 3 else 4, solver, auto_basis=True))
    elif which == 'motzkin': print(motzkin(solver))
