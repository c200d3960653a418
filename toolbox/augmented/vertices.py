"""Rule matrices of the augmented system (8) at points and at the vertices of a scheduling box.

After the sector construction the rule matrices ``A_i(x), B_i(x), …`` are
polynomial in the states that are not premise variables (for the AGV: Vy and
Vθ). With constant Lyapunov matrices and constant gains the design conditions
are affine in these matrices, so when the matrices are multi-affine in those
*scheduling variables* the conditions hold on a box of them if and only if
they hold at its corners. This module finds the scheduling variables, checks
multi-affinity, and evaluates the augmented matrices.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from toolbox.augmented.faults import FaultModelSpec, augment
from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import FuzzyModel

__all__ = [
    "MEMBERSHIPS",
    "AugmentedRules",
    "augmented_rules",
    "corner_states",
    "corner_weights",
    "plant_gain_conditions",
    "scheduling_box",
    "scheduling_corners",
    "scheduling_variables",
    "vertex_conditions",
    "with_fault_models",
]

MEMBERSHIPS = ("independent", "shared")

_NAMES = ("A", "B", "G", "H", "O", "C", "S")
_CONSTANT_IN_SCHEDULING = ("H", "O")  # they enter the conditions quadratically


def scheduling_variables(fm: FuzzyModel) -> tuple[str, ...]:
    """States on which some rule matrix still depends polynomially.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.

    Returns
    -------
    tuple[str, ...]
        Their names.

    Raises
    ------
    SynthesisError
        When a rule matrix is not multi-affine in them (a square or higher power
        of one variable), or when ``H`` or ``O`` depend on them: the corner
        enumeration would then not be exact.
    """
    names = fm.system.state_names
    used: set[int] = set()
    for key in _NAMES:
        for i, mat in enumerate(fm.matrices.get(key, [])):
            for e, c in zip(mat.exponents, mat.coeffs, strict=True):
                if not np.any(c):
                    continue
                if np.any(e > 1):
                    raise SynthesisError(
                        f"rule {i}: {key} contains the monomial "
                        f"{_monomial_text(e, names)}, a power of one state; corner enumeration "
                        "needs matrices that are affine in each non-premise state. Make that "
                        "state a premise variable (premise_states=...) or refactor the model."
                    )
                if key in _CONSTANT_IN_SCHEDULING and np.any(e):
                    raise SynthesisError(
                        f"rule {i}: {key} depends on {_monomial_text(e, names)}; the diffusion "
                        "and jump matrices enter the conditions quadratically and must not "
                        "depend on non-premise states. Make those states premise variables."
                    )
                used.update(int(k) for k in np.flatnonzero(e))
    return tuple(names[k] for k in sorted(used))


def _monomial_text(e: np.ndarray, names: tuple[str, ...]) -> str:
    parts = [f"{names[k]}^{int(p)}" if p > 1 else names[k] for k, p in enumerate(e) if p]
    return "·".join(parts) or "1"


def _missing_bounds_error(missing: list[str]) -> SynthesisError:
    example = ", ".join(f"{v} = [lo, hi]" for v in missing)
    return SynthesisError(
        f"the rule matrices depend on {missing}, which the modelling region does not bound. "
        f"Give the range each will take in the closed loop: in the design file, "
        f"[design.scheduling_bounds] {example}; in Python, "
        f"DesignParameters(scheduling_bounds={{{', '.join(repr(v) + ': (lo, hi)' for v in missing)}}}). "
        "Or add the state to the model's region, which makes it a premise variable"
    )


def scheduling_box(
    fm: FuzzyModel, bounds: Mapping[str, tuple[float, float]] | None = None
) -> dict[str, tuple[float, float]]:
    """The box of the scheduling variables: the given bounds, else the modelling region's.

    Parameters
    ----------
    fm : FuzzyModel
    bounds : mapping or None
        ``DesignParameters.scheduling_bounds``. A scheduling variable it does
        not name takes its bound from the region of the plant.

    Returns
    -------
    dict
        ``name → (lo, hi)`` for every variable of :func:`scheduling_variables`.

    Raises
    ------
    SynthesisError
        When a scheduling variable is bounded neither here nor by the region
        (the message names it and the key to set), or a bound names a state on
        which no rule matrix depends.
    """
    variables = scheduling_variables(fm)
    given = dict(bounds or {})
    extra = sorted(set(given) - set(variables))
    if extra:
        raise SynthesisError(
            f"scheduling bounds given for {extra}, on which no rule matrix depends; "
            f"the scheduling variables are {list(variables)}: remove the others"
        )
    region = fm.system.region
    box = {v: tuple(given[v]) if v in given else region[v] for v in variables
           if v in given or v in region}  # fmt: skip
    missing = [v for v in variables if v not in box]
    if missing:
        raise _missing_bounds_error(missing)
    return box


def scheduling_corners(
    variables: tuple[str, ...], bounds: Mapping[str, tuple[float, float]]
) -> np.ndarray:
    """The ``2^q`` corners of the scheduling box, one row per corner.

    Parameters
    ----------
    variables : tuple[str, ...]
        The scheduling variables.
    bounds : Mapping[str, tuple[float, float]]
        ``{variable: (lo, hi)}``.

    Returns
    -------
    ndarray
        (2^q, q) corners.

    Raises
    ------
    SynthesisError
        When a scheduling variable has no bound, or a bound is not an interval.
    """
    missing = [v for v in variables if v not in bounds]
    if missing:
        raise _missing_bounds_error(missing)
    extra = sorted(set(bounds) - set(variables))
    if extra:
        raise SynthesisError(
            f"scheduling bounds given for {extra}, on which no rule matrix depends; "
            f"the scheduling variables are {list(variables)}"
        )
    pairs = []
    for v in variables:
        lo, hi = (float(b) for b in bounds[v])
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise SynthesisError(
                f"scheduling bound of {v} must be a finite interval, got {bounds[v]}"
            )
        pairs.append((lo, hi))
    if not pairs:
        return np.zeros((1, 0))
    return np.array(list(itertools.product(*pairs)), dtype=float)


@dataclass(frozen=True)
class AugmentedRules:
    """Augmented rule matrices (8) at a batch of points.

    Attributes
    ----------
    A, B, C, H, O : ndarray
        Shapes ``(l, P, N, N)``, ``(l, P, N, m)``, ``(l, P, p, N)``,
        ``(l, P, N, N)``, ``(l, P, N, N)``: rule i at point k. ``H`` and ``O``
        are ``diag(H_i, 0, 0)`` and ``diag(O_i, 0, 0)``.
    n, n_fa, n_fs : int
        Sizes of x, F_a and F_s.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    H: np.ndarray
    O: np.ndarray  # noqa: E741 - the paper's name
    n: int
    n_fa: int
    n_fs: int

    @property
    def n_aug(self) -> int:
        """Dimension N of the augmented state x̄."""
        return self.n + self.n_fa + self.n_fs


