"""Stage 3, the augmented system: fault models (4)-(7), augmentation (8), observer (10),
reference model (11)-(12), controller (14) and the closed-loop blocks of (19).

- :mod:`~toolbox.augmented.faults`: the smoothed fault models (6)-(7).
- :mod:`~toolbox.augmented.vertices`: augmented rules (8) at the scheduling corners.
- :mod:`~toolbox.augmented.structure`: PBH checks of every vertex model.
- :mod:`~toolbox.augmented.reference`: the reference model (12).
- :mod:`~toolbox.augmented.gains`: the gain schedule K₁(x̂), K₂(x̂), L(x̂) of (10), (14).
- :mod:`~toolbox.augmented.observer`: the observer (10) as a CasADi function.
- :mod:`~toolbox.augmented.controller`: :class:`ObserverController`, what the loop runs.
- :mod:`~toolbox.augmented.closed_loop`: the blocks of the closed loop (19).
- :mod:`~toolbox.augmented.interop`: the plant and the controller as python-control systems.
"""
