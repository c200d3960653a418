"""Stage 5, the closed loop in simulation: the SDE (36), Monte Carlo, metrics and figures.

- :mod:`~toolbox.simulation.sde`: Euler–Maruyama for jump-diffusions, seeded per path.
- :mod:`~toolbox.simulation.scenario`: reference, faults and noise of one experiment.
- :mod:`~toolbox.simulation.step`: the Euler step the loop's fastest mode allows.
- :mod:`~toolbox.simulation.loop`: the plant with the observer-based controller.
- :mod:`~toolbox.simulation.baseline`: the comparison design (the paper's reference [39]).
- :mod:`~toolbox.simulation.compiled`: the stacked vector fields as one compiled C function.
- :mod:`~toolbox.simulation.time_loop`: the whole Monte Carlo time loop in C.
- :mod:`~toolbox.simulation.campaign`: Monte Carlo runs on any executor.
- :mod:`~toolbox.simulation.worst_case`: the frozen loop's worst input in the real loop.
- :mod:`~toolbox.simulation.metrics`: the campaign's figures of merit.
- :mod:`~toolbox.simulation.figures`: Figs. 1-9 and the Monte Carlo band.
- :mod:`~toolbox.simulation.monte_carlo`: :func:`simulate` and its result.
"""
