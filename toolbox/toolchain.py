"""The C toolchain: the flags every C file of the toolbox compiles with, gcc, and a cache of
shared libraries built from generated sources.

The simulator's compiled fields (:mod:`toolbox.simulation.compiled`,
:mod:`toolbox.simulation.time_loop`) and the emitted deployment code (:mod:`codegen`) both
build with it, so a warning fails the build the same way everywhere.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

from toolbox.errors import ToolboxError

__all__ = ["C_FLAGS", "KERNEL_FLAGS", "NATIVE_FLAGS", "compile_library", "find_gcc"]

#: Flags the generated API files must compile with, warning-free.
C_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror")
#: The kernels add this one: CasADi's uniform kernel signature has unused parameters.
KERNEL_FLAGS = (*C_FLAGS, "-Wno-unused-parameter")
#: Tuned to the CPU it runs on, for the simulator's own libraries (never for emitted code).
#: Value-safe: no fused multiply-add (measured: -mfma alone changes results at 1e-14), no
#: reassociation; the tests compare these libraries with the numpy route bit for bit. On a
#: CPU with AVX-512, -march=native -mno-fma still fused (AVX-512F brings its own FMA) and the
#: routes parted at 1e-16; with -mno-avx512f too, and contraction off, they agree again.
NATIVE_FLAGS = (
    ("-O3", "-march=native", "-mno-fma", "-mno-avx512f", "-ffp-contract=off")
    if platform.machine() in ("x86_64", "AMD64")
    else ("-O3", "-ffp-contract=off")
)


def find_gcc() -> str:
    """The path of gcc.

    Returns
    -------
    str

    Raises
    ------
    ToolboxError
        When gcc is not on PATH.
    """
    gcc = shutil.which("gcc")
    if gcc is None:
        raise ToolboxError("gcc is not on PATH: install it (e.g. `apt-get install gcc`)")
    return gcc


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

    Parameters
    ----------
    files : dict[str, str]
        ``{file name: C source}``.
    name : str
        The library's name.
    extra : tuple[str, ...], optional
        Further compiler and linker arguments.

    Returns
    -------
    Path
        The shared library.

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
