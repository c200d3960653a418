"""Stage 1, the plant (1): a nonlinear stochastic system in CasADi symbolics.

- :mod:`~toolbox.model.system`: :class:`StochasticSystem` and its modelling :class:`Region`.
- :mod:`~toolbox.model.loading`: a user's model file (``path/model.py:function``).
- :mod:`~toolbox.model.operating_point`: equilibria and deviation coordinates.
- :mod:`~toolbox.model.interval`: interval arithmetic on CasADi expressions (bounds of
  atoms, Lipschitz constants).
"""
