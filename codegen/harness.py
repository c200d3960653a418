"""Build the generated C into a shared library and call it through ctypes (tests, benchmarks).

The API files are compiled with :data:`toolbox.toolchain.C_FLAGS` and the kernels
with :data:`toolbox.toolchain.KERNEL_FLAGS`, so a warning fails the build exactly
as it would in a deployment.
"""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import numpy as np

from toolbox.errors import ToolboxError
from toolbox.toolchain import C_FLAGS, KERNEL_FLAGS, find_gcc

__all__ = ["CController", "CInTheLoop", "build_shared"]


def build_shared(src: str | Path, name: str, build: str | Path) -> Path:
    """Compile ``name.c`` and ``name_kernels.c`` from ``src`` into ``build/lib<name>.so``.

    Parameters
    ----------
    src : str | Path
        Directory of the generated C.
    name : str
        The C prefix.
    build : str | Path
        Directory of the shared library.

    Returns
    -------
    Path
        The shared library.

    Raises
    ------
    ToolboxError
        With the compiler's messages, when a file does not compile warning-free.
    """
    src, build = Path(src), Path(build)
    build.mkdir(parents=True, exist_ok=True)
    gcc = find_gcc()
    objs = []
    for stem, flags in ((name, C_FLAGS), (f"{name}_kernels", KERNEL_FLAGS)):
        obj = build / f"{stem}.o"
        cmd = [gcc, *flags, "-fPIC", "-I", str(src), "-c", str(src / f"{stem}.c"), "-o", str(obj)]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            raise ToolboxError(f"{stem}.c does not compile with {' '.join(flags)}:\n{res.stderr}")
        objs.append(str(obj))
    lib = build / f"lib{name}.so"
    res = subprocess.run([gcc, "-shared", *objs, "-lm", "-o", str(lib)], capture_output=True,
                         text=True, check=False)  # fmt: skip
    if res.returncode != 0:
        raise ToolboxError(f"linking {lib.name} failed:\n{res.stderr}")
    return lib


_D = ctypes.POINTER(ctypes.c_double)


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(_D)


