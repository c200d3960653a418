"""Example plants, each a function returning a :class:`~toolbox.model.system.StochasticSystem`."""

from toolbox.models.agv import AGV_PARAMETERS, AGV_SCHEDULING_BOUNDS, agv, agv_design_parameters

__all__ = ["AGV_PARAMETERS", "AGV_SCHEDULING_BOUNDS", "agv", "agv_design_parameters"]
