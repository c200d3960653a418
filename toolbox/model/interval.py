"""Interval arithmetic over CasADi SX expression graphs.

Used to bound non-polynomial atoms, Jacobian entries (Lipschitz constants)
and membership functionals rigorously over boxes. Evaluation walks the
instruction list of a CasADi ``Function`` and is vectorised over many boxes.
Every result is widened outward by one ulp per operation, so rounding in
numpy's elementary functions (accurate to about one ulp) cannot make an
enclosure too tight.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from toolbox.errors import ModelError

__all__ = ["Interval", "enclose", "grid_cells", "interval_function"]

_TWO_PI = 2.0 * math.pi


class Interval:
    """Vectorised closed intervals ``[lo, hi]`` (numpy arrays of equal shape)."""

    __slots__ = ("hi", "lo")

    def __init__(self, lo, hi=None) -> None:
        self.lo = np.asarray(lo, dtype=float)
        self.hi = self.lo if hi is None else np.asarray(hi, dtype=float)

    def widen(self) -> Interval:
        """One-ulp outward widening; keeps the enclosure rigorous under rounding.

        Returns
        -------
        Interval
            The enclosure, one ulp wider on each side.
        """
        return Interval(np.nextafter(self.lo, -np.inf), np.nextafter(self.hi, np.inf))


def _mul(a: Interval, b: Interval) -> Interval:
    with np.errstate(invalid="ignore"):
        p = np.stack([a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi])
    p = np.where(np.isnan(p), 0.0, p)  # 0·inf: the product of a zero bound with an infinite one
    return Interval(p.min(axis=0), p.max(axis=0))


def _inv(b: Interval) -> Interval:
    straddles = (b.lo <= 0.0) & (b.hi >= 0.0)
    with np.errstate(divide="ignore"):
        lo = np.where(straddles, -np.inf, 1.0 / b.hi)
        hi = np.where(straddles, np.inf, 1.0 / b.lo)
    return Interval(lo, hi)


def _sin(a: Interval) -> Interval:
    lo, hi = a.lo, a.hi
    full = (hi - lo) >= _TWO_PI
    slo, shi = np.sin(lo), np.sin(hi)
    out_lo = np.minimum(slo, shi)
    out_hi = np.maximum(slo, shi)
    k = np.ceil((lo - math.pi / 2) / _TWO_PI)
    has_max = math.pi / 2 + _TWO_PI * k <= hi
    k = np.ceil((lo + math.pi / 2) / _TWO_PI)
    has_min = -math.pi / 2 + _TWO_PI * k <= hi
    out_hi = np.where(has_max | full, 1.0, out_hi)
    out_lo = np.where(has_min | full, -1.0, out_lo)
    return Interval(out_lo, out_hi)


def _monotone(fn, a: Interval, increasing: bool = True) -> Interval:
    with np.errstate(invalid="ignore", divide="ignore"):
        flo, fhi = fn(a.lo), fn(a.hi)
    return Interval(flo, fhi) if increasing else Interval(fhi, flo)


def _int_power(a: Interval, n: int) -> Interval:
    if n == 0:
        return Interval(np.ones_like(a.lo))
    if n < 0:
        return _inv(_int_power(a, -n))
    plo, phi = a.lo**n, a.hi**n
    if n % 2 == 1:
        return Interval(plo, phi)
    straddles = (a.lo < 0) & (a.hi > 0)
    lo = np.where(straddles, 0.0, np.minimum(plo, phi))
    hi = np.maximum(plo, phi)
    return Interval(lo, hi)


def _power(a: Interval, e: Interval) -> Interval:
    if np.all(e.lo == e.hi) and np.unique(e.lo).size == 1:
        p = float(np.ravel(e.lo)[0])
        if p == round(p):
            return _int_power(a, round(p))
        if p > 0:
            lo = np.where(a.lo < 0, np.nan, np.maximum(a.lo, 0.0) ** p)
            return Interval(lo, np.where(a.lo < 0, np.nan, a.hi**p))
        with np.errstate(divide="ignore", invalid="ignore"):
            return Interval(
                np.where(a.lo <= 0, np.nan, a.hi**p), np.where(a.lo <= 0, np.nan, a.lo**p)
            )
    # x^y = exp(y log x) for a varying exponent
    return _monotone(np.exp, _mul(e, _monotone(np.log, a)))


def _hull_zero(x: Interval) -> Interval:
    return Interval(np.minimum(x.lo, 0.0), np.maximum(x.hi, 0.0))


def _compare(op: int, a: Interval, b: Interval) -> Interval:
    if op == ca.OP_LT:
        sure, never = a.hi < b.lo, a.lo >= b.hi
    elif op == ca.OP_LE:
        sure, never = a.hi <= b.lo, a.lo > b.hi
    elif op == ca.OP_EQ:
        sure = (a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo)
        never = (a.hi < b.lo) | (a.lo > b.hi)
    else:  # OP_NE
        sure = (a.hi < b.lo) | (a.lo > b.hi)
        never = (a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo)
    lo = np.where(sure, 1.0, 0.0)
    hi = np.where(never, 0.0, 1.0)
    return Interval(lo, hi)


#: Increasing functions on a domain: (numpy function, lower end, upper end).
_DOMAIN_MONOTONE = {
    ca.OP_LOG1P: (np.log1p, -1.0, np.inf),
    ca.OP_ATANH: (np.arctanh, -1.0, 1.0),
    ca.OP_ACOSH: (np.arccosh, 1.0, np.inf),
}
if hasattr(ca, "OP_ERFINV"):
    _v = ca.SX.sym("v")
    _ERFINV = ca.Function("erfinv", [_v], [ca.erfinv(_v)])

    def _erfinv(a: np.ndarray) -> np.ndarray:
        """CasADi's own erfinv (it differs from scipy's by ~1e-10: the model runs CasADi's)."""
        a = np.asarray(a, dtype=float)
        return np.asarray(_ERFINV(a.ravel()[None, :]), dtype=float).reshape(a.shape)

    _DOMAIN_MONOTONE[ca.OP_ERFINV] = (_erfinv, -1.0, 1.0)


