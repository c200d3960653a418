"""A new user's cart-pole, fixed here so the scale issue's PDC target is measured on it.

The inverted pendulum on a cart (M = 1 kg, m = 0.1 kg, l = 0.5 m), the cart force F in
newtons, position and angle measured, no faults: 32 rules by the box reduction, so PDC gains
with the observer at x̂ meet 32 × 32 = 1024 vertex conditions. Its input matrix varies with φ,
so it declares the force's range. Used by ``benchmarks/design_bench.py`` (routes
``cartpole-pdc`` and ``cartpole-common``)::

    spfs design benchmarks/cartpole.py:make_system --gains pdc --out results/cartpole.json
"""

import casadi as ca

from toolbox import StochasticSystem


def make_system() -> StochasticSystem:
    """The cart-pole in its own units (m, rad, s, N)."""
    p, phi, v, w = (ca.SX.sym(n) for n in ("p", "phi", "v", "omega"))
    F = ca.SX.sym("F")
    tmp = (F + 0.05 * w**2 * ca.sin(phi)) / 1.1
    phidd = (9.81 * ca.sin(phi) - ca.cos(phi) * tmp) / (
        0.5 * (4 / 3 - 0.1 * ca.cos(phi) ** 2 / 1.1)
    )
    return StochasticSystem(
        name="cartpole", states=ca.vertcat(p, phi, v, w), inputs=F,
        drift=ca.vertcat(v, w, tmp - 0.05 * phidd * ca.cos(phi) / 1.1, phidd),
        diffusion=ca.vertcat(0, 0, 0.01 * v, 0.01 * w), jump=ca.vertcat(0, 0, 0, 0),
        jump_intensity=0.0, output=ca.vertcat(p, phi),
        region={"p": (-1.0, 1.5), "phi": (-0.3, 0.3), "v": (-1.5, 1.5), "omega": (-1.5, 1.5)},
        input_bounds={"F": (-20.0, 20.0)},
    )  # fmt: skip
