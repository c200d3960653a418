"""The design as an object: :class:`Design`, its ``design.json`` schema and its controller.

A :class:`Design` is what :func:`toolbox.synthesis.design.design` returns, and
what :meth:`Design.load` gives back from a ``design.json`` (schema ``spfs.design``,
version :data:`DESIGN_SCHEMA_VERSION`, ``docs/design-json.md``). The simulator, the
metrics, the figures, the reports and the C code generator take a Design; only the
command line deals in paths.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolbox.arguments import checked
from toolbox.artefacts import atomic_write_json, load_artefact, section_digests
from toolbox.augmented.controller import ObserverController
from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.reference import extended_reference
from toolbox.augmented.vertices import AugmentedRules, augmented_rules, vertex_conditions
from toolbox.errors import DesignCheckError, SchemaError, ToolboxError
from toolbox.fuzzy.fuzzy_model import FuzzyModel, polynomial_fuzzy_model
from toolbox.model.system import StochasticSystem
from toolbox.synthesis.certificate import certificate_weights, scheduling_points, split_bounds
from toolbox.synthesis.conditions import Weights, lyapunov_matrix
from toolbox.synthesis.lower_bound import frozen_hinf_norm, frozen_loops
from toolbox.synthesis.mismatch import bounded_inputs, jacobian_box
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.scaling import Similarity
from toolbox.synthesis.step1 import Step1Result
from toolbox.synthesis.step2 import Step2Result
from toolbox.synthesis.validity import RegionValidity
from toolbox.synthesis.verification import COMPENSATION_TOL, SampledCheck, sampled_check
from toolbox.synthesis.vertex_lmis import VertexCheck, VertexLMIs

__all__ = ["DESIGN_SCHEMA", "DESIGN_SCHEMA_VERSION", "LOAD_SAMPLES", "Design", "LoadCheck"]

DESIGN_SCHEMA = "spfs.design"
#: 2: with the content digest (``digest``), checked with the certificate on every load.
#: 3: with Step II's S-procedure multipliers (``certificates.step2_multipliers``), so that a
#: load evaluates the vertex LMIs themselves again.
DESIGN_SCHEMA_VERSION = 3

_REQUIRED = ("model", "parameters", "rho", "gains", "lyapunov", "certificates", "verification",
             "digest")  # fmt: skip
#: How far a recorded lower bound may exceed the frozen loop's norm at its point (the H∞
#: norm's bisection tolerance, squared).
BOUND_RTOL = 1e-5
#: Points of the design's own sampled check that :meth:`Design.load` evaluates again (its
#: first chunk: the same points, drawn from the same seed).
LOAD_SAMPLES = 1000
#: Sections of design.json outside the digest: where the model and scenario files are (they
#: are written relative to the file and read back absolute), and how long it took.
_UNDIGESTED = ("digest", "timings_seconds", "schema", "schema_version", "simulation")
_UNDIGESTED_MODEL = ("source", "source_sha256")
#: Design parameters the design resolves from the plant or its defaults (in
#: :func:`toolbox.synthesis.design.design`): the others are recorded as they were asked for.
_RESOLVED = (
    "step1_decay",
    "observer_disk",
    "reference_A",
    "reference_B",
    "virtual_A",
    "fault_leak",
    "gain_scheduling",
    "noise_levels",
    "faults",
)


@dataclass(frozen=True)
class LoadCheck:
    """What :meth:`Design.load` checked again before the design is used.

    Attributes
    ----------
    samples : int
        Points of the sampled check of (25)/(30) evaluated again, per observer-gain phase.
    max_eigenvalue, tolerance : float
        The largest eigenvalue of the blended Γ of (30) found at them, and its round-off
        allowance; the check holds when ``max_eigenvalue ≤ tolerance``.
    min_lyapunov_eigenvalue : float
        The smallest eigenvalue of P̄ (27), positive for a Lyapunov function.
    lower_bound : float or None
        The recorded frozen-point lower bound that ρ must not be below.
    vertex_lmis : VertexCheck
        Step II's vertex LMIs Γ ⪯ 0 of (30), every condition and phase, at the recorded
        gains, P̄, ρ and S-procedure multipliers (in Step II's coordinates).
    """

    samples: int
    max_eigenvalue: float
    tolerance: float
    min_lyapunov_eigenvalue: float
    lower_bound: float | None
    vertex_lmis: VertexCheck

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record of the check.

        Returns
        -------
        dict[str, Any]
        """
        return {"samples": self.samples, "max_eigenvalue": self.max_eigenvalue,
                "tolerance": self.tolerance, "holds": True,
                "min_lyapunov_eigenvalue": self.min_lyapunov_eigenvalue,
                "lower_bound": self.lower_bound,
                "vertex_lmis": {"count": self.vertex_lmis.count,
                                "worst_eigenvalue": self.vertex_lmis.worst_eigenvalue,
                                "worst": self.vertex_lmis.worst}}  # fmt: skip


_GAINS_DESCRIPTION = (
    "one coefficient matrix per gain index g, interpolated by weights ω_g(x̂): memberships h_g "
    "(pdc), multilinear corner weights of the scheduling box (scheduled: polynomial in the "
    "scheduling states) or 1 (common); u = K1(x̂)(x̂ − x̄_r) + K2(x̂) x̄_r (+ K3(x̂) r when "
    "K3 is given: the model-inversion feedforward), observer gain L(x̂) "
    "(toolbox.augmented.gains)"
)


@dataclass
class Design:
    """A verified design of Theorem 3: gains, Lyapunov data, certificates and the sampled check.

    Attributes
    ----------
    parameters : DesignParameters
    model_hash : str
        :meth:`StochasticSystem.hash` of the plant it was made for.
    fuzzy : FuzzyModel
        The polynomial fuzzy model (2) of the design.
    scheduling : dict
        ``variables`` (names) and ``corners`` of the scheduling box.
    diagnostics : dict
        Fault modes, PBH checks, compensation, observer poles.
    step1, step2 : Step1Result, Step2Result
        K₁, P̄₂ of Step I (31)-(32); P̄₁, P̄₃, K₂, L, c and ρ of Step II (33)-(35).
    check : SampledCheck
        The sampled check of the blended inequality (25)/(30).
    timings : dict
        Seconds per stage.
    L_start, startup
        Start-up observer gains and their blend window, or None.
    source : str or None
        The model reference (``"agv"`` or ``"path/model.py:function"``, absolute in
        memory, relative to the design.json in the file) the plant is loaded from
        in another process.
    source_sha256 : str or None
        SHA-256 of that model file, checked before the file is run again.
    simulation : dict or None
        The design file's ``[simulation]`` table (scenario, runs, seed, settings).
    loaded : LoadCheck or None
        What :meth:`load` checked again; None for a design made in this process.
    """

    parameters: DesignParameters
    model_hash: str
    fuzzy: FuzzyModel
    scheduling: dict
    diagnostics: dict
    step1: Step1Result
    step2: Step2Result
    check: SampledCheck
    timings: dict = field(default_factory=dict)
    L_start: np.ndarray | None = None
    startup: tuple[float, float] | None = None
    source: str | None = None
    simulation: dict | None = None
    source_sha256: str | None = None
    loaded: LoadCheck | None = None

    # -- what the design guarantees ----------------------------------------------
    @property
    def system(self) -> StochasticSystem:
        """The plant (1)."""
        return self.fuzzy.system

    @property
    def rho(self) -> float:
        """Attenuation level the written gains guarantee."""
        return self.step2.rho

    @property
    def rho_min(self) -> float:
        """Smallest ρ Step II found (before the observer-gain polish and any recertification)."""
        first = self.step2_certificate
        return first.get("rho_min", first.get("rho", self.step2.rho))

    @property
    def step2_certificate(self) -> dict:
        """The summary of Step II's own certificate: the one ``recertify`` replaced, if it did."""
        return self.step2.summary.get("recertified_from", self.step2.summary)

    @property
    def scheduling_box(self) -> dict[str, tuple[float, float]]:
        """The box of the scheduling variables the design holds on (``name → (lo, hi)``)."""
        names = self.scheduling["variables"]
        if not names:
            return {}
        corners = np.asarray(self.scheduling["corners"], dtype=float).reshape(-1, len(names))
        return {v: (float(corners[:, k].min()), float(corners[:, k].max()))
                for k, v in enumerate(names)}  # fmt: skip

    # -- the certificate's data, typed (the JSON record is diagnostics) ----------
    @property
    def similarity(self) -> Similarity | None:
        """The coordinates Steps I and II were solved in (``scaling = "auto"``), or None."""
        record = self.diagnostics.get("scaling")
        return None if record is None else Similarity.from_dict(record)

    @property
    def lower_bound(self) -> float | None:
        """The frozen-point lower bound of ρ recorded for this loop (None if none)."""
        value = (self.diagnostics.get("lower_bound") or {}).get("value")
        return None if value is None else float(value)

    @property
    def noise_floor(self) -> float:
        """``c₀``, the noise floor of the certificate's bound (0 without additive noise)."""
        record = self.diagnostics.get("noise_floor")
        return 0.0 if record is None else float(record["c0"])

    @property
    def validity(self) -> RegionValidity | None:
        """The set in which the certificate holds, as recorded (None when none was computed)."""
        record = self.diagnostics.get("validity")
        return None if not record else RegionValidity.from_dict(record, self.rho)

    @property
    def requested(self) -> dict | None:
        """The design parameters as they were asked for, before the design resolved them."""
        return self.diagnostics.get("requested")

    def certificate_weights(self, rules) -> Weights:
        """The weights of (15) the certificate is for, at the sizes of ``rules``
        (:func:`toolbox.synthesis.certificate.certificate_weights`).

        Parameters
        ----------
        rules : AugmentedRules
            The augmented vertex models (8).

        Returns
        -------
        Weights
        """
        return certificate_weights(self.fuzzy, self.parameters, rules, self.similarity)

    @property
    def digest(self) -> str:
        """SHA-256 of everything the certificate depends on (the sections of ``digest``):
        what metrics.json and the generated C record of the design they came from."""
        return section_digests({"design": _digested(self.to_dict())})["design"]

    @property
    def gains(self) -> dict[str, np.ndarray]:
        """``K1 (l_g, m, N)``, ``K2 (l_g, m, N)``, ``L (l_g, N, p)`` and ``K3 (l_g, m, n)`` if any."""
        out = {"K1": self.step1.K1, "K2": self.step2.K2, "L": self.step2.L}
        if self.step2.K3 is not None:
            out["K3"] = self.step2.K3
        return out

    # -- what the loop runs ------------------------------------------------------
    def schedule(self, K1: np.ndarray | None = None) -> GainSchedule:
        """The gain schedule of (10), (14); ``K1`` replaces the controller gains (baseline).

        Parameters
        ----------
        K1 : ndarray, optional
            (l_g, m, N) gains in place of the design's.

        Returns
        -------
        GainSchedule
        """
        scheduling = (tuple(self.scheduling["variables"]),
                      np.asarray(self.scheduling["corners"], dtype=float))  # fmt: skip
        if K1 is None:
            return GainSchedule(
                self.parameters.gain_scheduling, self.step1.K1, self.step2.K2, self.step2.L,
                self.fuzzy, *scheduling, self.L_start, self.startup, self.step2.K3,
            )  # fmt: skip
        # state feedback only: no K₂, no observer
        zero_L = np.zeros((K1.shape[0], self.system.n_states, self.system.n_outputs))
        return GainSchedule(self.parameters.gain_scheduling, K1, np.zeros_like(K1), zero_L,
                            self.fuzzy, *scheduling)  # fmt: skip

    def matrices(self) -> dict[str, np.ndarray]:
        """Weights and reference matrices of :meth:`DesignParameters.matrices` at this plant's sizes.

        Returns
        -------
        dict[str, ndarray]
        """
        sysm = self.system
        k1 = self.parameters.faults.k + 1
        return self.parameters.matrices(
            sysm.n_states, self.step2.L.shape[1], sysm.n_inputs,
            k1 * sysm.n_actuator_faults, k1 * sysm.n_sensor_faults,
        )  # fmt: skip

    @functools.cached_property
    def _controller(self) -> ObserverController:
        mats = self.matrices()
        ext = extended_reference(mats["A_r"], mats["B_r"], mats["A_v1"], mats["A_v2"])
        return ObserverController(
            self.fuzzy, self.parameters.leaky_faults, ext, self.schedule(), mats["A_r"], mats["B_r"]
        )

    def controller(self) -> ObserverController:
        """The observer (10), reference model (12) and controller (14), built once per design.

        Returns
        -------
        ObserverController
        """
        return self._controller

    # -- the design.json schema --------------------------------------------------
    def to_dict(self, relative_to: str | Path | None = None) -> dict[str, Any]:
        """The ``design.json`` document (schema in ``docs/design-json.md``).

        ``relative_to``: the directory the document is written to; a model file
        source is then recorded relative to it, so the pair can move together.

        Parameters
        ----------
        relative_to : str | Path, optional
            The directory the document is written to.

        Returns
        -------
        dict[str, Any]
        """
        fm, sysm, p = self.fuzzy, self.system, self.parameters
        doc = {
            "schema": DESIGN_SCHEMA,
            "schema_version": DESIGN_SCHEMA_VERSION,
            "model": {
                "name": sysm.name,
                "hash": self.model_hash,
                "mode": fm.mode,
                "reduction": fm.reduction,
                "rules": fm.n_rules,
                "states": list(sysm.state_names),
            },
            "parameters": p.to_dict(),
            "scheduling": self.scheduling,
            "diagnostics": self.diagnostics,
            "rho": self.rho,
            "rho_mode": "prescribed" if p.prescribed_rho is not None else "minimised",
            "rho_min": self.rho_min,
            "gains": {
                "mode": p.gain_scheduling,
                "description": _GAINS_DESCRIPTION,
                "K1": self.step1.K1.tolist(),
                "K2": self.step2.K2.tolist(),
                "L": self.step2.L.tolist(),
                "L_start": None if self.L_start is None else self.L_start.tolist(),
                "startup": None if self.startup is None else list(self.startup),
                **({} if self.step2.K3 is None else {"K3": self.step2.K3.tolist()}),
            },
            "lyapunov": {
                "P2": self.step1.P2.tolist(),
                "P1": self.step2.P1.tolist(),
                "P3": self.step2.P3.tolist(),
                "c": self.step2.c,
                **(
                    {}
                    if self.step2.P22 is None
                    else {"P12": self.step2.P12.tolist(), "P22": self.step2.P22.tolist()}
                ),
                **({} if self.step2.Pte is None else {"Pte": self.step2.Pte.tolist()}),
            },
            "certificates": {
                "step1": self.step1.summary,
                "step1_worst_vertex_eigenvalue": self.step1.worst_vertex_eigenvalue,
                "step2": self.step2.summary,
                "step2_worst_vertex_eigenvalue": self.step2.worst_vertex_eigenvalue,
                "step2_multipliers": {
                    k: np.asarray(v).tolist()
                    for k, v in self.step2.decisions.items()
                    if k.startswith("tau_")
                },
            },
            "verification": self.check.to_dict(),
            "timings_seconds": {k: round(v, 3) for k, v in self.timings.items()},
        }
        doc["model"]["source"] = _relative(self.source, relative_to) or sysm.name
        if self.source_sha256 is not None:
            doc["model"]["source_sha256"] = self.source_sha256
        if self.simulation:
            doc["simulation"] = dict(self.simulation)
            if doc["simulation"].get("scenario"):  # relative to the file, as the model's source
                doc["simulation"]["scenario"] = _relative(
                    doc["simulation"]["scenario"], relative_to
                )
        doc["digest"] = {"algorithm": "sha256", "sections": section_digests(_digested(doc))}
        return doc

    def save(self, path: str | Path) -> Path:
        """Write ``design.json`` atomically, read back against its schema first; returns its path.

        Parameters
        ----------
        path : str | Path
            The file written.

        Returns
        -------
        Path
            ``path``.
        """
        return atomic_write_json(path, self.to_dict(relative_to=Path(path).parent), check=_readable)

    @classmethod
    @checked(
        "Design.load",
        path="the design.json's path",
        model="the plant it was made for (toolbox.load_system(ref)) or its fuzzy model",
    )
    def load(cls, path: str | Path, model: StochasticSystem | FuzzyModel) -> Design:
        """Read a ``design.json`` written by :meth:`save`, for the plant it was made for.

        The design is checked again before it is returned (:attr:`loaded`): its digest
        (a section edited after it was written is named), finite gains, a positive definite
        P̄, ρ not below its recorded lower bound, Step II's vertex LMIs of (30) at the
        recorded gains, P̄, ρ and S-procedure multipliers, and the blended inequality (30) at
        the first :data:`LOAD_SAMPLES` points of its own sampled check.

        Parameters
        ----------
        path : str or Path
            The design.json.
        model : StochasticSystem or FuzzyModel
            The plant (its hash is checked), or its fuzzy model when one is
            already built (its mode and reduction are checked too).

        Returns
        -------
        Design
            The design, its certificate checked again (:attr:`loaded`).

        Raises
        ------
        SchemaError
            Wrong schema or version, missing keys, inconsistent gain shapes, a
            design whose verification did not hold, or another model.
        DesignCheckError
            An edited section, or a certificate that does not hold when checked again.
        """
        return cls.from_dict(cls.read(path), model, where=str(path))

    @staticmethod
    def read(path: str | Path) -> dict[str, Any]:
        """The raw ``design.json`` document, schema and version checked (no model needed).

        A model file source comes back absolute (it is stored relative to the file).

        Parameters
        ----------
        path : str | Path
            The file.

        Returns
        -------
        dict[str, Any]
        """
        doc = load_artefact(path, DESIGN_SCHEMA, DESIGN_SCHEMA_VERSION, _REQUIRED)
        _gains(doc, str(path))  # the structure first: its messages are the more precise
        _check_digest(doc, str(path))
        doc["model"]["source"] = _against(doc["model"].get("source", ""), Path(path).parent)
        if isinstance(doc.get("simulation"), dict) and doc["simulation"].get("scenario"):
            doc["simulation"]["scenario"] = _against(
                doc["simulation"]["scenario"], Path(path).parent
            )
        return doc

    @classmethod
    @checked(
        "Design.from_dict",
        doc="the document Design.read(path) gives",
        model="the plant it was made for (toolbox.load_system(ref)) or its fuzzy model",
    )
    def from_dict(
        cls,
        doc: dict[str, Any],
        model: StochasticSystem | FuzzyModel,
        where: str = "design",
        verify: bool = True,
    ) -> Design:
        """Inverse of :meth:`to_dict`; see :meth:`load`.

        ``verify=False`` skips the numerical check of the certificate (not the digest): for a
        document this process has already checked, such as a simulation worker's copy.

        Parameters
        ----------
        doc : dict[str, Any]
            The design.json document.
        model : StochasticSystem | FuzzyModel
            The plant, or its fuzzy model.
        where : str, optional
            Where the document came from, for messages.
        verify : bool, optional
            Check the certificate again numerically.

        Returns
        -------
        Design
        """
        gains = _gains(doc, where)
        _check_digest(doc, where)
        fm = _fuzzy_model(doc, model, where)
        try:
            params = DesignParameters.from_dict(doc["parameters"])
        except ToolboxError as exc:
            raise SchemaError(f"{where}: parameters: {exc}") from exc
        _consistent(doc, params, where)
        lyap = {k: np.asarray(doc["lyapunov"][k], dtype=float) for k in ("P1", "P2", "P3")}
        cert = doc["certificates"]
        K1, K2, L = gains["K1"], gains["K2"], gains["L"]
        # N₁ and N₄ are Step I/II decisions that design.json does not keep (K₁, L are)
        step1 = Step1Result(lyap["P2"], None, K1, cert["step1_worst_vertex_eigenvalue"],
                            cert["step1"])  # fmt: skip
        step2 = Step2Result(
            True, float(doc["rho"]), float(doc["lyapunov"]["c"]), lyap["P1"], lyap["P3"], K2,
            None, L, cert["step2_worst_vertex_eigenvalue"], cert["step2"], gains.get("K3"),
            *(np.asarray(doc["lyapunov"][k], dtype=float) if k in doc["lyapunov"] else None
              for k in ("P12", "P22", "Pte")),
            _multipliers(cert, where),
        )  # fmt: skip
        v = doc["verification"]
        check = SampledCheck(v["samples"], v["max_eigenvalue"], v["tolerance"], v["worst_point"],
                             v["worst_memberships"], v.get("compensation_residual"))  # fmt: skip
        window = doc["gains"].get("startup")
        out = cls(
            params, doc["model"]["hash"], fm, doc["scheduling"], doc.get("diagnostics", {}), step1,
            step2, check, dict(doc.get("timings_seconds", {})), gains.get("L_start"),
            None if window is None else (float(window[0]), float(window[1])),
            doc["model"].get("source"), doc.get("simulation"), doc["model"].get("source_sha256"),
        )  # fmt: skip
        if not np.isclose(float(doc.get("rho_min", np.nan)), out.rho_min, rtol=1e-12, atol=0):
            raise DesignCheckError(
                f"{where}: rho_min is {doc.get('rho_min')!r} but Step II's certificate records "
                f"{out.rho_min!r}: the record contradicts itself; run `spfs design` again"
            )
        if verify:
            out.loaded = _recheck(out, where)
        return out


def _readable(path: Path) -> None:
    """The written document loads as a design.json (schema, keys, gain shapes)."""
    _gains(Design.read(path), str(path))


def _against(ref: str, folder: Path) -> str:
    """A ``path:function`` reference resolved against ``folder`` (the design.json's), where
    it names a file there; a module or built-in name as it is."""
    if ":" not in ref:
        return ref
    target, func = ref.rsplit(":", 1)
    here = folder / target
    if Path(target).is_absolute() or not (target.endswith(".py") or here.exists()):
        return ref
    return f"{here.resolve()}:{func}"


def _relative(source: str | None, base: str | Path | None) -> str | None:
    """A ``path/model.py:function`` reference relative to ``base`` (other references as given)."""
    if source is None or base is None or ".py:" not in source:
        return source
    target, func = source.rsplit(":", 1)
    return (
        f"{Path(os.path.relpath(Path(target).resolve(), Path(base).resolve())).as_posix()}:{func}"
    )


def _gains(data: dict, where: str) -> dict[str, np.ndarray]:
    """The gain arrays of a design.json, shapes checked."""
    try:
        gains = {k: np.asarray(data["gains"][k], dtype=float) for k in ("K1", "K2", "L")}
    except (KeyError, TypeError, ValueError) as exc:
        raise SchemaError(f"{where}: gains are malformed ({exc})") from exc
    if gains["K1"].ndim != 3 or gains["K1"].shape != gains["K2"].shape:
        raise SchemaError(f"{where}: K1 and K2 must both have shape (rules, m, N)")
    if gains["L"].ndim != 3 or gains["L"].shape[:2] != (gains["K1"].shape[0], gains["K1"].shape[2]):
        raise SchemaError(f"{where}: L must have shape (rules, N, p) matching K1")
    if data["gains"].get("K3") is not None:
        gains["K3"] = np.asarray(data["gains"]["K3"], dtype=float)
        if gains["K3"].ndim != 3 or gains["K3"].shape[:2] != gains["K1"].shape[:2]:
            raise SchemaError(f"{where}: K3 must have shape (rules, m, n) matching K1")
    start, window = data["gains"].get("L_start"), data["gains"].get("startup")
    if (start is None) != (window is None):
        raise SchemaError(
            f"{where}: gains.L_start and gains.startup come together (both or neither)"
        )
    if start is not None:
        gains["L_start"] = np.asarray(start, dtype=float)
        if gains["L_start"].shape != gains["L"].shape:
            raise SchemaError(f"{where}: gains.L_start must have the shape of L {gains['L'].shape}")
        if len(window) != 2 or not 0 <= float(window[0]) < float(window[1]):
            raise SchemaError(
                f"{where}: gains.startup must be [t0, t1] with 0 ≤ t0 < t1, got {window}"
            )
    if not data["verification"].get("holds"):
        raise SchemaError(f"{where}: the design's sampled verification does not hold")
    if data["gains"].get("mode") not in ("common", "pdc", "scheduled"):
        raise SchemaError(f"{where}: gains.mode must be 'common', 'pdc' or 'scheduled'")
    return gains


def _fuzzy_model(doc: dict, model: StochasticSystem | FuzzyModel, where: str) -> FuzzyModel:
    """The design's fuzzy model: ``model`` itself, or built from the plant; hash checked."""
    system = model.system if isinstance(model, FuzzyModel) else model
    if system.hash() != doc["model"]["hash"]:
        raise SchemaError(
            f"{where} was made for model hash {doc['model']['hash'][:12]}…, but "
            f"{system.name} has hash {system.hash()[:12]}…: the model changed since; "
            "run `spfs design` again"
        )
    mode = doc["model"]["mode"]
    reduction = doc["model"]["reduction"]
    reduction = reduction if reduction in ("box", "simplex") else "box"
    if isinstance(model, FuzzyModel):
        if model.mode != mode or (mode == "sector" and model.reduction != reduction):
            raise SchemaError(
                f"{where} was made on the {mode} fuzzy model ({reduction}), the one given is "
                f"{model.mode} ({model.reduction}); pass the plant instead"
            )
        return model
    try:
        return polynomial_fuzzy_model(system, mode=mode, reduction=reduction)
    except ToolboxError as exc:
        raise SchemaError(f"{where}: model.mode, model.reduction: {exc}") from exc


def _consistent(doc: dict, params: DesignParameters, where: str) -> None:
    """Refuse a record that contradicts itself: what the parameters say the certificate is for
    against what the design recorded of it (a digest recomputed after an edit of one of them
    would otherwise change the claim silently)."""
    diag, cert = doc.get("diagnostics") or {}, doc["certificates"]
    said = {
        "diagnostics.memberships.mode": (diag.get("memberships") or {}).get("mode"),
        "certificates.step2.memberships.mode": ((cert.get("step2") or {}).get("memberships")
                                                or {}).get("mode"),
    }  # fmt: skip
    for key, value in said.items():
        if value is not None and value != params.memberships:
            raise DesignCheckError(
                f"{where}: parameters.memberships is '{params.memberships}' but {key} is "
                f"'{value}': the record contradicts itself; run `spfs design` again"
            )
    if doc["gains"]["mode"] != params.gain_scheduling:
        raise DesignCheckError(
            f"{where}: gains.mode is '{doc['gains']['mode']}' but parameters.gain_scheduling is "
            f"'{params.gain_scheduling}': the record contradicts itself; run `spfs design` again"
        )
    used = (diag.get("noise_weights") or {}).get("used")
    if used is not None and used != params.to_dict()["noise_levels"]:
        raise DesignCheckError(
            f"{where}: parameters.noise_levels is {params.to_dict()['noise_levels']} but the design "
            f"weighed the noise by {used} (diagnostics.noise_weights.used): the record "
            "contradicts itself; run `spfs design` again"
        )
    _as_requested(doc["parameters"], diag.get("requested"), where)
    _from_plant_time(doc["parameters"], (diag.get("time_unit") or {}).get("time_scale"), where)
    mode = "prescribed" if params.prescribed_rho is not None else "minimised"
    if doc.get("rho_mode") != mode:
        raise DesignCheckError(f"{where}: rho_mode is {doc.get('rho_mode')!r} but the parameters "
                               f"ask for a {mode} ρ: the record contradicts itself; run "
                               "`spfs design` again")  # fmt: skip
    if mode == "prescribed" and not np.isclose(float(doc["rho"]), params.prescribed_rho,
                                               rtol=1e-12, atol=0):  # fmt: skip
        raise DesignCheckError(f"{where}: ρ is {doc['rho']!r} but the parameters prescribe "
                               f"{params.prescribed_rho!r}: the record contradicts itself; run "
                               "`spfs design` again")  # fmt: skip
    if "P22" in doc["lyapunov"] and doc["lyapunov"]["c"] != 1.0:
        raise DesignCheckError(f"{where}: lyapunov.c is {doc['lyapunov']['c']!r}; with the coupled "
                               "P̄ (P12, P22) it is 1 and unused: the record contradicts itself")  # fmt: skip
    v = doc["verification"]
    samples = v.get("samples")
    if not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1
            and isinstance(v.get("worst_point"), list)):  # fmt: skip
        raise SchemaError(f"{where}: verification must record samples ≥ 1 and its worst_point, "
                          f"got samples {samples!r}; run `spfs design` again")  # fmt: skip
    if samples != params.verification_samples:
        raise DesignCheckError(
            f"{where}: verification.samples is {samples} but parameters.verification_samples is "
            f"{params.verification_samples}: the record contradicts itself; run `spfs design` again"
        )
    try:
        numbers = float(v["max_eigenvalue"]) <= float(v["tolerance"])
    except (KeyError, TypeError, ValueError):
        numbers = False
    if not numbers:
        raise DesignCheckError(
            f"{where}: verification says it holds, but its max_eigenvalue "
            f"{v.get('max_eigenvalue')!r} is not ≤ its tolerance {v.get('tolerance')!r}; run "
            "`spfs design` again"
        )