def _unary(op: int, a: Interval) -> Interval:
    if op == ca.OP_NEG:
        return Interval(-a.hi, -a.lo)
    if op == ca.OP_SQ:
        return _int_power(a, 2)
    if op == ca.OP_TWICE:
        return Interval(2 * a.lo, 2 * a.hi)
    if op == ca.OP_INV:
        return _inv(a)
    if op == ca.OP_SIN:
        return _sin(a)
    if op == ca.OP_COS:
        return _sin(Interval(a.lo + math.pi / 2, a.hi + math.pi / 2))
    if op == ca.OP_EXP:
        return _monotone(np.exp, a)
    if op == ca.OP_LOG:
        out = _monotone(np.log, a)
        return Interval(np.where(a.lo <= 0, -np.inf, out.lo), np.where(a.hi <= 0, np.nan, out.hi))
    if op == ca.OP_SQRT:
        out = _monotone(np.sqrt, Interval(np.maximum(a.lo, 0.0), a.hi))
        return Interval(np.where(a.lo < 0, np.nan, out.lo), out.hi)
    if op in (ca.OP_ATAN, ca.OP_TANH, ca.OP_SINH, ca.OP_ASINH, ca.OP_ERF, ca.OP_EXPM1):
        fn = {
            ca.OP_ATAN: np.arctan,
            ca.OP_TANH: np.tanh,
            ca.OP_SINH: np.sinh,
            ca.OP_ASINH: np.arcsinh,
            ca.OP_ERF: np.vectorize(math.erf),
            ca.OP_EXPM1: np.expm1,
        }[op]
        return _monotone(fn, a)
    if op in _DOMAIN_MONOTONE:  # increasing on a domain [lo, hi]; nan outside it
        fn, dlo, dhi = _DOMAIN_MONOTONE[op]
        bad = (a.lo < dlo) | (a.hi > dhi)
        out = _monotone(fn, Interval(np.clip(a.lo, dlo, dhi), np.clip(a.hi, dlo, dhi)))
        return Interval(np.where(bad, np.nan, out.lo), np.where(bad, np.nan, out.hi))
    if op == ca.OP_COSH:
        m = _int_power(a, 2)  # cosh is even and increasing in |x|
        return Interval(np.cosh(np.sqrt(m.lo)), np.cosh(np.sqrt(m.hi)))
    if op == ca.OP_FABS:
        straddles = (a.lo < 0) & (a.hi > 0)
        lo = np.where(straddles, 0.0, np.minimum(np.abs(a.lo), np.abs(a.hi)))
        return Interval(lo, np.maximum(np.abs(a.lo), np.abs(a.hi)))
    if op == ca.OP_TAN:
        k_lo = np.floor((a.lo + math.pi / 2) / math.pi)
        k_hi = np.floor((a.hi + math.pi / 2) / math.pi)
        out = _monotone(np.tan, a)
        pole = k_lo != k_hi
        return Interval(np.where(pole, -np.inf, out.lo), np.where(pole, np.inf, out.hi))
    if op in (ca.OP_ASIN, ca.OP_ACOS):
        bad = (a.lo < -1) | (a.hi > 1)
        clipped = Interval(np.clip(a.lo, -1, 1), np.clip(a.hi, -1, 1))
        out = (
            _monotone(np.arcsin, clipped)
            if op == ca.OP_ASIN
            else _monotone(np.arccos, clipped, increasing=False)
        )
        return Interval(np.where(bad, np.nan, out.lo), np.where(bad, np.nan, out.hi))
    if op == ca.OP_SIGN:
        return Interval(np.sign(a.lo), np.sign(a.hi))
    if op in (ca.OP_FLOOR, ca.OP_CEIL):
        fn = np.floor if op == ca.OP_FLOOR else np.ceil
        return _monotone(fn, a)
    if op == ca.OP_NOT:
        return Interval(
            np.where(a.lo == 0 & (a.hi == 0), 1.0, 0.0), np.where((a.lo > 0) | (a.hi < 0), 0.0, 1.0)
        )
    raise _no_rule(op)


