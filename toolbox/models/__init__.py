"""Example plants, each a function returning a :class:`~toolbox.model.system.StochasticSystem`."""

from toolbox.models.agv import AGV_PARAMETERS, agv

__all__ = ["AGV_PARAMETERS", "agv"]
