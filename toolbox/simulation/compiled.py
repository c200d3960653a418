"""A CasADi function compiled to C and evaluated over a batch of paths (the simulator's fast path).

Calling a CasADi function from Python on a (n × P) matrix spends most of its time
converting arrays (docs/benchmarks.md, "Measurements behind the choices"). Here the
function is generated as C, compiled once with a loop over paths around it, and called
through ctypes on the numpy arrays in place: per-path inputs are rows of ``(P, k)``
arrays, shared inputs are vectors. Libraries are cached by the hash of their source, so
processes of one campaign compile once."""

from __future__ import annotations

import ctypes
import os
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.errors import ToolboxError
from toolbox.toolchain import compile_library

__all__ = ["BatchFunction", "casadi_sources", "compile_batch"]

_WRAPPER = """#include "{name}.h"

int {name}_batch(int P, const double *const *in, const long *stride, double *const *out,
                 const long *out_stride);

int {name}_batch(int P, const double *const *in, const long *stride, double *const *out,
                 const long *out_stride) {{
    const casadi_real *arg[{fn}_SZ_ARG > 0 ? {fn}_SZ_ARG : 1];
    casadi_real *res[{fn}_SZ_RES > 0 ? {fn}_SZ_RES : 1];
    casadi_int iw[{fn}_SZ_IW > 0 ? {fn}_SZ_IW : 1];
    casadi_real w[{fn}_SZ_W > 0 ? {fn}_SZ_W : 1];
    int p, i;
    for (p = 0; p < P; ++p) {{
        for (i = 0; i < {n_in}; ++i) arg[i] = in[i] + (long)p * stride[i];
        for (i = 0; i < {n_out}; ++i) res[i] = out[i] + (long)p * out_stride[i];
        if ({fn}(arg, res, iw, w, 0)) return -1;
    }}
    return 0;
}}
"""


def casadi_sources(fns: ca.Function | list[ca.Function], name: str) -> dict[str, str]:
    """``name.c`` and ``name.h``: the function(s) as C, from CasADi's code generator.

    Parameters
    ----------
    fns : ca.Function | list[ca.Function]
        The function(s).
    name : str
        The C file's name.

    Returns
    -------
    dict[str, str]
        ``{file name: source}``.
    """
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
        for fn in fns if isinstance(fns, list) else [fns]:
            cg.add(fn)
        cg.generate(tmp + os.sep)
        return {f: Path(tmp, f).read_text() for f in (f"{name}.c", f"{name}.h")}


def _sources(fn: ca.Function, name: str) -> dict[str, str]:
    """``name.c``, ``name.h`` from CasADi and the batch loop ``name_batch.c``."""
    files = casadi_sources(fn, name)
    files[f"{name}_batch.c"] = _WRAPPER.format(
        name=name, fn=fn.name(), n_in=fn.n_in(), n_out=fn.n_out()
    )
    return files


class BatchFunction:
    """``fn`` over P paths: ``call(per_path, shared) → outputs``, each output ``(P, k)``.

    Parameters
    ----------
    lib : Path
        The compiled library (:func:`compile_batch`).
    name : str
    fn : casadi.Function
        Dense column inputs and outputs.
    per_path : sequence of bool
        For each input, whether it differs between paths (a row of a ``(P, k)``
        array) or is shared (a vector).
    """

    def __init__(self, lib: Path, name: str, fn: ca.Function, per_path):
        self._lib = ctypes.CDLL(str(lib))
        self._call = getattr(self._lib, f"{name}_batch")
        self._call.restype = ctypes.c_int
        self.sizes_in = [fn.size1_in(i) for i in range(fn.n_in())]
        self.sizes_out = [fn.size1_out(i) for i in range(fn.n_out())]
        self.per_path = tuple(bool(p) for p in per_path)
        if len(self.per_path) != fn.n_in():
            raise ToolboxError(f"per_path has {len(self.per_path)} flags for {fn.n_in()} inputs")

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        """Evaluate; inputs in the function's order (``(P, k)`` or ``(k,)`` by ``per_path``)."""
        arrays = [np.ascontiguousarray(a, dtype=float) for a in inputs]
        P = next(a.shape[0] for a, p in zip(arrays, self.per_path, strict=True) if p)
        for a, p, k in zip(arrays, self.per_path, self.sizes_in, strict=True):
            want = (P, k) if p else (k,)
            if a.shape != want:
                raise ToolboxError(f"batch input of shape {a.shape}, expected {want}")
        outs = [np.empty((P, k)) for k in self.sizes_out]
        D = ctypes.POINTER(ctypes.c_double)
        ins = (D * len(arrays))(*(a.ctypes.data_as(D) for a in arrays))
        stride = (ctypes.c_long * len(arrays))(*(k if p else 0 for k, p in
                                                 zip(self.sizes_in, self.per_path, strict=True)))  # fmt: skip
        res = (D * len(outs))(*(o.ctypes.data_as(D) for o in outs))
        ostride = (ctypes.c_long * len(outs))(*self.sizes_out)
        if self._call(ctypes.c_int(P), ins, stride, res, ostride) != 0:
            raise ToolboxError("the batch kernel reported an evaluation error")
        return outs


def compile_batch(fn: ca.Function, per_path, name: str = "batch") -> BatchFunction:
    """Generate, compile (or reuse) and load ``fn`` as a batch function.

    Parameters
    ----------
    fn : ca.Function
        The function.
    per_path
        The indices of the inputs that differ per path.
    name : str, optional
        The library's name.

    Returns
    -------
    BatchFunction
        The function over (P, k) rows.

    Raises
    ------
    ToolboxError
        Without gcc, or when the generated code does not compile.
    """
    return BatchFunction(compile_library(_sources(fn, name), name), name, fn, per_path)
