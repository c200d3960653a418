"""Shared fixtures: the AGV and a second plant with different nonlinearities."""

from __future__ import annotations

import casadi as ca
import pytest

from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.model.system import StochasticSystem
from toolbox.models import agv


def pendulum_like() -> StochasticSystem:
    """A 3-state plant unlike the AGV: sin through a divided atom, 1/(2 + cos p),
    a two-variable atom 1/(1 + p² + q²), a cubic output and a state-dependent jump."""
    p, q, r = ca.SX.sym("p"), ca.SX.sym("q"), ca.SX.sym("r")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    drift = ca.vertcat(
        q,
        -9.81 * ca.sin(p) - 0.5 * q + (u + fa) / (2 + ca.cos(p)),
        -r + p / (1 + p**2 + q**2),
    )
    return StochasticSystem(
        name="pendulum-like",
        states=ca.vertcat(p, q, r),
        inputs=u,
        actuator_fault=fa,
        sensor_fault=fs,
        drift=drift,
        diffusion=ca.vertcat(0, 0.05 * q, 0.01 * r),
        jump=ca.vertcat(0, 0.02 * ca.sin(p), 0),
        output=ca.vertcat(p + 0.1 * p**3, r) + ca.DM([1.0, 0.0]) * fs,
        jump_intensity=0.2,
        region={"p": (-1.0, 1.0), "q": (-2.0, 2.0)},
    )


def small_pendulum() -> StochasticSystem:
    """A 2-state damped pendulum for the reduced end-to-end synthesis: one sector
    atom (sin p / p, 2 rules), matched actuator fault, sensor fault on the angle,
    multiplicative noise and jumps on the rate."""
    p, q = ca.SX.sym("p"), ca.SX.sym("q")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    return StochasticSystem(
        name="small-pendulum",
        states=ca.vertcat(p, q),
        inputs=u,
        actuator_fault=fa,
        sensor_fault=fs,
        drift=ca.vertcat(q, -2.0 * ca.sin(p) - 0.5 * q + u + fa),
        diffusion=ca.vertcat(0, 0.02 * q),
        jump=ca.vertcat(0, 0.05 * q),
        output=p + fs,
        jump_intensity=0.1,
        region={"p": (-1.0, 1.0)},
    )


@pytest.fixture(scope="session")
def agv_system():
    return agv()


@pytest.fixture(scope="session")
def agv_box(agv_system):
    return polynomial_fuzzy_model(agv_system, mode="sector", reduction="box")


@pytest.fixture(scope="session")
def agv_simplex(agv_system):
    return polynomial_fuzzy_model(agv_system, mode="sector", reduction="simplex")


@pytest.fixture(scope="session")
def agv_points(agv_system):
    return polynomial_fuzzy_model(agv_system, mode="operating-points")


@pytest.fixture(scope="session")
def other_system():
    return pendulum_like()


@pytest.fixture
def ctrl_c_raises():
    """Ctrl-C raises KeyboardInterrupt in this test, as in a terminal, even when the suite was
    started with SIGINT ignored (a background job); the handler that was there is put back."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def default_sigint() -> None:
    """``preexec_fn`` of a child that a test interrupts: SIGINT as in a terminal, even when the
    suite runs with it ignored (an ignored signal stays ignored across exec)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
