"""The whole Monte Carlo time loop in C: plant, observer, controller, noise and jumps per path.

:func:`toolbox.simulation.sde.simulate_sde` steps all paths together from
Python and calls the compiled vector fields once per step. Here the time loop
itself is compiled: for each path, every Euler–Maruyama step of (1) with the
stacked loop's fields (:class:`toolbox.simulation.loop.CompiledFields`) runs in
C, and blocks of paths run on all cores (threads; the C call releases the GIL).

The random numbers are numpy's own. Each path's generators are the
``Generator(PCG64)`` objects of :func:`toolbox.simulation.sde.path_generators`,
and the C code draws from their bit generators through numpy's C distribution
library (``libnpyrandom``: the same ziggurat normal and Poisson samplers as
``Generator.standard_normal`` and ``Generator.poisson``). It draws in the same
order and does the same floating-point operations as the numpy route, so the
same seed gives bitwise the same paths, events and recorded inputs (tests).
"""

from __future__ import annotations

import ctypes
import itertools
import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.errors import ToolboxError
from toolbox.simulation.compiled import casadi_sources
from toolbox.simulation.scenario import finite_value
from toolbox.simulation.sde import Event, SimulationResult, path_generators
from toolbox.toolchain import NATIVE_FLAGS, compile_library

__all__ = ["CompiledTimeLoop", "TimeLoopRun", "npyrandom_flags", "split_shared"]

#: Names of the inputs and outputs of a stacked loop's fields function (its contract with this module).
FIELD_INPUTS = ("z", "r", "f_a", "f_s", "v", "n", "t")
FIELD_OUTPUTS = ["drift", "h", "o", "u"]

_KINDS = {1: "non-finite", 2: "left region"}
_CHUNK = 250  # steps per call: the next chunk's shared table is computed while one runs

_LONG = np.dtype(f"i{ctypes.sizeof(ctypes.c_long)}")  # C's long, for the flags shared with C
_BITGEN = ctypes.pythonapi.PyCapsule_GetPointer  # a bit generator's bitgen_t, from its capsule
_BITGEN.restype, _BITGEN.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]

