"""The AGV of the paper as a user model: the entry points `spfs design examples/agv/model.py:make_system`,
and `examples/agv/model.py:make_frame_system` for the loop that runs in its moving frame."""

from toolbox.models.agv import agv, agv_frame
from toolbox.models.agv_lane_change import double_lane_change, double_lane_change_frame


def make_system():
    """Plant (36)."""
    return agv()


def make_scenario(**settings):
    """The double lane change with faults (37); settings override `LANE_CHANGE`."""
    return double_lane_change(**settings)


#: Where the certificate of the loop that runs in the frame holds (docs/synthesis.md): θ within
#: ±0.4 rad (the paper's ±π/4 has no Step I at its weights in the frame), and the ranges of the
#: commands, which g(x) varies with (the lane change's peak at 0.26 and 0.57 rad).
FRAME_THETA = (-0.4, 0.4)
FRAME_INPUT_BOUNDS = {"delta_f": (-0.5, 0.5), "delta_b": (-1.0, 1.0)}


def make_frame_system():
    """Plant (36) in its moving frame about the straight run at 15 m/s (examples/agv/design_frame.toml)."""
    return agv_frame(agv(theta_range=FRAME_THETA, input_bounds=FRAME_INPUT_BOUNDS))


def make_frame_scenario(**settings):
    """The double lane change (37) in the moving frame."""
    return double_lane_change_frame(**settings)
