"""Stage 2, the polynomial fuzzy model (2)-(3), derived from the plant.

- :mod:`~toolbox.fuzzy.atoms`: the non-polynomial atoms of an expression.
- :mod:`~toolbox.fuzzy.factorization`: f(x) = A(x)x, consistent with the Jacobian.
- :mod:`~toolbox.fuzzy.premises`: premise variables, sectors and memberships.
- :mod:`~toolbox.fuzzy.fuzzy_model`: :class:`FuzzyModel`, its rules and exactness.
- :mod:`~toolbox.fuzzy.lipschitz`: the Lipschitz constants of Theorem 2.
"""
