"""Stage 4, the two-step SOS design of Theorem 3 and its verification.

- :mod:`~toolbox.synthesis.parameters`: :class:`DesignParameters` (weights, ρ, faults, ...).
- :mod:`~toolbox.synthesis.resolve`: the parameters and the plant resolved once
  (:class:`~toolbox.synthesis.resolve.ResolvedDesign`).
- :mod:`~toolbox.synthesis.conditions`: the matrix inequality (30) at a vertex.
- :mod:`~toolbox.synthesis.compensation`: matched fault compensation (G = BΠ).
- :mod:`~toolbox.synthesis.feedforward`: K₂, K₃ by model inversion.
- :mod:`~toolbox.synthesis.scaling`: Steps I and II in normalised coordinates.
- :mod:`~toolbox.synthesis.mismatch`: the Jacobian box of the loop that runs.
- :mod:`~toolbox.synthesis.step1`: Step I (31)-(32): P̄₂ and K₁.
- :mod:`~toolbox.synthesis.diagnosis`: probes of a failed step.
- :mod:`~toolbox.synthesis.step1_design`: Step I as the design runs it (decay fallback, probes).
- :mod:`~toolbox.synthesis.kalman`: Kalman observer gains, certified by Step II.
- :mod:`~toolbox.synthesis.vertex_lmis`: Γ ⪯ 0 of (30) at every vertex condition.
- :mod:`~toolbox.synthesis.step2`: Step II (33)-(35): P̄₁, P̄₃, K₂, L and ρ.
- :mod:`~toolbox.synthesis.step2_design`: Step II as the design runs it (Kalman gains, the
  scales c, the polish, probes).
- :mod:`~toolbox.synthesis.alternation`: K₁ and P̄ in turn.
- :mod:`~toolbox.synthesis.refinement`: the recertification and the alternation of a design.
- :mod:`~toolbox.synthesis.verification`: the sampled check of (25)/(30).
- :mod:`~toolbox.synthesis.certificate`: the weights and the box a certificate is for.
- :mod:`~toolbox.synthesis.lower_bound`: the frozen-point lower bound of ρ.
- :mod:`~toolbox.synthesis.floor`: the structural floor of ρ.
- :mod:`~toolbox.synthesis.validity`: the set in which the certificate holds.
- :mod:`~toolbox.synthesis.certification`: a design's checks and records after Step II.
- :mod:`~toolbox.synthesis.design`: :func:`design`, the procedure.
- :mod:`~toolbox.synthesis.record`: the :class:`Design` it returns, its design.json.
"""
