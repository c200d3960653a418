"""How well can *any* linear observer estimate the AGV's sensor fault f_s?

The design misses the issue's f_s target (RMSE ≤ 0.2; measured 0.70, f̂_s ≈ 0).
This script asks whether the target is reachable at all with the AGV's sensors
and the paper's kind of fault model, by giving the estimator every advantage:
a Kalman filter on the exact linearisation of (36) at straight driving
(Vx = 15 m/s), the true noise intensities of the scenario (36)/(38), the true
jump variance, and the fault models tuned over a grid for the smallest f_s
RMSE on the scenario's own fault f_s = sin(0.2πt). The f_s models tried:

* ``random walk``, ``integrated random walk``: the locally constant / locally
  linear class of the smoothed fault model (6)-(7) of the paper;
* ``harmonic at 0.1 Hz``: a model that knows the frequency of the test signal,
  for comparison (not the paper's model).

The measured X, Y, θ see f_s as [1, 0.05, 0.05]; n₃ = 0 (38). The filter runs
at 10 ms on the linear plant (the estimation error of a linear filter does not
depend on u). Run: ``python examples/agv/fs_estimability.py [--runs 10]``.
The numbers are in docs/simulation.md.
"""

from __future__ import annotations

import argparse

import casadi as ca
import numpy as np
import scipy.linalg as sla

from toolbox.models import agv

DT = 0.01  # filter step; the scenario's 1-ms noise samples are averaged to it
STEP = 0.001  # scenario step, for the noise intensities of (36)/(38)
HORIZON, WINDOW = 50.0, (10.0, 50.0)


def linearisation(speed: float = 15.0):
    """A, G (f_a), C, S (f_s), diffusion and jump columns of (36) at straight driving."""
    sysm = agv()
    x0 = np.zeros(sysm.n_states)
    x0[sysm.state_index("Vx")] = speed
    f = sysm.f + ca.mtimes(sysm.d_a, sysm.fa)  # u = 0: the error of a linear filter ignores u
    jac = ca.Function("j", [sysm.x, sysm.fa], [ca.jacobian(f, sysm.x), ca.jacobian(f, sysm.fa)])
    A, G = (np.asarray(m) for m in jac(x0, 0.0))
    C = np.asarray(ca.Function("c", [sysm.x], [ca.jacobian(sysm.c, sysm.x)])(x0))
    S = np.asarray(ca.Function("s", [sysm.x], [sysm.d_s])(x0))
    h = np.asarray(ca.Function("h", [sysm.x], [sysm.h])(x0))[:, 0]
    o = np.asarray(ca.Function("o", [sysm.x], [sysm.o])(x0))[:, 0]
    return A, G, C, S, h, o, float(sysm.jump_intensity)