def _as_requested(given: dict, requested, where: str) -> None:
    """The design's parameters are what was asked for (``diagnostics.requested``), except those
    the design resolves from the plant (:data:`_RESOLVED`: the time scale, the fault leak,
    the noise weights, the gain scheduling, the fault model's step h)."""
    if not isinstance(requested, dict):
        return
    changed = sorted(k for k in set(given) | set(requested)
                     if k not in _RESOLVED and given.get(k) != requested.get(k))  # fmt: skip
    faults, asked = given.get("faults") or {}, requested.get("faults") or {}
    changed += [f"faults.{k}" for k in ("alpha", "beta") if faults.get(k) != asked.get(k)]
    if changed:
        raise DesignCheckError(
            f"{where}: parameters {', '.join(changed)} differ from what the design was asked for "
            "(diagnostics.requested), and the design does not resolve them: the record "
            "contradicts itself; run `spfs design` again"
        )


def _from_plant_time(given: dict, scale, where: str) -> None:
    """The rates and times the design took from the plant's time scale are the parameters'."""
    if not isinstance(scale, dict):
        return
    for name, value in (scale.get("from_plant") or {}).items():
        if name == "h":
            have = (given.get("faults") or {}).get("h")
        elif name == "observer_disk":
            have = given.get("observer_disk")
            value = [value, value]
        else:
            have = given.get(name)
        try:
            same = np.allclose(np.asarray(have, dtype=float), np.asarray(value, dtype=float),
                               rtol=1e-12, atol=0)  # fmt: skip
        except (TypeError, ValueError):
            same = False
        if not same:
            raise DesignCheckError(
                f"{where}: parameters.{name} is {have!r}, but the design took {value!r} from the "
                "plant's time scale (diagnostics.time_unit.time_scale.from_plant): the record "
                "contradicts itself; run `spfs design` again"
            )


