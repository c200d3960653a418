"""Example plants, each a function returning a :class:`~toolbox.model.StochasticSystem`."""

from .agv import AGV_PARAMETERS, agv

__all__ = ["AGV_PARAMETERS", "agv"]