def fault_block(kind: str, q: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_f, process-noise intensity, read-out row) of one f_s model."""
    if kind == "random walk":
        return np.zeros((1, 1)), np.array([[q]]), np.array([1.0])
    if kind == "integrated random walk":
        return np.array([[0.0, 1.0], [0.0, 0.0]]), np.diag([0.0, q]), np.array([1.0, 0.0])
    w = 0.2 * np.pi
    return np.array([[0.0, w], [-w, 0.0]]), np.diag([q, q]), np.array([1.0, 0.0])


def discretise(A, Q, dt):
    """Van Loan: (Φ, Q_d) of dx = Ax dt + dW with intensity Q."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, Q, A.T
    E = sla.expm(M * dt)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def filter_rmse(
    kind: str,
    q_s: float,
    q_a: float,
    runs: int,
    seed: int,
    theta_noise: float = 0.0,
    position_noise: float = 0.0,
) -> float:
    """f_s RMSE over the window of a steady-state Kalman filter with this f_s model.

    ``theta_noise`` adds measurement noise of that variance (per 1-ms sample) on
    θ, which (38) leaves noise-free; ``position_noise`` process noise of that
    intensity on X, Y, θ, which (36) leaves noise-free. Both are what the
    H∞ design assumes when D₁ = I and D₂ = I.
    """
    A, G, C, S, h, o, lam = linearisation()
    n = A.shape[0]
    Af, Qf, read = fault_block(kind, q_s)
    nf = Af.shape[0]
    # augmented model [x, f_a, F_s]
    N = n + 1 + nf
    Aa = np.zeros((N, N))
    Aa[:n, :n], Aa[:n, n] = A, G[:, 0]
    Aa[n + 1 :, n + 1 :] = Af
    Ca = np.hstack([C, np.zeros((C.shape[0], 1)), S @ read[None, :]])
    white = np.r_[np.full(3, position_noise), np.full(3, 0.1 * STEP)]  # held v of (36)
    plant_q = np.diag(white) + np.outer(h, h) + lam * np.outer(o, o)
    Qa = sla.block_diag(plant_q, [[q_a]], Qf)
    Phi, Qd = discretise(Aa, Qa, DT)
    R = np.diag([0.1 * STEP / DT, 0.1 * STEP / DT, max(theta_noise * STEP / DT, 1e-12)])
    P = sla.solve_discrete_are(Phi.T, Ca.T, Qd, R)
    K = P @ Ca.T @ np.linalg.inv(Ca @ P @ Ca.T + R)
    # truth: the linear plant with the scenario's faults and noise (jumps as compound Poisson)
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    steps = round(HORIZON / DT)
    t = np.arange(1, steps + 1) * DT
    fa = np.where(t < 24.0, 0.15, 0.1)
    fs = np.sin(0.2 * np.pi * t)
    PhiX, _ = discretise(A, np.zeros((n, n)), DT)
    err = []
    for _ in range(runs):
        x = np.zeros(n)
        xh = np.zeros(N)
        e = []
        for k in range(steps):
            w = np.sqrt(white * DT) * rng.standard_normal(n)
            w = w + h * np.sqrt(DT) * rng.standard_normal()
            w = w + o * rng.poisson(lam * DT)
            x = PhiX @ x + G[:, 0] * fa[k] * DT + w
            y = C @ x + S[:, 0] * fs[k] + np.sqrt(np.diag(R)) * rng.standard_normal(3)
            xh = Phi @ xh
            xh = xh + K @ (y - Ca @ xh)
            e.append(read @ xh[n + 1 :] - fs[k])
        err.append(np.asarray(e))
    err = np.asarray(err)
    mask = (t >= WINDOW[0]) & (t <= WINDOW[1])
    return float(np.sqrt(np.mean(err[:, mask] ** 2)))


def steady_state_bound(
    theta_intensity: float, q_s: float = 1.0, q_a: float = 1.0
) -> tuple[float, float]:
    """Stationary f_s standard deviation and fastest pole of the continuous Kalman filter.

    Random-walk fault models of intensities ``q_s``, ``q_a``, the scenario's
    plant and measurement intensities, and ``theta_intensity`` on θ (0 in
    (38); a floor of 10⁻¹² keeps the Riccati equation regular).
    """
    A, G, C, S, h, o, lam = linearisation()
    n = A.shape[0]
    Aa = np.zeros((n + 2, n + 2))
    Aa[:n, :n], Aa[:n, n] = A, G[:, 0]
    Ca = np.hstack([C, np.zeros((C.shape[0], 1)), S])
    white = np.r_[np.zeros(3), np.full(3, 0.1 * STEP)]
    Qa = sla.block_diag(np.diag(white) + np.outer(h, h) + lam * np.outer(o, o), [[q_a]], [[q_s]])
    R = np.diag([0.1 * STEP, 0.1 * STEP, max(theta_intensity, 1e-12)])
    P = sla.solve_continuous_are(Aa.T, Ca.T, Qa, R)
    L = P @ Ca.T @ np.linalg.inv(R)
    return float(np.sqrt(P[-1, -1])), float(np.abs(np.linalg.eigvals(Aa - L @ Ca)).max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args(argv)
    grid = [1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0]
    print("best f_s RMSE over t ∈ [10, 50] s of a Kalman filter tuned on the grid:")
    for kind in ("random walk", "integrated random walk", "harmonic at 0.1 Hz"):
        best = min(
            (filter_rmse(kind, q, qa, args.runs, args.seed), q, qa)
            for q in grid
            for qa in (1e-6, 1e-4, 1e-2)
        )
        print(f"  {kind:24s} {best[0]:.3f}  (q_s = {best[1]:g}, q_a = {best[2]:g})")
    print("with unit fault intensities (q_s = q_a = 1, untuned):")
    print(
        f"  random walk              {filter_rmse('random walk', 1.0, 1.0, args.runs, args.seed):.3f}"
    )
    print("stationary continuous Kalman filter, random-walk faults:")
    for q_s, q_a in ((1.0, 1.0), (0.1, 1e-4)):
        for r3 in (0.0, 1e-6, 0.1 * STEP):
            sd, pole = steady_state_bound(r3, q_s, q_a)
            print(f"  q_s = {q_s:g}, q_a = {q_a:g}, θ noise intensity {r3:7.1e}: "
                  f"f_s std {sd:.3f}, fastest pole {pole:8.1f} s⁻¹")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