def _digested(doc: dict) -> dict:
    """The sections of a design.json its digest covers: everything the certificate depends on."""
    out = {k: v for k, v in doc.items() if k not in _UNDIGESTED}
    out["model"] = {k: v for k, v in doc["model"].items() if k not in _UNDIGESTED_MODEL}
    return out


def _check_digest(doc: dict, where: str) -> None:
    """Refuse a document whose sections differ from the digest it was written with."""
    record = doc.get("digest")
    if (
        not isinstance(record, dict)
        or record.get("algorithm") != "sha256"
        or not isinstance(record.get("sections"), dict)
    ):
        raise DesignCheckError(
            f"{where}: 'digest' must be {{'algorithm': 'sha256', 'sections': "
            "{...}}} as the toolbox writes it; run `spfs design` again"
        )
    now = section_digests(_digested(doc))
    edited = sorted(k for k in set(now) | set(record["sections"])
                    if now.get(k) != record["sections"].get(k))  # fmt: skip
    if edited:
        raise DesignCheckError(
            f"{where}: {', '.join(edited)} changed after the design was written (its digest "
            "differs): a design.json is not edited by hand; run `spfs design` again"
        )


def _recheck(d: Design, where: str) -> LoadCheck:
    """Check a loaded design's certificate again (:meth:`Design.load`); raise if it fails."""
    _gain_count(d, where)
    arrays = {"K1": d.step1.K1, "K2": d.step2.K2, "L": d.step2.L, "K3": d.step2.K3,
              "L_start": d.L_start, "P1": d.step2.P1, "P2": d.step1.P2, "P3": d.step2.P3,
              "P12": d.step2.P12, "P22": d.step2.P22, "Pte": d.step2.Pte}  # fmt: skip
    bad = [k for k, v in arrays.items() if v is not None and not np.all(np.isfinite(v))]
    if bad or not (np.isfinite(d.rho) and d.rho > 0 and np.isfinite(d.step2.c) and d.step2.c > 0):
        what = ", ".join(bad) or f"ρ = {d.rho}, c = {d.step2.c}"
        raise DesignCheckError(f"{where}: {what} not finite and positive where it must be; run "
                               "`spfs design` again")  # fmt: skip
    try:
        lyap = d.step2.lyapunov(d.step1.P2)
        lam = float(
            np.linalg.eigvalsh(0.5 * (lyapunov_matrix(lyap) + lyapunov_matrix(lyap).T)).min()
        )
    except np.linalg.LinAlgError:
        lam = float("-inf")
    if not lam > 0:
        raise DesignCheckError(f"{where}: the Lyapunov matrix P̄ (27) is not positive definite "
                               f"(smallest eigenvalue {lam:.3g}): no certificate")  # fmt: skip
    bound = d.lower_bound
    if bound is not None and d.rho < float(bound) * (1 - 1e-9):
        raise DesignCheckError(
            f"{where}: ρ = {d.rho:.6g} is below the loop's own lower bound {float(bound):.6g}: "
            "no certificate can hold there; run `spfs design` again"
        )
    rules, weights, box = _rebuilt(d)
    if bound is not None:
        _bound_attained(d, weights, float(bound), where)
    vertex = _vertex_lmis_again(d, rules, weights, box, where)
    if not vertex.holds:
        raise DesignCheckError(
            f"{where}: the vertex LMI {vertex.worst} of (30) fails when checked again at the "
            f"recorded gains, P̄, ρ and multipliers (largest eigenvalue "
            f"{vertex.worst_eigenvalue:.3e}, not < 0): these are not a certificate; run "
            "`spfs design` again"
        )
    worst = _sampled_again(d, weights, box, lyap)
    residual = worst.compensation_residual
    if residual is not None and not residual <= COMPENSATION_TOL:
        raise DesignCheckError(
            f"{where}: the matched compensation does not cancel the fault (residual "
            f"{residual:.3g} > {COMPENSATION_TOL:g}: K₁'s fault columns are not −ΠT_a), so the "
            "blended inequality (30) fails when checked again; run `spfs design` again"
        )
    if not worst.holds:
        raise DesignCheckError(
            f"{where}: the blended inequality (30) fails when checked again at "
            f"{worst.worst_point} (max eigenvalue {worst.max_eigenvalue:.3e}, tolerance "
            f"{worst.tolerance:.1e}): these gains, P̄ and ρ are not a certificate"
        )
    recorded = float(d.check.max_eigenvalue)
    if worst.max_eigenvalue > recorded + 1e-9 * abs(worst.tolerance):
        raise DesignCheckError(
            f"{where}: (30) at the first {worst.samples} of the design's own points reaches "
            f"{worst.max_eigenvalue:.6e}, above the {recorded:.6e} its verification records over "
            "all of them: the record is not the design's; run `spfs design` again"
        )
    return LoadCheck(worst.samples, worst.max_eigenvalue, worst.tolerance, lam,
                     None if bound is None else float(bound), vertex)  # fmt: skip


