"""A CasADi function compiled to C and evaluated over a batch of paths (the simulator's fast path).

Calling a CasADi function from Python on a (n × P) matrix spends most of its
time converting arrays (measured on the AGV loop: 3.5 of 5.3 ms for 1000
paths). Here the function is generated as C, compiled once with a loop over
paths around it, and called through ctypes on the numpy arrays in place:
per-path inputs are rows of ``(P, k)`` arrays, shared inputs are vectors.
Libraries are cached by the hash of their source, so processes of one
campaign compile once.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.errors import ToolboxError

__all__ = [
    "C_FLAGS", "KERNEL_FLAGS", "NATIVE_FLAGS", "BatchFunction", "casadi_sources", "compile_batch",
    "compile_library", "find_gcc",
]  # fmt: skip

#: Flags the generated API files must compile with, warning-free.
C_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror")
#: The kernels add this one: CasADi's uniform kernel signature has unused parameters.
KERNEL_FLAGS = (*C_FLAGS, "-Wno-unused-parameter")
#: Tuned to the CPU it runs on, for the simulator's own libraries (never for emitted code).
#: Value-safe: no fused multiply-add (measured: -mfma alone changes results at 1e-14), no
#: reassociation; the tests compare these libraries with the numpy route bit for bit.
NATIVE_FLAGS = (
    ("-O3", "-march=native", "-mno-fma") if platform.machine() in ("x86_64", "AMD64")
    else ("-O3", "-ffp-contract=off")
)


def find_gcc() -> str:
    """The path of gcc.

    Raises
    ------
    ToolboxError
        When gcc is not on PATH.
    """
    gcc = shutil.which("gcc")
    if gcc is None:
        raise ToolboxError("gcc is not on PATH: install it (e.g. `apt-get install gcc`)")
    return gcc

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
    """``name.c`` and ``name.h``: the function(s) as C, from CasADi's code generator."""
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


def _this_cpu() -> str:
    """What identifies this CPU for ``-march=native`` (its model and feature flags)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.machine() + platform.processor()
    keys = ("model name", "flags", "Features", "CPU part")
    return "".join(sorted({line for line in info.splitlines() if line.startswith(keys)}))


def _cache_dir() -> Path:
    return Path(tempfile.gettempdir()) / "spfs-batch-kernels"


def compile_library(files: dict[str, str], name: str, extra: tuple[str, ...] = ()) -> Path:
    """Compile C sources to a shared library in the kernel cache (or reuse it); its path.

    ``extra`` are further compiler and linker arguments (include and library
    paths); they are part of the cache key with the sources.

    Raises
    ------
    ToolboxError
        Without gcc, or when the sources do not compile.
    """
    gcc = find_gcc()
    text = "".join(files[k] for k in sorted(files)) + "\0".join(extra)
    if any(flag.startswith("-march=native") for flag in extra):
        text += _this_cpu()  # a library tuned to one CPU is not reused on another
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    lib = _cache_dir() / f"lib{name}_{key}.so"
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        for fname, text in files.items():
            Path(tmp, fname).write_text(text)
        staged = Path(tmp, lib.name)
        srcs = [str(Path(tmp, f)) for f in files if f.endswith(".c")]
        cmd = [gcc, *KERNEL_FLAGS, "-fPIC", "-shared", "-I", tmp, *srcs, *extra, "-lm", "-o",
               str(staged)]  # fmt: skip
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            raise ToolboxError(f"the compiled kernel {name} does not compile:\n{res.stderr}")
        os.replace(staged, lib)  # atomic: concurrent processes see a whole library or none
    return lib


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

    Raises
    ------
    ToolboxError
        Without gcc, or when the generated code does not compile.
    """
    return BatchFunction(compile_library(_sources(fn, name), name), name, fn, per_path)