_DRIVER = """#define _POSIX_C_SOURCE 199309L  /* nanosleep */
#include <math.h>
#include <time.h>
#include <stdint.h>
#include <string.h>
#include "numpy/random/bitgen.h"
#include "{name}.h"

/* numpy's samplers (libnpyrandom); distributions.h itself needs Python.h */
double random_standard_normal(bitgen_t *bitgen_state);
void random_standard_normal_fill(bitgen_t *bitgen_state, intptr_t cnt, double *out);
int64_t random_poisson(bitgen_t *bitgen_state, double lam);

#define NZ {nz}
#define NV {nv}
#define NN {nn}
#define NU {nu}
#define NB {nb}
#define NSH {nsh}
#define CHUNK {chunk}

int {name}_run(int P, int chunk, int n_steps, int every, double dt, double sqrt_dt,
               double lam_dt, int diffusion, int jump, double *state, bitgen_t *const *gens,
               const double *shared, const double *lo, const double *hi, double *out,
               double *sig, int *stop, double *stop_state, long *sync, long *done);
void {name}_publish(long *flag, long value);

int {name}_shared(int K, double *table);

/* numpy's random_poisson for 0 < lam < 10 (the multiplication method) with enlam = exp(-lam)
   computed once instead of per draw: the same bits give the same draws */
static double poisson_small(bitgen_t *g, double enlam) {{
    double prod = 1.0;
    long x = 0;
    for (;;) {{
        prod *= g->next_double(g->state);
        if (prod > enlam) ++x;
        else return (double)x;
    }}
}}

/* each row [r, f_a, f_s, t, ...]: the values that depend on these alone, once per step */
int {name}_shared(int K, double *table) {{
    const casadi_real *arg[{sh}_SZ_ARG > 0 ? {sh}_SZ_ARG : 1];
    casadi_real *res[{sh}_SZ_RES > 0 ? {sh}_SZ_RES : 1];
    casadi_int iw[{sh}_SZ_IW > 0 ? {sh}_SZ_IW : 1];
    casadi_real w[{sh}_SZ_W > 0 ? {sh}_SZ_W : 1];
    int k;
    for (k = 0; k < K; ++k) {{
        arg[0] = table + (long)k * NSH;
        res[0] = table + (long)k * NSH + NB;
        if ({sh}(arg, res, iw, w, 0)) return -1;
    }}
    return 0;
}}

/* steps k0 <= k < k1 of P paths from their states; a stopped path (stop[3p] >= 0) is skipped */
static int chunk_of_paths(int P, int k0, int k1, int n_steps, int every, double dt,
                          double sqrt_dt, double lam_dt, int diffusion, int jump, double *state,
                          bitgen_t *const *gens, const double *shared, const double *lo,
                          const double *hi, double *out, double *sig, int *stop,
                          double *stop_state) {{
    const casadi_real *arg[{fn}_SZ_ARG > 0 ? {fn}_SZ_ARG : 1];
    casadi_real *res[{fn}_SZ_RES > 0 ? {fn}_SZ_RES : 1];
    casadi_int iw[{fn}_SZ_IW > 0 ? {fn}_SZ_IW : 1];
    casadi_real w[{fn}_SZ_W > 0 ? {fn}_SZ_W : 1];
    double za[NZ], zb[NZ], F[NZ], H[NZ], O[NZ], U[NU > 0 ? NU : 1];
    double bw[CHUNK], bp[CHUNK], bv[CHUNK * NV + 1], bn[CHUNK * NN + 1], dW, dN, sum;
    long n_rec = n_steps / every + 1, q;
    int p, k, i, m, bad;
    const double enlam = exp(-lam_dt);
    res[0] = F; res[1] = H; res[2] = O; res[3] = U;
    for (p = 0; p < P; ++p) {{
        bitgen_t *gw = gens[4 * p], *gp = gens[4 * p + 1];
        bitgen_t *gv = gens[4 * p + 2], *gn = gens[4 * p + 3];
        double *rec = out + (long)p * n_rec * NZ, *urec = sig + (long)p * n_rec * NU;
        double *z = za, *zn = zb, *tmp;
        if (stop[3 * p] >= 0) continue;
        memcpy(z, state + (long)p * NZ, sizeof za);
        m = k0 % every;  /* k = q·every + m, without a division per step */
        q = k0 / every;
        /* the chunk's draws, source by source: each source has its own generator, so this is
           the numpy route's sequence for each */
        random_standard_normal_fill(gw, k1 - k0, bw);
        if (lam_dt > 0.0 && lam_dt < 10.0) {{
            for (k = 0; k < k1 - k0; ++k) bp[k] = poisson_small(gp, enlam);
        }} else {{
            for (k = 0; k < k1 - k0; ++k) bp[k] = (double)random_poisson(gp, lam_dt);
        }}
        random_standard_normal_fill(gv, (intptr_t)(k1 - k0) * NV, bv);
        random_standard_normal_fill(gn, (intptr_t)(k1 - k0) * NN, bn);
        for (k = k0; k < k1; ++k) {{
            const double *sh = shared + (long)k * NSH;
            dW = sqrt_dt * bw[k - k0];
            dN = bp[k - k0];
            arg[0] = z; arg[1] = bv + (long)(k - k0) * NV; arg[2] = bn + (long)(k - k0) * NN;
            arg[3] = sh;
            if ({fn}(arg, res, iw, w, 0)) return -1;
            if (m == 0) memcpy(urec + q * NU, U, sizeof(double) * NU);
            sum = 0.0;
            /* the numpy route's operations, in its order: x + ((F dt + H dW) + O dN) */
            if (diffusion && jump) {{
                for (i = 0; i < NZ; ++i) {{
                    zn[i] = z[i] + ((F[i] * dt + H[i] * dW) + O[i] * dN);
                    sum += zn[i];
                }}
            }} else if (diffusion) {{
                for (i = 0; i < NZ; ++i) {{ zn[i] = z[i] + (F[i] * dt + H[i] * dW); sum += zn[i]; }}
            }} else if (jump) {{
                for (i = 0; i < NZ; ++i) {{ zn[i] = z[i] + (F[i] * dt + O[i] * dN); sum += zn[i]; }}
            }} else {{
                for (i = 0; i < NZ; ++i) {{ zn[i] = z[i] + F[i] * dt; sum += zn[i]; }}
            }}
            bad = 0;
            if (!isfinite(sum)) {{  /* a sum of finite values can overflow: look at each */
                for (i = 0; i < NZ; ++i) if (!isfinite(zn[i])) bad = 1;
            }}
            if (!bad && lo) {{
                for (i = 0; i < NZ; ++i) if (zn[i] < lo[i] || zn[i] > hi[i]) {{ bad = 2; break; }}
            }}
            if (bad) {{
                stop[3 * p] = k + 1; stop[3 * p + 1] = bad; stop[3 * p + 2] = bad == 2 ? i : -1;
                memcpy(stop_state + (long)p * NZ, zn, sizeof za);
                break;
            }}
            tmp = z; z = zn; zn = tmp;
            if (++m == every) {{
                m = 0;
                memcpy(rec + (++q) * NZ, z, sizeof za);
            }}
        }}
        if (stop[3 * p] >= 0) continue;
        memcpy(state + (long)p * NZ, z, sizeof za);
        if (k1 == n_steps && n_steps % every == 0) {{  /* the last input: the next step's draws */
            const double *sh = shared + (long)n_steps * NSH;
            random_standard_normal_fill(gv, NV, bv);
            random_standard_normal_fill(gn, NN, bn);
            arg[0] = z; arg[1] = bv; arg[2] = bn; arg[3] = sh;
            if ({fn}(arg, res, iw, w, 0)) return -1;
            memcpy(urec + (long)(n_steps / every) * NU, U, sizeof(double) * NU);
        }}
    }}
    return 0;
}}

void {name}_publish(long *flag, long value) {{ __atomic_store_n(flag, value, __ATOMIC_RELEASE); }}

/* all steps of P paths, chunk by chunk, each once the shared table has its rows (sync[0] rows
   ready, sync[1] set: give up); *done is the steps this block has finished */
int {name}_run(int P, int chunk, int n_steps, int every, double dt, double sqrt_dt,
               double lam_dt, int diffusion, int jump, double *state, bitgen_t *const *gens,
               const double *shared, const double *lo, const double *hi, double *out,
               double *sig, int *stop, double *stop_state, long *sync, long *done) {{
    struct timespec pause = {{0, 50000}};
    int k0, k1, code;
    for (k0 = 0; k0 < n_steps; k0 = k1) {{
        k1 = k0 + chunk < n_steps ? k0 + chunk : n_steps;
        while (__atomic_load_n(&sync[0], __ATOMIC_ACQUIRE) < (long)k1 + 1) {{
            if (__atomic_load_n(&sync[1], __ATOMIC_ACQUIRE)) return -3;
            nanosleep(&pause, NULL);
        }}
        code = chunk_of_paths(P, k0, k1, n_steps, every, dt, sqrt_dt, lam_dt, diffusion, jump,
                              state, gens, shared, lo, hi, out, sig, stop, stop_state);
        if (code) return code;
        __atomic_store_n(done, (long)k1, __ATOMIC_RELEASE);
    }}
    return 0;
}}
"""