def _gain_count(d: Design, where: str) -> None:
    """The gains hold as many gain rules as their scheduling needs on the design's rules and
    corners (:func:`toolbox.augmented.vertices.vertex_conditions`)."""
    corners = len(d.scheduling["corners"])
    need = vertex_conditions(d.fuzzy.n_rules, corners, d.parameters.gain_scheduling)[0]
    have = d.step1.K1.shape[0]
    if have != need:
        raise SchemaError(
            f"{where}: the gains hold {have} gain rules; gains '{d.parameters.gain_scheduling}' "
            f"of {d.fuzzy.n_rules} rules at {corners} corners need {need}; run `spfs design` "
            "again"
        )


def _rebuilt(d: Design) -> tuple[AugmentedRules, Weights, dict]:
    """The vertex models (8) at the recorded scheduling corners, the certificate's weights and
    the box the design was checked on, built once from the design's record for every check."""
    fm, p = d.fuzzy, d.parameters
    variables = tuple(d.scheduling["variables"])
    box, extra = split_bounds(fm, p.scheduling_bounds, p.memberships, variables)
    rules = augmented_rules(fm, p.leaky_faults, scheduling_points(fm, d.scheduling))
    return rules, d.certificate_weights(rules), {**box, **extra}


def _bound_attained(d: Design, weights: Weights, bound: float, where: str) -> None:
    """The recorded lower bound is attained where it says: the frozen loop's squared H∞ norm
    at ``diagnostics.lower_bound.point`` (running gains, the certificate's weights) is not
    below it, so it is a true lower bound of ρ (a raised one would claim a tightness the loop
    does not have)."""
    point = np.asarray((d.diagnostics.get("lower_bound") or {}).get("point", []), dtype=float)
    if point.shape != (d.system.n_states,) or not np.all(np.isfinite(point)):
        raise SchemaError(f"{where}: diagnostics.lower_bound.point must be a plant state of "
                          f"{d.system.n_states} finite entries; run `spfs design` again")  # fmt: skip
    faults = d.parameters.leaky_faults
    running = dataclasses.replace(d.schedule(), L_start=None, startup=None)
    plant, gains = frozen_loops(d.fuzzy, faults, running, point[None])[0]
    attained = frozen_hinf_norm(plant, gains, weights)[0]
    if bound > attained * (1 + BOUND_RTOL):
        raise DesignCheckError(
            f"{where}: the recorded lower bound {bound:.6g} is not attained at its point (the "
            f"frozen loop's squared H∞ norm there is {attained:.6g}): the record is not the "
            "design's; run `spfs design` again"
        )


