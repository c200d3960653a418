"""Stage 4, the two-step SOS design of Theorem 3 and its verification.

- :mod:`~toolbox.synthesis.parameters`: :class:`DesignParameters` (weights, ρ, faults, ...).
- :mod:`~toolbox.synthesis.conditions`: the matrix inequality (30) at a vertex.
- :mod:`~toolbox.synthesis.compensation`: matched fault compensation (G = BΠ).
- :mod:`~toolbox.synthesis.step1`: Step I (31)-(32): P̄₂ and K₁.
- :mod:`~toolbox.synthesis.kalman`: Kalman observer gains, certified by Step II.
- :mod:`~toolbox.synthesis.step2`: Step II (33)-(35): P̄₁, P̄₃, K₂, L and ρ.
- :mod:`~toolbox.synthesis.verification`: the sampled check of (25)/(30).
- :mod:`~toolbox.synthesis.certificate`: the weights and the box a certificate is for.
- :mod:`~toolbox.synthesis.design`: :func:`design` and the :class:`Design` it returns.
"""