def npyrandom_flags() -> tuple[str, ...]:
    """Compiler and linker arguments for numpy's C random library (header and ``libnpyrandom.a``).

    Returns
    -------
    tuple[str, ...]

    Raises
    ------
    ToolboxError
        When this numpy ships no ``libnpyrandom`` (numpy < 1.19, or a stripped build).
    """
    root = Path(np.__file__).parent
    include, lib = Path(np.get_include()), root / "random" / "lib"
    if not (include / "numpy" / "random" / "bitgen.h").exists() or not any(lib.glob("*npyrandom*")):
        raise ToolboxError(
            f"numpy {np.__version__} ships no C random library (numpy/random/lib/libnpyrandom.a), "
            "so the time loop cannot run in C; use route='numpy' or install numpy ≥ 1.19 from a wheel"
        )
    return ("-I", str(include), "-L", str(lib), "-lnpyrandom")


@dataclass(frozen=True)
class TimeLoopRun:
    """What one simulation of :class:`CompiledTimeLoop` needs besides the paths' seeds.

    Attributes
    ----------
    x0 : ndarray (P, nz)
    dt : float
    n_steps : int
    jump_intensity : float
    diffusion, jump : bool
        Whether the Wiener and the Poisson terms are on (off in noise-free runs).
    box : (lower, upper) or None
        Stop a path that leaves it (NaN or infinite bounds are open).
    record_every : int
    shared : callable
        ``shared(t)`` → the inputs every path shares at time t: ``r, f_a, f_s``.
    """

    x0: np.ndarray
    dt: float
    n_steps: int
    jump_intensity: float
    diffusion: bool
    jump: bool
    box: tuple[np.ndarray, np.ndarray] | None
    record_every: int
    shared: Callable[[float], tuple]