def augmented_sx(fm: FuzzyModel, faults: FaultModelSpec, i: int, x: ca.SX):
    """``Ā_i, B̄_i, C̄_i, H̄_i, Ō_i`` of (8) for rule i, CasADi matrices of the plant state x.

    ``H̄_i = diag(H_i, 0, 0)`` and ``Ō_i = diag(O_i, 0, 0)``.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    faults : FaultModelSpec
        The smoothed fault models (6)-(7).
    i : int
        The rule.
    x : ca.SX
        The plant-state symbols.

    Returns
    -------
    tuple
        ``(Ā_i, B̄_i, C̄_i, H̄_i, Ō_i)``.
    """
    sysm = fm.system
    n, m, p = sysm.n_states, sysm.n_inputs, sysm.n_outputs
    n_fa, n_fs = sysm.n_actuator_faults, sysm.n_sensor_faults
    Aa = faults.actuator_matrix(n_fa) if n_fa else np.zeros((0, 0))
    As = faults.sensor_matrix(n_fs) if n_fs else np.zeros((0, 0))

    def rule(key: str, shape: tuple[int, int]) -> ca.SX:
        mats = fm.matrices.get(key)
        return mats[i].to_sx(x) if mats else ca.SX.zeros(*shape)

    A, B, C = augment(rule("A", (n, n)), rule("B", (n, m)), rule("G", (n, n_fa)),
                      rule("C", (p, n)), rule("S", (p, n_fs)), Aa, As)  # fmt: skip
    N = A.shape[0]
    H, O = ca.SX.zeros(N, N), ca.SX.zeros(N, N)  # noqa: E741 - the paper's name
    H[:n, :n] = rule("H", (n, n))
    O[:n, :n] = rule("O", (n, n))
    return A, B, C, H, O


