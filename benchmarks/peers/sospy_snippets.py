"""SOSPy 0.2.9 snippets (python sospy_snippets.py {p1|p2|p2mineq|p3 L|motzkin} [solver])."""
# SOSPy/sosgetsol.py does `from IPython.display import display, Math` at import time and IPython is
# is not a dependency of SOSPy, so `import SOSPy` fails without it. Stub it (only used for printing).
import sys, types
if 'IPython' not in sys.modules:
    _ip = types.ModuleType('IPython'); _ipd = types.ModuleType('IPython.display')
    _ipd.display = lambda *a, **k: None; _ipd.Math = lambda *a, **k: None
    _ip.display = _ipd; sys.modules['IPython'] = _ip; sys.modules['IPython.display'] = _ipd

exec(open(__file__.replace('sospy_snippets.py', 'data_block.py')).read())  # gen_problem1/2/3
import io, contextlib
import sympy as sp
from SOSPy import sosprogram, sosineq, sossetobj, sossolve, sosmatrixineq

def _solve(sos, solver):
    # sossolve prints a lot (and solver logs); capture it
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        sos = sossolve(sos, {'solver': solver}, verbose=0)
    return sos, buf.getvalue()

# ---------------- Problem 1: max g s.t. p - g SOS ----------------
def problem1(solver='cvxopt'):
    coeffs = gen_problem1()
    t0 = time.perf_counter()
    x = sp.symbols('x1:5'); g = sp.Symbol('g')
    p = sp.Add(*[c * x[0]**e[0] * x[1]**e[1] * x[2]**e[2] * x[3]**e[3] for e, c in coeffs.items()])
    sos = sosprogram(list(x), [g])          # independent vars, decision vars
    sos = sosineq(sos, p - g)               # p - g is SOS
    sos = sossetobj(sos, -g)                # minimize -g
    t1 = time.perf_counter()
    sos, log = _solve(sos, solver)
    t2 = time.perf_counter()
    info = sos.solinfo['info']
    gval = sos.solinfo['decvar']['primal'][0] if sos.solinfo['decvar'] else None
    return dict(build=t1 - t0, solve=t2 - t1, solver_cpusec=info.get('cpusec'),
                status=info.get('status'), info=info, g=gval)

# ---------------- Problem 2: M(x) matrix-SOS (feasibility) ----------------
def problem2(solver='cvxopt', option='quadraticMineq'):
    Md = gen_problem2()
    t0 = time.perf_counter()
    x1, x2 = sp.symbols('x1 x2')
    M = sp.zeros(6, 6)
    for (a, b), C in Md.items():
        M += sp.Matrix(C) * (x1**a * x2**b)
    sos = sosprogram([x1, x2])
    # option='quadraticMineq' (default): y^T M y SOS with 'sparsemultipartite' basis
    # option='Mineq': SOSTOOLS native matrix-SOS (kron) formulation
    sos = sosmatrixineq(sos, M, option)
    t1 = time.perf_counter()
    sos, log = _solve(sos, solver)
    t2 = time.perf_counter()
    info = sos.solinfo['info']
    return dict(build=t1 - t0, solve=t2 - t1, solver_cpusec=info.get('cpusec'),
                status=info.get('status'), info=info)