class CompiledTimeLoop:
    """The Euler–Maruyama time loop of a stacked closed loop, compiled with its fields.

    Parameters
    ----------
    fields : casadi.Function
        ``(z, r, f_a, f_s, v, n, t) → (drift, h, o, u)`` of one path (the
        loop's ``fields_function()``); ``u`` is the input recorded as the signal.
    name : str
        Name of the compiled library.

    Raises
    ------
    ToolboxError
        Without gcc or numpy's C random library, or for a fields function of
        another shape.
    """

    def __init__(self, fields: ca.Function, name: str = "spfs_time_loop"):
        names = tuple(fields.name_in(i) for i in range(fields.n_in()))
        if fields.n_in() != len(FIELD_INPUTS) or fields.n_out() != 4:
            raise ToolboxError(
                f"the time loop needs fields (z, r, f_a, f_s, v, n, t) → (drift, h, o, u); "
                f"{fields.name()} has inputs {names} and {fields.n_out()} outputs"
            )
        self.sizes = dict(zip(FIELD_INPUTS, (fields.size1_in(i) for i in range(7)), strict=True))
        self.nz, self.nu = self.sizes["z"], fields.size1_out(3)
        step, shared = split_shared(fields)
        self.n_base = sum(self.sizes[k] for k in ("r", "f_a", "f_s", "t"))
        self.n_shared = self.n_base + shared.size1_out(0)
        files = casadi_sources([step, shared], name)
        files[f"{name}_driver.c"] = _DRIVER.format(
            name=name, fn=step.name(), sh=shared.name(), nz=self.nz, nv=self.sizes["v"],
            nn=self.sizes["n"], nu=self.nu, nb=self.n_base, nsh=self.n_shared, chunk=_CHUNK,
        )  # fmt: skip
        lib = ctypes.CDLL(str(compile_library(files, name, (*NATIVE_FLAGS, *npyrandom_flags()))))
        P = ctypes.c_void_p
        self._shared = getattr(lib, f"{name}_shared")
        self._shared.restype, self._shared.argtypes = ctypes.c_int, [ctypes.c_int, P]
        self._run = getattr(lib, f"{name}_run")
        self._run.restype = ctypes.c_int
        I, D = ctypes.c_int, ctypes.c_double  # noqa: E741
        self._run.argtypes = [I, I, I, I, D, D, D, I, I, P, P, P, P, P, P, P, P, P, P, P]
        self._publish = getattr(lib, f"{name}_publish")
        self._publish.restype, self._publish.argtypes = None, [P, ctypes.c_long]

    def simulate(
        self,
        run: TimeLoopRun,
        seed,
        n_paths: int,
        workers: int | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> SimulationResult:
        """Simulate ``n_paths`` paths; the result of ``simulate_sde`` with the loop's callbacks.

        Parameters
        ----------
        run : TimeLoopRun
        seed : int, SeedSequence or list of SeedSequence
            As :func:`toolbox.simulation.sde.path_generators`: path p draws from the
            same generators as in the numpy route.
        n_paths : int
        workers : int, optional
            Threads (default: all cores); the result does not depend on it.
        progress : callable, optional
            ``progress(done_steps, total_steps)`` after each chunk of steps.

        Returns
        -------
        SimulationResult
            States ``(P, T, nz)``, events and the recorded ``u`` as signals.
        """
        if (
            not (math.isfinite(run.dt) and run.dt > 0)
            or min(run.n_steps, run.record_every, n_paths) < 1
        ):
            raise ToolboxError(
                f"time loop: dt must be positive and n_steps, record_every, n_paths ≥ 1; got dt = "
                f"{run.dt}, n_steps = {run.n_steps}, record_every = {run.record_every}, n_paths = {n_paths}"
            )
        state = np.array(np.broadcast_to(run.x0, (n_paths, self.nz)), dtype=float, order="C")
        every, steps = run.record_every, run.n_steps
        n_rec = steps // every + 1
        box = None  # NaN bounds stay open: every comparison with NaN is false, as in numpy
        if run.box is not None:
            box = tuple(np.ascontiguousarray(np.broadcast_to(b, (self.nz,)), dtype=float)
                        for b in run.box)  # fmt: skip
        out = np.full((n_paths, n_rec, self.nz), np.nan)
        out[:, 0] = state
        sig = np.full((n_paths, n_rec, self.nu), np.nan)
        stop = np.full((n_paths, 3), -1, dtype=np.intc)
        stop_state = np.full((n_paths, self.nz), np.nan)
        table = np.zeros((steps + 1, self.n_shared))
        handles = np.zeros((n_paths, 4), dtype=np.uintp)
        self._check_shared(run)
        scalars = (steps, every, run.dt, math.sqrt(run.dt), run.jump_intensity * run.dt,
                   int(run.diffusion), int(run.jump and run.jump_intensity > 0))  # fmt: skip
        workers = workers or os.cpu_count() or 1
        size = -(-n_paths // (4 * workers))  # several blocks per thread: the first starts early
        blocks = [range(a, min(a + size, n_paths)) for a in range(0, n_paths, size)]
        sync = np.zeros(2, dtype=_LONG)  # rows of the table ready; give up
        done = np.zeros(len(blocks), dtype=_LONG)  # steps each block has finished

        def one(b: int, block: range) -> int:
            a = block.start
            return self._run(
                len(block), _CHUNK, *scalars, state[a:].ctypes.data, handles[a:].ctypes.data,
                table.ctypes.data, None if box is None else box[0].ctypes.data,
                None if box is None else box[1].ctypes.data, out[a:].ctypes.data,
                sig[a:].ctypes.data, stop[a:].ctypes.data, stop_state[a:].ctypes.data,
                sync.ctypes.data, done[b:].ctypes.data,
            )  # fmt: skip

        gens = []  # kept alive to the end: the C code holds their states
        with ThreadPoolExecutor(max_workers=workers) as pool:
            try:
                self._fill_table(run, table, 0, min(_CHUNK, steps) + 1)
                self._publish(sync.ctypes.data, min(_CHUNK, steps) + 1)
                futures = []
                chunks = iter(range(_CHUNK, steps, _CHUNK))
                # alternately a block's generators (it starts once they exist) and the next
                # chunk of the table, so that the running blocks always have rows to go on with
                for b, block in enumerate(blocks):
                    gens.append(_block_generators(seed, n_paths, block, handles))
                    futures.append(pool.submit(one, b, block))
                    self._next_chunk(run, table, sync, next(chunks, None), steps)
                for k0 in chunks:  # the rest of the table as paths run
                    self._next_chunk(run, table, sync, k0, steps)
            finally:
                self._publish(sync[1:].ctypes.data, 0 if sync[0] == steps + 1 else 1)
            _wait(futures, done, steps, progress)
        del gens
        events = _events(stop, stop_state, run.dt)
        return SimulationResult(np.arange(n_rec) * run.dt * every, out, events, sig)

    def _next_chunk(
        self, run: TimeLoopRun, table: np.ndarray, sync: np.ndarray, k0, steps: int
    ) -> None:
        """Rows k0 + 1 … k0 + CHUNK of the table, then published to the running blocks."""
        if k0 is not None:
            k1 = min(k0 + _CHUNK, steps)
            self._fill_table(run, table, k0 + 1, k1 + 1)
            self._publish(sync.ctypes.data, k1 + 1)

    def _check_shared(self, run: TimeLoopRun) -> None:
        """The sizes of ``r, f_a, f_s`` at t = 0 against the fields' inputs."""
        for key, value in zip(("r", "f_a", "f_s"), run.shared(0.0), strict=True):
            if np.size(value) != self.sizes[key]:
                raise ToolboxError(
                    f"the time loop's shared input {key}(0) has {np.size(value)} entries; the "
                    f"loop's fields take {self.sizes[key]}"
                )

    def _fill_table(self, run: TimeLoopRun, table: np.ndarray, a: int, b: int) -> None:
        """Rows a ≤ k < b of the shared table: ``[r, f_a, f_s, t, s]`` at t_k = k·dt.

        ``s`` are the values of the fields that depend on these alone (see
        :func:`split_shared`), computed once per step for all paths, in C. The
        times are the numpy route's, k·dt.
        """
        b = min(b, table.shape[0])
        sizes = [self.sizes[key] for key in ("r", "f_a", "f_s")]
        offsets = np.cumsum([0, *sizes])
        times = [k * run.dt for k in range(a, b)]
        values = [run.shared(t) for t in times]
        for j, (lo, hi) in enumerate(itertools.pairwise(offsets)):
            # raises on a wrong size, checked before with a clear message
            table[a:b, lo:hi] = np.reshape([v[j] for v in values], (b - a, hi - lo))
            bad = ~np.isfinite(table[a:b, lo:hi]).all(axis=1)
            if bad.any():  # the whole block at once, not a check per step
                k = int(np.argmax(bad))
                finite_value(("r", "f_a", "f_s")[j], times[k], table[a + k, lo:hi])
        table[a:b, offsets[-1]] = times
        if b > a and self._shared(b - a, table[a:].ctypes.data) != 0:
            raise ToolboxError("the compiled time loop reported an evaluation error")


def split_shared(fields: ca.Function) -> tuple[ca.Function, ca.Function]:
    """The fields split into a per-path step and what all paths share at a time step.

    Every subexpression of ``fields`` that depends only on ``r, f_a, f_s, t``
    (a start-up gain blend, ``B_r r``, the feedforward of r, ...) is the same
    for all paths of a step. It becomes an input ``s`` of the per-path
    function, computed once per step by the shared function: the same
    operations on the same values, so the same results to the last bit, with
    fewer operations per path.

    Parameters
    ----------
    fields : ca.Function
        The loop's fields function (:meth:`ObserverBasedLoop.fields_function`).

    Returns
    -------
    (casadi.Function, casadi.Function)
        ``step(z, v, n, sh) → (drift, h, o, u)`` with ``sh = [r, f_a, f_s, t, s]``,
        and ``shared([r, f_a, f_s, t]) → s``.
    """
    z, r, fa, fs, v, n, t = fields.sx_in()
    outs, symbols, values = _hoisted(fields.call([z, r, fa, fs, v, n, t]), ca.vertcat(z, v, n))
    base = ca.vertcat(r, fa, fs, t)
    step = ca.Function("time_loop_step", [z, v, n, ca.vertcat(base, symbols)], outs,
                       ["z", "v", "n", "sh"], list(fields.name_out()), {"cse": True})  # fmt: skip
    shared = ca.Function("time_loop_shared", [base], [values], ["base"], ["s"], {"cse": True})
    return step, shared


def _hoisted(exprs: list[ca.SX], per_path: ca.SX) -> tuple[list[ca.SX], ca.SX, ca.SX]:
    """``exprs`` with their maximal subexpressions free of ``per_path`` replaced by symbols.

    Returns the new expressions, the new symbols and the expressions they stand for.
    """
    path_symbols = {per_path[i].element_hash() for i in range(per_path.numel())}
    memo: dict[int, tuple[ca.SX, bool]] = {}  # node → (rebuilt node, free of per_path)
    hoisted: dict[int, tuple[ca.SX, ca.SX]] = {}  # node → (symbol, original)

    def lift(node: ca.SX) -> ca.SX:
        new, free = memo[node.element_hash()]
        if not free or node.is_symbolic() or node.is_constant():
            return new
        key = node.element_hash()
        if key not in hoisted:
            hoisted[key] = (ca.SX.sym(f"s{len(hoisted)}"), node)
        return hoisted[key][0]

    def visit(root: ca.SX) -> None:
        stack = [(root, False)]  # iterative post-order: expression graphs are deep
        while stack:
            node, ready = stack.pop()
            key = node.element_hash()
            if key in memo:
                continue
            if node.is_symbolic() or node.is_constant() or node.n_dep() == 0:
                memo[key] = (node, key not in path_symbols)
                continue
            deps = [node.dep(k) for k in range(node.n_dep())]
            if not ready:
                stack.append((node, True))
                stack.extend((d, False) for d in deps if d.element_hash() not in memo)
                continue
            if all(memo[d.element_hash()][1] for d in deps):
                memo[key] = (node, True)
                continue
            new = [lift(d) for d in deps]
            rebuilt = (ca.SX.binary(node.op(), *new) if len(new) == 2
                       else ca.SX.unary(node.op(), new[0]))  # fmt: skip
            memo[key] = (rebuilt, False)

    outs = []
    for E in exprs:
        M = ca.SX.zeros(*E.shape)
        for i, j in np.ndindex(*E.shape):
            visit(E[i, j])
            M[i, j] = lift(E[i, j])
        outs.append(M)
    symbols = [s for s, _ in hoisted.values()]
    values = [e for _, e in hoisted.values()]
    return outs, ca.vertcat(ca.SX(0, 1), *symbols), ca.vertcat(ca.SX(0, 1), *values)


def _wait(futures, done: np.ndarray, steps: int, progress) -> None:
    """Wait for the blocks; report the steps all blocks have passed as they pass them."""
    reported = 0
    while True:
        finished = all(f.done() for f in futures)
        passed = int(done.min())
        if progress is not None and passed > reported:
            reported = passed
            progress(passed, steps)
        if finished:
            break
        futures_wait(futures, timeout=0.05)
    if any(f.result() != 0 for f in futures):
        raise ToolboxError("the compiled time loop reported an evaluation error")


def _block_generators(seed, n_paths: int, block: range, handles: np.ndarray) -> list:
    """The numpy route's generators of the block's paths; their C handles into ``handles``."""
    gens = path_generators(seed, n_paths, 4, paths=block)
    for p, row in zip(block, gens, strict=True):
        handles[p] = [_BITGEN(g.bit_generator.capsule, b"BitGenerator") for g in row]
    return gens


def _events(stop: np.ndarray, state: np.ndarray, dt: float) -> list[Event]:
    """The stopped paths as the numpy route reports them."""
    events = []
    for p in np.flatnonzero(stop[:, 0] >= 0):
        step, kind, j = (int(v) for v in stop[p])
        xs = tuple(float(v) for v in state[p])
        detail = f"(state {j} = {state[p, j]:.4g})" if kind == 2 else ""
        t = (step - 1) * dt + dt
        events.append(Event(int(p), t, _KINDS[kind], xs, detail))
    return events