def _no_rule(op: int) -> ModelError:
    name = next((k[3:].lower() for k in dir(ca) if k.startswith("OP_") and getattr(ca, k) == op),
                str(op))  # fmt: skip
    return ModelError(
        f"interval arithmetic has no rule for the CasADi operation '{name}', so the bounds of a "
        "term that uses it cannot be certified; rewrite the term with elementary functions "
        "(exp, log, sqrt, sin, cos, tan, atan, tanh, sinh, cosh, erf, powers)"
    )


def _binary(op: int, a: Interval, b: Interval) -> Interval:
    if op == ca.OP_ADD:
        return Interval(a.lo + b.lo, a.hi + b.hi)
    if op == ca.OP_SUB:
        return Interval(a.lo - b.hi, a.hi - b.lo)
    if op == ca.OP_MUL:
        return _mul(a, b)
    if op == ca.OP_DIV:
        return _mul(a, _inv(b))
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        return _power(a, b)
    if op == ca.OP_FMIN:
        return Interval(np.minimum(a.lo, b.lo), np.minimum(a.hi, b.hi))
    if op == ca.OP_FMAX:
        return Interval(np.maximum(a.lo, b.lo), np.maximum(a.hi, b.hi))
    if op in (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE):
        return _compare(op, a, b)
    if op == ca.OP_IF_ELSE_ZERO:
        surely = (a.lo > 0) | (a.hi < 0)
        never = (a.lo == 0) & (a.hi == 0)
        h = _hull_zero(b)
        lo = np.where(surely, b.lo, np.where(never, 0.0, h.lo))
        hi = np.where(surely, b.hi, np.where(never, 0.0, h.hi))
        return Interval(lo, hi)
    if op in (ca.OP_AND, ca.OP_OR):
        return Interval(np.zeros_like(a.lo), np.ones_like(a.lo))
    if op == ca.OP_HYPOT:
        return _unary(ca.OP_SQRT, _binary(ca.OP_ADD, _int_power(a, 2), _int_power(b, 2)))
    if op == ca.OP_ATAN2:
        return _atan2(a, b)
    raise _no_rule(op)


def _atan2(y: Interval, x: Interval) -> Interval:
    """``atan2(y, x)``: exact from the four corners where x > 0 (no branch cut), else [−π, π]."""
    right = x.lo > 0
    with np.errstate(invalid="ignore"):
        corners = np.stack([np.arctan2(yy, xx) for yy in (y.lo, y.hi) for xx in (x.lo, x.hi)])
    lo = np.where(right, corners.min(axis=0), -math.pi)
    hi = np.where(right, corners.max(axis=0), math.pi)
    return Interval(lo, hi)


