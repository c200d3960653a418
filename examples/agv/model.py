"""The AGV of the paper as a user model: the entry point `spfs design examples/agv/model.py:make_system`."""

from toolbox.models.agv import agv
from toolbox.models.agv_lane_change import double_lane_change


def make_system():
    """Plant (36)."""
    return agv()


def make_scenario(**settings):
    """The double lane change with faults (37); settings override `LANE_CHANGE`."""
    return double_lane_change(**settings)
