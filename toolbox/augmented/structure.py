"""Structural checks of the vertex models: stabilisability and detectability (PBH).

For each rule, the matrices are evaluated at the nominal operating point
and the Popov–Belevitch–Hautus test is applied to every eigenvalue with
``Re λ ≥ 0``: ``rank[λI − A, B] = n`` (stabilisable) and
``rank[λI − A; C] = n`` (detectable). Failing modes are named by their
eigenvalue and the states their eigenvector lives on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.augmented.faults import FaultModelSpec, augment
from toolbox.fuzzy.fuzzy_model import FuzzyModel

__all__ = [
    "ModeFailure",
    "RuleCheck",
    "blocking_failures",
    "constant_fault_visibility",
    "pbh_failures",
    "structural_checks",
    "summarize",
]


@dataclass(frozen=True)
class ModeFailure:
    """An unstable or marginal mode that the input cannot reach (or the output cannot see)."""

    test: str  # "stabilisability" | "detectability"
    eigenvalue: complex
    states: tuple[str, ...]  # support of the PBH null space (left for B, right for C)
    deficiency: int = 1  # rank deficiency of the PBH matrix at this eigenvalue

    def to_dict(self) -> dict:
        """Plain-JSON form.

        Returns
        -------
        dict
        """
        return {
            "test": self.test,
            "eigenvalue": [self.eigenvalue.real, self.eigenvalue.imag],
            "states": list(self.states),
            "deficiency": self.deficiency,
        }

    def describe(self) -> str:
        """One-line description.

        Returns
        -------
        str
        """
        lam = f"{self.eigenvalue.real:.4g}" + (
            f"{self.eigenvalue.imag:+.4g}j" if self.eigenvalue.imag else ""
        )
        what = "not reachable from u" if self.test == "stabilisability" else "not visible in y"
        times = f" ({self.deficiency} directions)" if self.deficiency > 1 else ""
        return f"mode λ = {lam}{times} on [{', '.join(self.states)}] is {what}"


def _dominant(basis: np.ndarray, names: list[str]) -> tuple[str, ...]:
    mag = np.sqrt(np.sum(np.abs(basis) ** 2, axis=1))
    keep = mag >= 0.1 * mag.max()
    return tuple(n for n, k in zip(names, keep, strict=True) if k)


def pbh_failures(
    A: np.ndarray, B: np.ndarray | None, C: np.ndarray | None, names: list[str], tol: float = 1e-8
) -> list[ModeFailure]:
    """PBH test of every eigenvalue with ``Re λ ≥ −tol`` of A.

    Parameters
    ----------
    A : ndarray (n, n)
    B : ndarray (n, m) or None
        Tested for stabilisability when given.
    C : ndarray (p, n) or None
        Tested for detectability when given.
    names : list of str
        State names for reporting.
    tol : float
        Relative singular-value threshold for rank deficiency.

    Returns
    -------
    list[ModeFailure]
        One record per eigenvalue that fails.
    """
    n = A.shape[0]
    out = []
    eig = np.linalg.eigvals(A)
    seen: list[complex] = []
    for lam in eig:
        if lam.real < -tol or any(abs(lam - s) < 1e-9 * max(1.0, abs(lam)) for s in seen):
            continue
        seen.append(lam)
        M = lam * np.eye(n) - A
        for test, mat in (
            ("stabilisability", None if B is None else np.hstack([M, B])),
            ("detectability", None if C is None else np.vstack([M, C])),
        ):
            if mat is None:
                continue
            u, s, vh = np.linalg.svd(mat)
            sv = np.zeros(n)
            sv[: min(n, s.size)] = s[:n]
            small = np.flatnonzero(sv <= tol * max(1.0, s[0]))
            if small.size:
                basis = u[:, small] if test == "stabilisability" else vh[small, :].conj().T
                out.append(
                    ModeFailure(test, complex(lam), _dominant(basis, names), int(small.size))
                )
    return out


@dataclass
class RuleCheck:
    """PBH results of one rule: plain plant and fault-augmented system (8)."""

    rule: int
    plain: list[ModeFailure]
    augmented: list[ModeFailure]

    def to_dict(self) -> dict:
        """Plain-JSON form.

        Returns
        -------
        dict
        """
        return {
            "rule": self.rule,
            "plain": [f.to_dict() for f in self.plain],
            "augmented": [f.to_dict() for f in self.augmented],
        }


def augmented_state_names(model: FuzzyModel, faults: FaultModelSpec) -> list[str]:
    """Names of x̄ = [x, F_a, F_s] of (8), e.g. ``f_a(t-2h)``.

    Parameters
    ----------
    model : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    faults : FaultModelSpec
        The smoothed fault models (6)-(7).

    Returns
    -------
    list[str]
    """
    sysm = model.system
    names = list(sysm.state_names)
    for group in (sysm.actuator_fault_names, sysm.sensor_fault_names):
        for d in range(faults.k + 1):
            for nm in group:
                names.append(f"{nm}(t)" if d == 0 else f"{nm}(t-{'' if d == 1 else d}h)")
    return names


def structural_checks(
    model: FuzzyModel, faults: FaultModelSpec | None = None, point: np.ndarray | None = None
) -> list[RuleCheck]:
    """PBH checks of every vertex model, plain and fault-augmented (8).

    Parameters
    ----------
    model : FuzzyModel
    faults : FaultModelSpec, optional
        Smoothed fault models; default the paper's (39) with h = 0.1.
    point : ndarray, optional
        Where the polynomial rule matrices are evaluated; default the nominal point.

    Returns
    -------
    list[RuleCheck]
        One record per vertex model.
    """
    faults = faults or FaultModelSpec()
    sysm = model.system
    x0 = sysm.nominal if point is None else np.asarray(point, dtype=float)
    Aa = faults.actuator_matrix(sysm.n_actuator_faults)
    As = faults.sensor_matrix(sysm.n_sensor_faults)
    aug_names = augmented_state_names(model, faults)
    out = []
    for i in range(model.n_rules):
        A, B, G, C, S = (model.matrices[k][i](x0) for k in ("A", "B", "G", "C", "S"))
        plain = pbh_failures(A, B, C, sysm.state_names)
        Ab, Bb, Cb = augment(A, B, G, C, S, Aa, As)
        out.append(RuleCheck(i, plain, pbh_failures(Ab, Bb, Cb, aug_names)))
    return out


def blocking_failures(checks: list[RuleCheck], matched: bool = False) -> list[str]:
    """The PBH failures that make the design impossible, as distinct descriptions.

    With the fault states in the tracking block every augmented failure
    counts. Under matched compensation the fault states are exogenous: the
    plant (A, B) must be stabilisable and the augmented (Ā, C̄) detectable,
    while the fault modes are unreachable from u by construction.

    Parameters
    ----------
    checks : list[RuleCheck]
        The vertex models' checks (:func:`structural_checks`).
    matched : bool, optional
        Matched compensation: the fault states are exogenous.

    Returns
    -------
    list[str]
    """
    if not matched:
        found = [f for c in checks for f in c.augmented]
    else:
        found = [f for c in checks for f in c.plain if f.test == "stabilisability"]
        found += [f for c in checks for f in c.augmented if f.test == "detectability"]
    return sorted({f.describe() for f in found})


def constant_fault_visibility(rules, n_fa: int, n_fs: int, kinds=("actuator", "sensor")) -> float:
    """How visible constant faults are: the part of their signature no steady state explains.

    A constant fault f of one signal (every sample of its chain equal) adds
    ``g = Σ_d Ā[x rows, its columns]`` to ẋ (actuator) or ``s = Σ_d C̄[:, its
    columns]`` to y (sensor): a column ``F_j = [g; s] / ‖[g; s]‖`` at λ = 0. If
    a steady state x and a combination of constant faults give ``[Ax; Cx] + Ff = 0``,
    they look the same in y forever: the PBH test fails at λ = 0. The visibility
    of the faults of ``kinds`` is

        v = σ_min((I − Π) F)  ∈ [0, 1],    Π the projector on the range of [A; C],

    the smallest over the vertex models: the least residual, over unit
    combinations of constant faults, that no steady state can cancel. v = 0 is
    an undetectable constant (one output and two faults, say); a small v one an
    observer sees only through a large gain (the AGV's GPS bias, seen through the
    0.05 of S on Y and θ: v = 0.03). Meaningful in normalised coordinates
    (:mod:`toolbox.synthesis.scaling`), where it does not depend on the units.

    Parameters
    ----------
    rules : AugmentedRules
        Vertex models (8) with the exact fault models; fault chains laid out
        sample by sample.
    n_fa, n_fs : int
        Actuator and sensor fault signals.
    kinds : sequence of {"actuator", "sensor"}
        Which faults are constant together.

    Returns
    -------
    float
        1.0 when ``kinds`` holds no fault signal.
    """
    n, N = rules.n, rules.n_aug
    A = rules.A.reshape(-1, N, N)
    C = rules.C.reshape(-1, rules.C.shape[-2], N)
    groups = {"actuator": (n, rules.n_fa, n_fa), "sensor": (n + rules.n_fa, rules.n_fs, n_fs)}
    worst = 1.0
    for Ai, Ci in zip(A, C, strict=True):
        M = np.vstack([Ai[:n, :n], Ci[:, :n]])
        full = np.vstack([Ai[:n], Ci])
        F = [full[:, np.arange(start + j, start + width, k)].sum(axis=1)
             for kind in kinds for start, width, k in [groups[kind]] for j in range(k)]  # fmt: skip
        if not F:
            return 1.0
        F = np.column_stack(F)
        size = np.linalg.norm(F, axis=0)
        if np.any(size == 0.0):
            return 0.0
        U, sv, _ = np.linalg.svd(M, full_matrices=False)
        U = U[:, sv > 1e-12 * max(1.0, sv[0])]  # the range of [A; C]
        R = F / size - U @ (U.T @ (F / size))
        worst = min(worst, float(np.linalg.svd(R, compute_uv=False)[-1]))
    return worst


def summarize(checks: list[RuleCheck]) -> dict:
    """Counts and distinct failure descriptions over all rules.

    Parameters
    ----------
    checks : list[RuleCheck]
        The vertex models' checks.

    Returns
    -------
    dict
    """
    plain = sorted({f.describe() for c in checks for f in c.plain})
    aug = sorted({f.describe() for c in checks for f in c.augmented})
    return {
        "rules": len(checks),
        "plain_ok": sum(1 for c in checks if not c.plain),
        "augmented_ok": sum(1 for c in checks if not c.augmented),
        "plain_failures": plain,
        "augmented_failures": aug,
    }