def augmented_rules(fm: FuzzyModel, faults: FaultModelSpec, xs: np.ndarray) -> AugmentedRules:
    """Every rule's augmented matrices (8) at the rows of ``xs``, through :func:`augment`.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2).
    faults : FaultModelSpec
        Smoothed fault models (6)-(7).
    xs : ndarray, shape (P, n)
        Plant states (only the scheduling variables matter).

    Returns
    -------
    AugmentedRules
        The matrices with leading axes (rule, point).
    """
    xs = np.atleast_2d(np.asarray(xs, dtype=float))
    sysm = fm.system
    n, m, p = sysm.n_states, sysm.n_inputs, sysm.n_outputs
    n_fa, n_fs = sysm.n_actuator_faults, sysm.n_sensor_faults
    Aa = faults.actuator_matrix(n_fa) if n_fa else np.zeros((0, 0))
    As = faults.sensor_matrix(n_fs) if n_fs else np.zeros((0, 0))
    P = xs.shape[0]

    def rule(key: str, i: int, shape: tuple[int, int]) -> np.ndarray:
        mats = fm.matrices.get(key)
        return mats[i](xs) if mats else np.zeros((P, *shape))

    out: dict[str, list[np.ndarray]] = {k: [] for k in ("A", "B", "C", "H", "O")}
    for i in range(fm.n_rules):  # rule by rule: (P, ·, ·) blocks stay in cache
        Ab, Bb, Cb = augment(rule("A", i, (n, n)), rule("B", i, (n, m)), rule("G", i, (n, n_fa)),
                             rule("C", i, (p, n)), rule("S", i, (p, n_fs)), Aa, As)  # fmt: skip
        N = Ab.shape[-1]
        for key in ("H", "O"):
            full = np.zeros((P, N, N))
            full[:, :n, :n] = rule(key, i, (n, n))
            out[key].append(full)
        out["A"].append(Ab)
        out["B"].append(Bb)
        out["C"].append(Cb)
    A, B, C, H, O = (np.stack(out[k]) for k in ("A", "B", "C", "H", "O"))  # noqa: E741
    return AugmentedRules(A=A, B=B, C=C, H=H, O=O, n=n, n_fa=Aa.shape[0], n_fs=As.shape[0])


def with_fault_models(rules: AugmentedRules, faults: FaultModelSpec, n_fa: int, n_fs: int
                      ) -> AugmentedRules:  # fmt: skip
    """The same vertex models (8) with other fault models (6)-(7), through :func:`augment`.

    The plant's blocks ``A, B, G, C, S`` are read back from ``rules``, so the rule matrices are
    not evaluated again (the design resolves the fault leak on the exact models, then solves
    with the leaky ones). ``n_fa``, ``n_fs``: the fault signals (not their chains).

    Parameters
    ----------
    rules : AugmentedRules
        The vertex models (8).
    faults : FaultModelSpec
        The other fault models.
    n_fa : int
        Number of actuator faults.
    n_fs : int
        Number of sensor faults.

    Returns
    -------
    AugmentedRules
    """
    n, na = rules.n, rules.n_fa
    Aa = faults.actuator_matrix(n_fa) if n_fa else np.zeros((0, 0))
    As = faults.sensor_matrix(n_fs) if n_fs else np.zeros((0, 0))
    if (Aa.shape[0], As.shape[0]) != (rules.n_fa, rules.n_fs):
        raise ValueError(f"fault chains of {Aa.shape[0]} + {As.shape[0]} states, the rules have "
                         f"{rules.n_fa} + {rules.n_fs}")  # fmt: skip
    A, B, C = augment(rules.A[..., :n, :n], rules.B[..., :n, :], rules.A[..., :n, n : n + n_fa],
                      rules.C[..., :n], rules.C[..., n + na : n + na + n_fs], Aa, As)  # fmt: skip
    return replace(rules, A=A, B=B, C=C)


def corner_states(fm: FuzzyModel, variables: tuple[str, ...], corners: np.ndarray) -> np.ndarray:
    """Plant states at the scheduling corners (other states at the nominal point, or 0).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    variables : tuple[str, ...]
        The scheduling variables.
    corners : ndarray
        (V, q) corners.

    Returns
    -------
    ndarray
        (V, n) plant states.
    """
    sysm = fm.system
    xs = np.tile(np.asarray(sysm.nominal, dtype=float), (corners.shape[0], 1))
    for k, v in enumerate(variables):
        xs[:, sysm.state_index(v)] = corners[:, k]
    return xs