def interval_function(fn: ca.Function, lo: np.ndarray, hi: np.ndarray) -> Interval:
    """Enclose the range of ``fn`` (one vector input, one output) over boxes.

    Parameters
    ----------
    fn : casadi.Function
        Function of a single dense column input with a single output.
    lo, hi : ndarray, shape (N, n_in)
        Corners of N boxes.

    Returns
    -------
    Interval
        Arrays of shape (N, n_out) (output non-zeros in column-major order).
        Entries are ``±inf`` where a division straddles zero, ``nan`` where a
        function is evaluated outside its domain.
    """
    lo = np.atleast_2d(np.asarray(lo, dtype=float))
    hi = np.atleast_2d(np.asarray(hi, dtype=float))
    n_boxes = lo.shape[0]
    work: dict[int, Interval] = {}
    n_out = fn.nnz_out(0)
    out_lo = np.zeros((n_boxes, n_out))
    out_hi = np.zeros((n_boxes, n_out))
    binary = {
        ca.OP_ADD,
        ca.OP_SUB,
        ca.OP_MUL,
        ca.OP_DIV,
        ca.OP_POW,
        ca.OP_CONSTPOW,
        ca.OP_FMIN,
        ca.OP_FMAX,
        ca.OP_LT,
        ca.OP_LE,
        ca.OP_EQ,
        ca.OP_NE,
        ca.OP_IF_ELSE_ZERO,
        ca.OP_AND,
        ca.OP_OR,
        ca.OP_HYPOT,
        ca.OP_ATAN2,
    }
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        ins = fn.instruction_input(k)
        outs = fn.instruction_output(k)
        if op == ca.OP_INPUT:
            work[outs[0]] = Interval(lo[:, ins[1]], hi[:, ins[1]])
        elif op == ca.OP_OUTPUT:
            iv = work[ins[0]]
            out_lo[:, outs[1]] = iv.lo
            out_hi[:, outs[1]] = iv.hi
        elif op == ca.OP_CONST:
            work[outs[0]] = Interval(np.full(n_boxes, fn.instruction_constant(k)))
        elif op == ca.OP_ASSIGN:
            work[outs[0]] = work[ins[0]]
        elif op in binary:
            work[outs[0]] = _binary(op, work[ins[0]], work[ins[1]]).widen()
        else:
            work[outs[0]] = _unary(op, work[ins[0]]).widen()
    return Interval(out_lo, out_hi)


def grid_cells(
    lo: np.ndarray, hi: np.ndarray, dims: list[int], cells: int
) -> tuple[np.ndarray, np.ndarray]:
    """Split the box [lo, hi] into ``cells`` equal parts along each axis in ``dims``.

    Returns the corners (M, n) of the ``cells ** len(dims)`` sub-boxes; other
    axes keep their full range.

    Parameters
    ----------
    lo : ndarray
        (n,) lower corner.
    hi : ndarray
        (n,) upper corner.
    dims : list[int]
        The axes split.
    cells : int
        Parts per axis.

    Returns
    -------
    tuple[ndarray, ndarray]
        The lower and upper corners, each (M, n), of the sub-boxes.
    """
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    if not dims:
        return lo[None, :].copy(), hi[None, :].copy()
    edges = [np.linspace(lo[d], hi[d], cells + 1) for d in dims]
    idx = np.stack(np.meshgrid(*[np.arange(cells)] * len(dims), indexing="ij"), -1).reshape(
        -1, len(dims)
    )
    clo = np.repeat(lo[None, :], idx.shape[0], axis=0)
    chi = np.repeat(hi[None, :], idx.shape[0], axis=0)
    for a, d in enumerate(dims):
        clo[:, d] = edges[a][idx[:, a]]
        chi[:, d] = edges[a][idx[:, a] + 1]
    chi[:, dims] = np.maximum(chi[:, dims], clo[:, dims])
    return clo, chi


def enclose(
    fn: ca.Function, lo: np.ndarray, hi: np.ndarray, dims: list[int], cells: int
) -> Interval:
    """Union over a uniform subdivision of the interval enclosures of ``fn``.

    Subdividing the axes ``dims`` into ``cells`` parts each shrinks the
    overestimation of naive interval evaluation roughly in proportion.
    Returns the hull, shape (n_out,).

    Parameters
    ----------
    fn : ca.Function
        A CasADi function of the state.
    lo : ndarray
        (n,) lower corner.
    hi : ndarray
        (n,) upper corner.
    dims : list[int]
        The axes subdivided.
    cells : int
        Parts per axis.

    Returns
    -------
    Interval
        The hull, shape (n_out,).
    """
    clo, chi = grid_cells(lo, hi, dims, cells)
    iv = interval_function(fn, clo, chi)
    return Interval(iv.lo.min(axis=0), iv.hi.max(axis=0))