def _multipliers(cert: dict, where: str) -> dict[str, np.ndarray]:
    """Step II's S-procedure multipliers τ_k (one vector per observer-gain phase)."""
    out = {}
    for k, v in (cert.get("step2_multipliers") or {}).items():
        arr = np.asarray(v, dtype=float) if isinstance(v, list) else np.array([np.nan])
        if not (k.startswith("tau_") and arr.ndim == 2 and np.all(np.isfinite(arr))):
            raise SchemaError(f"{where}: certificates.step2_multipliers.{k} is not a finite "
                              "column of S-procedure multipliers; run `spfs design` again")  # fmt: skip
        out[k] = arr
    return out


def _same_channels(channels: list, recorded: dict, where: str) -> None:
    """The mismatch channels built again are the ones Step II recorded (kind, row, column and
    width), so the multipliers are read against the same channels."""
    mine = recorded.get("channels", [])
    same = len(mine) == len(channels) and all(
        list(a[:3]) == list(b[:3]) and np.isclose(float(a[3]), float(b[3]), rtol=1e-9, atol=0)
        for a, b in zip(mine, channels, strict=False))  # fmt: skip
    if not same:
        raise DesignCheckError(
            f"{where}: certificates.step2.memberships.channels records {len(mine)} mismatch "
            f"channels, the plant's Jacobian box on the design's box gives {len(channels)} "
            "others: the record does not fit its plant; run `spfs design` again"
        )