def corner_weights(values: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Multilinear interpolation weights of the box corners at ``values`` (clamped to the box).

    ``w_c(p) = Π_k (p_k − lo_k)/(hi_k − lo_k)`` or ``(hi_k − p_k)/(hi_k − lo_k)``
    by the side of corner c in coordinate k: polynomials of degree one in each
    scheduling variable, non-negative and summing to one on the box. A
    multi-affine matrix function equals the interpolation of its corner values.

    Parameters
    ----------
    values : ndarray (S, q)
    corners : ndarray (2^q, q), as from :func:`scheduling_corners`

    Returns
    -------
    ndarray
        (S, V) weights.
    """
    values = np.atleast_2d(np.asarray(values, dtype=float))
    if corners.shape[1] == 0:
        return np.ones((values.shape[0], 1))
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    t = (np.clip(values, lo, hi) - lo) / (hi - lo)
    upper = corners == hi  # (C, q)
    factors = np.where(upper[None], t[:, None, :], 1.0 - t[:, None, :])
    return factors.prod(axis=2)


def vertex_conditions(n_rules: int, n_corners: int, gain_scheduling: str):
    """The vertex conditions of Steps I and II as sums of (rule, corner, gain) terms.

    * ``"common"``: one gain; ``Γ(i, v, 0) ⪯ 0`` for every rule i and corner v;
    * ``"pdc"``: one gain per rule (the paper); at every corner ``Γ(k, v, k)`` and
      ``Γ(i, v, j) + Γ(j, v, i)`` (i < j), the relaxation of (32)/(35);
    * ``"scheduled"``: one gain per corner, interpolated by :func:`corner_weights`,
      so the gain is a polynomial in the scheduling states of x̂; for every rule
      ``Γ(i, c, c)`` and ``Γ(i, c, d) + Γ(i, d, c)`` (c < d).

    Parameters
    ----------
    n_rules : int
        The rules l.
    n_corners : int
        The scheduling corners.
    gain_scheduling : str
        ``"common"``, ``"pdc"`` or ``"scheduled"``.

    Returns
    -------
    n_gain : int
    conditions : list of list of (int, int, int)
    """
    if gain_scheduling == "common":
        return 1, [[(i, v, 0)] for i in range(n_rules) for v in range(n_corners)]
    if gain_scheduling == "pdc":
        out = []
        for v in range(n_corners):
            for i in range(n_rules):
                out.append([(i, v, i)])
                out.extend([(i, v, j), (j, v, i)] for j in range(i + 1, n_rules))
        return n_rules, out
    if gain_scheduling == "scheduled":
        out = []
        for i in range(n_rules):
            for c in range(n_corners):
                out.append([(i, c, c)])
                out.extend([(i, c, d), (i, d, c)] for d in range(c + 1, n_corners))
        return n_corners, out
    raise SynthesisError(
        f"gain_scheduling must be 'common', 'pdc' or 'scheduled', got {gain_scheduling!r}"
    )


def plant_gain_conditions(n_rules: int, n_corners: int, gain_scheduling: str, memberships: str):
    """The vertex conditions of the x̄ block (Step I, (31)–(32)) as (rule, corner, gain) sums.

    With ``memberships="shared"`` the controller's gain weights are the plant's
    (:func:`vertex_conditions`). With ``"independent"`` the gains are scheduled
    on x̂ and ``B̄(x)K(x̂)`` pairs every plant vertex with every gain.

    Parameters
    ----------
    n_rules : int
        The rules l.
    n_corners : int
        The scheduling corners.
    gain_scheduling : str
        ``"common"``, ``"pdc"`` or ``"scheduled"``.
    memberships : str
        ``"shared"`` or ``"independent"`` (gains scheduled on x̂).

    Returns
    -------
    tuple
        ``(number of gains, conditions)``: each condition a list of (rule, corner, gain)
        terms whose Γ are summed.
    """
    if memberships == "shared":
        return vertex_conditions(n_rules, n_corners, gain_scheduling)
    n_gain, _ = vertex_conditions(n_rules, n_corners, gain_scheduling)
    return n_gain, [
        [(i, v, g)] for i in range(n_rules) for v in range(n_corners) for g in range(n_gain)
    ]