# ---------------- Problem 3: Step-I-like LMI/SOS ----------------
# mode='quadraticMineq' : sosmatrixineq(sos, M) (default SOSPy API)  -> BROKEN for 12x12 (wrong Newton basis,
#                         reports 'infeasible'); kept for reference.
# mode='Mineq'          : sosmatrixineq(sos, M, 'Mineq') for M_j; P via y^T P y (Mineq crashes on constant matrices)
# mode='manual'         : own indeterminates y1..y12 in the vartable, sosineq(sos, y^T M y) (plain 'ineq' basis)
def problem3(L=4, solver='scs', mode='Mineq', n=12):
    rules, Bn = gen_problem3(L, n)
    m = 2
    t0 = time.perf_counter()
    x1, x2 = sp.symbols('x1 x2')
    ys = list(sp.symbols(f'y1:{n+1}'))
    pv = sp.symbols(f'p0:{n*(n+1)//2}')
    P = sp.zeros(n, n); k = 0
    for i in range(n):
        for j in range(i, n):
            P[i, j] = P[j, i] = pv[k]; k += 1
    Nsyms, Ns = [], []
    for r in range(L):
        N = []
        for d in range(3):
            s = sp.symbols(f'n{r}_{d}_0:{m*n}'); Nsyms += list(s)
            N.append(sp.Matrix(m, n, s))
        Ns.append(N)
    vt = [x1, x2] if mode == 'quadraticMineq' else [x1, x2] + ys
    sos = sosprogram(vt, list(pv) + Nsyms)
    Bs = sp.Matrix(Bn); yv = sp.Matrix(ys)
    Pc = P - sp.Rational(1, 1000) * sp.eye(n)
    if mode == 'quadraticMineq':
        sos = sosmatrixineq(sos, Pc)
    else:   # constant matrix PSD <=> y^T Pc y SOS (basis = y, 12 monomials)
        sos = sosineq(sos, sp.expand((yv.T * Pc * yv)[0, 0]))
    for r, (A0, A1, A2) in enumerate(rules):
        Ax = sp.Matrix(A0) + x1 * sp.Matrix(A1) + x2 * sp.Matrix(A2)
        Nx = Ns[r][0] + x1 * Ns[r][1] + x2 * Ns[r][2]
        T = Ax * P + Bs * Nx
        Mj = -(T + T.T) + (x1**2 + x2**2 - sp.Rational(1, 1000)) * sp.eye(n)
        if mode == 'quadraticMineq':
            sos = sosmatrixineq(sos, Mj)
        elif mode == 'Mineq':
            sos = sosmatrixineq(sos, Mj, 'Mineq')
        else:
            sos = sosineq(sos, sp.expand((yv.T * Mj * yv)[0, 0]))
        print(f'  [sospy p3] rule {r} constraint added at {time.perf_counter()-t0:.1f}s', file=sys.stderr, flush=True)
    t1 = time.perf_counter()
    print(f'  [sospy p3] build done {t1-t0:.1f}s, calling sossolve', file=sys.stderr, flush=True)
    sos, log = _solve(sos, solver)
    t2 = time.perf_counter()
    info = sos.solinfo['info']
    out = dict(build=t1 - t0, solve=t2 - t1, solver_cpusec=info.get('cpusec'),
               status=info.get('status'), info=info,
               warnings=[l for l in log.splitlines() if 'arning' in l])
    if sos.solinfo['decvar']:   # a-posteriori check of the returned point (decvar order = pv + Nsyms)
        vals = dict(zip(list(pv) + Nsyms, sos.solinfo['decvar']['primal']))
        Pn = np.array(P.subs(vals), dtype=float)
        Nn = [[np.array(Ns[r][d].subs(vals), dtype=float) for d in range(3)] for r in range(L)]
        out['check(minEigP-1e-3, minEigMj)'] = check_problem3(rules, Bn, Pn, Nn)
    return out

# ---------------- Motzkin: is x^4y^2 + x^2y^4 - 3x^2y^2 + 1 SOS? (it is NOT) ----------------
def motzkin(solver='cvxopt'):
    x, y = sp.symbols('x y')
    t0 = time.perf_counter()
    sos = sosprogram([x, y])
    sos = sosineq(sos, x**4*y**2 + x**2*y**4 - 3*x**2*y**2 + 1)
    t1 = time.perf_counter()
    sos, log = _solve(sos, solver)
    t2 = time.perf_counter()
    info = sos.solinfo['info']
    return dict(build=t1 - t0, solve=t2 - t1, status=info.get('status'), info=info,
                printed_warnings=[l for l in log.splitlines() if 'arning' in l or 'esidual' in l])

if __name__ == '__main__':
    which = sys.argv[1]; solver = sys.argv[2] if len(sys.argv) > 2 else 'cvxopt'
    if which == 'p1': print(problem1(solver))
    elif which == 'p2': print(problem2(solver))
    elif which == 'p2mineq': print(problem2(solver, 'Mineq'))
    elif which == 'p3': print(problem3(int(sys.argv[3]) if len(sys.argv) > 3 else 4, solver, sys.argv[4] if len(sys.argv) > 4 else 'Mineq'))
    elif which == 'motzkin': print(motzkin(solver))