def _same_box(mismatch, recorded, where: str) -> None:
    """``diagnostics.memberships`` is the Jacobian box built again from the plant (or says
    that plant and observer share one point)."""
    if recorded is None:
        return
    want = ({"mode": "shared", "covers_running_loop": False} if mismatch is None else
            {"mode": "independent", "covers_running_loop": True, **mismatch.to_dict()})  # fmt: skip
    if not _close(json.loads(json.dumps(want)), recorded):
        raise DesignCheckError(
            f"{where}: diagnostics.memberships is not the plant's Jacobian box on the design's "
            "box (or not what the memberships say): the record does not fit its plant; run "
            "`spfs design` again"
        )


def _close(a, b) -> bool:
    """JSON values equal, numbers to 1e-9 relative."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool):
        return bool(np.isclose(a, b, rtol=1e-9, atol=0))
    return a == b


def _vertex_lmis_again(d: Design, rules: AugmentedRules, weights: Weights, box: dict,
                       where: str) -> VertexCheck:  # fmt: skip
    """Step II's vertex LMIs at the recorded gains, P̄, ρ and multipliers, in the coordinates
    Step II solved them in (``diagnostics.scaling``): the rules, the weights and the mismatch
    box built again from the design's own record (:func:`_rebuilt`)."""
    fm, p = d.fuzzy, d.parameters
    mismatch = jacobian_box(fm, box) if p.memberships == "independent" else None
    _same_box(mismatch, d.diagnostics.get("memberships"), where)
    s1, s2 = d.step1, d.step2
    phases = [s2.L] if d.L_start is None else [d.L_start, s2.L]
    sim = d.similarity
    if sim is not None:
        rules, weights, mismatch = sim.rules(rules), sim.weights(weights), sim.mismatch(mismatch)
        s1, s2 = sim.normalised_step1(s1), sim.normalised_step2(s2)
        phases = [sim.observer_gains(L) for L in phases]
    lmis = VertexLMIs(rules, weights, p.gain_scheduling, mismatch, len(phases))
    _same_channels(lmis.channels, d.step2.summary.get("memberships") or {}, where)
    tau = {k: s2.decisions.get(f"tau_{k}") for k in range(len(phases))}
    if lmis.channels and any(v is None or v.shape != (len(lmis.channels), 1) for v in tau.values()):
        raise DesignCheckError(
            f"{where}: certificates.step2_multipliers holds no multiplier column of "
            f"{len(lmis.channels)} entries for each of the {len(phases)} observer-gain phases: "
            "the vertex LMIs of (30) cannot be checked; run `spfs design` again"
        )
    return lmis.check(s1.K1, s2.lyapunov(s1.P2), s2.rho, phases, K2=s2.K2, K3=s2.K3, tau=tau)


def _sampled_again(d: Design, weights: Weights, box: dict, lyap: dict) -> SampledCheck:
    """The design's sampled check of (30) at its first :data:`LOAD_SAMPLES` points, for every
    observer-gain phase; the phase with the largest eigenvalue."""
    fm, p = d.fuzzy, d.parameters
    inputs = bounded_inputs(fm) if p.memberships == "independent" else None
    schedule = d.schedule()
    samples = min(int(d.check.samples), LOAD_SAMPLES)
    checks = [
        sampled_check(
            fm,
            p.leaky_faults,
            {**d.gains, "L": L},
            lyap,
            weights,
            d.rho,
            box,
            samples=samples,
            seed=p.seed,
            gain_weights=schedule.weights,
            memberships=p.memberships,
            input_bounds=inputs or None,
        )
        for L in ([d.step2.L] if d.L_start is None else [d.L_start, d.step2.L])
    ]
    return next((c for c in checks if not c.holds), max(checks, key=lambda c: c.max_eigenvalue))