class CController:
    """The generated API through ctypes; every call returns ``(status, outputs...)``."""

    def __init__(self, lib: str | Path, name: str, sizes: dict[str, int]):
        self.lib = ctypes.CDLL(str(lib))
        self.name, self.sizes = name, sizes
        N = sizes["n_aug"]

        class State(ctypes.Structure):
            _fields_ = [
                ("xhat", ctypes.c_double * N),
                ("xr", ctypes.c_double * N),
                ("steps", ctypes.c_ulong),
            ]

        self.State = State
        for fn in ("init", "step", "membership", "control", "observer_step", "reference_step"):
            getattr(self.lib, f"{name}_{fn}").restype = ctypes.c_int

    def _f(self, fn: str):
        return getattr(self.lib, f"{self.name}_{fn}")

    @staticmethod
    def _in(v) -> np.ndarray:
        return np.ascontiguousarray(v, dtype=float)

    def membership(self, x):
        """``h(x)``.

        Parameters
        ----------
        x : array_like
            The state at which the memberships are evaluated.

        Returns
        -------
        tuple
            ``(status, value)``: the C function's return code (0 on success) and its output.
        """
        h = np.zeros(self.sizes["rules"])
        return self._f("membership")(_ptr(self._in(x)), _ptr(h)), h

    def control(self, xhat, xr, r):
        """``u = K₁(x̂)(x̂ − x̄_r) + K₂x̄_r + K₃r``.

        Parameters
        ----------
        xhat : array_like
            The estimate x̂.
        xr : array_like
            The reference state x̄_r.
        r : array_like
            The reference input r.

        Returns
        -------
        tuple
            ``(status, value)``: the C function's return code (0 on success) and its output.
        """
        u = np.zeros(self.sizes["nu"])
        st = self._f("control")(_ptr(self._in(xhat)), _ptr(self._in(xr)), _ptr(self._in(r)),
                                _ptr(u))  # fmt: skip
        return st, u

    def observer_step(self, xhat, u, y, t: float = 0.0):
        """``x̂ + Δt·f_obs(x̂, u, y, t)``.

        Parameters
        ----------
        xhat : array_like
            The estimate x̂.
        u : array_like
            The applied input.
        y : array_like
            The measured output.
        t : float, optional
            The sample's time (s).

        Returns
        -------
        tuple
            ``(status, value)``: the C function's return code (0 on success) and its output.
        """
        out = np.zeros(self.sizes["n_aug"])
        st = self._f("observer_step")(
            _ptr(self._in(xhat)),
            _ptr(self._in(u)),
            _ptr(self._in(y)),
            ctypes.c_double(t),
            _ptr(out),
        )
        return st, out

    def reference_step(self, xr, r):
        """``x̄_r + Δt(Ā_r x̄_r + B̄_r r)``.

        Parameters
        ----------
        xr : array_like
            The reference state x̄_r.
        r : array_like
            The reference input r.

        Returns
        -------
        tuple
            ``(status, value)``: the C function's return code (0 on success) and its output.
        """
        out = np.zeros(self.sizes["n_aug"])
        return self._f("reference_step")(_ptr(self._in(xr)), _ptr(self._in(r)), _ptr(out)), out

    def new_state(self, xhat0, xr0):
        """A state struct after ``init``; returns ``(status, state)``.

        Parameters
        ----------
        xhat0 : array_like
            The initial estimate.
        xr0 : array_like
            The initial reference state.

        Returns
        -------
        tuple
            ``(status, state)``: the return code of ``init`` and the state struct.
        """
        s = self.State()
        st = self._f("init")(ctypes.byref(s), _ptr(self._in(xhat0)), _ptr(self._in(xr0)))
        return st, s

    def step(self, state, y, r):
        """One sample; returns ``(status, u)`` and advances ``state`` in place.

        Parameters
        ----------
        state
            The state struct (:meth:`new_state`), advanced in place.
        y : array_like
            The measured output.
        r : array_like
            The reference input.

        Returns
        -------
        tuple
            ``(status, u)``.
        """
        u = np.zeros(self.sizes["nu"])
        st = self._f("step")(ctypes.byref(state), _ptr(self._in(y)), _ptr(self._in(r)), _ptr(u))
        return st, u

    def new_state_physical(self, x0, xr0):
        """A state struct after ``init_physical`` (physical x(0), x_r(0)); ``(status, state)``.

        Parameters
        ----------
        x0 : array_like
            The initial state in physical units.
        xr0 : array_like
            The initial reference state in physical units.

        Returns
        -------
        tuple
            ``(status, state)``.
        """
        s = self.State()
        st = self._f("init_physical")(ctypes.byref(s), _ptr(self._in(x0)), _ptr(self._in(xr0)))
        return st, s

    def step_physical(self, state, y, r):
        """One sample in physical units (deviation designs); ``(status, u)``.

        Parameters
        ----------
        state
            The state struct, advanced in place.
        y : array_like
            The measured output in physical units.
        r : array_like
            The reference input in physical units.

        Returns
        -------
        tuple
            ``(status, u)``, u in physical units.
        """
        u = np.zeros(self.sizes["nu"])
        st = self._f("step_physical")(ctypes.byref(state), _ptr(self._in(y)), _ptr(self._in(r)),
                                      _ptr(u))  # fmt: skip
        return st, u

    def estimate_physical(self, state):
        """``x* + x̂`` on the plant rows; ``(status, x)``.

        Parameters
        ----------
        state
            The state struct.

        Returns
        -------
        tuple
            ``(status, x)``, the plant rows of the estimate in physical units.
        """
        x = np.zeros(self.sizes["nx"])
        return self._f("estimate_physical")(ctypes.byref(state), _ptr(x)), x


class CInTheLoop:
    """The proposed loop with the generated C as observer, controller and reference model.

    The true plant stays the Python one (``loop.plant``); at each step every
    path's observer and reference states go through the C ``step`` (one sample
    of Δt), whose Euler increments become the drift of those rows. So a
    simulation with :func:`toolbox.simulation.sde.simulate_sde` at the same Δt
    runs the deployed code in closed loop.

    Parameters
    ----------
    loop : ObserverBasedLoop
        Supplies the plant, its output and r(t).
    c : CController
    dt : float
        The deployment's sample time (the simulator's step).
    """

    def __init__(self, loop, c: CController, dt: float):
        self.loop, self.c, self.dt = loop, c, dt
        self.sources = loop.sources

    def _state(self, t: float, xh: np.ndarray, xr: np.ndarray):
        n = self.c.sizes["nx"]
        _st, s = self.c.new_state(np.zeros(n), np.zeros(n))
        s.steps = round(t / self.dt)  # the C observer's clock: t = steps·Δt
        ctypes.memmove(s.xhat, np.ascontiguousarray(xh).ctypes.data, xh.nbytes)
        ctypes.memmove(s.xr, np.ascontiguousarray(xr).ctypes.data, xr.nbytes)
        return s

    def drift(self, t: float, Z: np.ndarray, xi: dict) -> np.ndarray:
        """Drift of ``[x; x̂; x̄_r]`` with the C sample in place of (10), (12) and (14).

        Parameters
        ----------
        t : float
            Time (s).
        Z : ndarray
            (P, ·) stacked states of P paths.
        xi : dict
            The sample's noise and fault values, per signal.

        Returns
        -------
        ndarray
            (P, ·) drift.
        """
        X, Xh, Xr = self.loop.split(Z)
        y = self.loop.output(t, X, xi["n"])
        r = np.asarray(self.loop.r(t), dtype=float)
        U = np.zeros((Z.shape[0], self.c.sizes["nu"]))
        dXh, dXr = np.zeros_like(Xh), np.zeros_like(Xr)
        for p in range(Z.shape[0]):
            s = self._state(t, Xh[p], Xr[p])
            st, U[p] = self.c.step(s, y[p], r)
            if st < 0:  # > 0: a warning (outside the covered box), the step was taken
                raise ToolboxError(f"the generated C step returned {st} at t = {t:g} (path {p})")
            dXh[p] = (np.array(s.xhat) - Xh[p]) / self.dt
            dXr[p] = (np.array(s.xr) - Xr[p]) / self.dt
        return np.hstack([self.loop.plant.drift(t, X, U, xi["v"]), dXh, dXr])

    def control(self, t: float, Z: np.ndarray) -> np.ndarray:
        """``u`` of the C controller (14) at the rows of Z.

        Parameters
        ----------
        t : float
            Time (s).
        Z : ndarray
            (P, ·) stacked states of P paths.

        Returns
        -------
        ndarray
            (P, m) inputs.
        """
        _X, Xh, Xr = self.loop.split(Z)
        r = np.asarray(self.loop.r(t), dtype=float)
        return np.stack([self.c.control(Xh[p], Xr[p], r)[1] for p in range(Z.shape[0])])

    def diffusion(self, t: float, Z: np.ndarray) -> np.ndarray:
        """The plant's Wiener term (the C code has none).

        Parameters
        ----------
        t : float
            Time (s).
        Z : ndarray
            (P, ·) stacked states of P paths.

        Returns
        -------
        ndarray
            The plant's diffusion, stacked.
        """
        return self.loop.plant.stacked("h", Z)

    def jump(self, t: float, Z: np.ndarray) -> np.ndarray:
        """The plant's Poisson term.

        Parameters
        ----------
        t : float
            Time (s).
        Z : ndarray
            (P, ·) stacked states of P paths.

        Returns
        -------
        ndarray
            The plant's jump term, stacked.
        """
        return self.loop.plant.stacked("o", Z)
