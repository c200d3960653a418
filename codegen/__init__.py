"""C code generation for the observer and controller: standalone C99 with CasADi kernels.

:func:`generate` turns a ``design.json`` into ``<model>_ftc.{h,c}`` (the C API)
and ``<model>_ftc_kernels.{h,c}`` (CasADi's generated math); see
:mod:`codegen.emit` for the embedded rules the code follows and
``docs/codegen.md`` for its use.
"""

from __future__ import annotations

from pathlib import Path

from .emit import C_FLAGS, KERNEL_FLAGS, emit_c
from .kernels import Kernels, build_kernels, flop_count

__all__ = [
    "C_FLAGS",
    "KERNEL_FLAGS",
    "Kernels",
    "build_kernels",
    "emit_c",
    "flop_count",
    "generate",
]


def c_name(system) -> str:
    """The C prefix of a plant's deployment: ``<model name>_ftc`` as a C identifier."""
    import re

    stem = re.sub(r"\W", "_", system.name)
    return f"{'m_' if stem[:1].isdigit() else ''}{stem}_ftc"


def generate(design_path: str | Path, system, out: str | Path, dt: float = 1e-3) -> list[Path]:
    """Emit the C deployment of a design into ``out``.

    Parameters
    ----------
    design_path : path
        A ``design.json`` (validated; its model hash must match ``system``).
    system : StochasticSystem
        The model the design was made for.
    out : path
        Output directory.
    dt : float
        Sample time of the deployed loop (s); the Python simulator's Δt.

    Returns
    -------
    list of Path
        The files written.
    """
    import math

    from toolbox.design import fuzzy_model_for, load_design_json
    from toolbox.errors import ToolboxError

    if not (math.isfinite(dt) and dt > 0):
        raise ToolboxError(f"codegen: the sample time dt must be positive and finite, got {dt}")
    doc = load_design_json(design_path)
    fm = fuzzy_model_for(doc, system)
    name = c_name(system)
    kernels = build_kernels(doc, fm, dt, prefix=f"{name}_k_")
    return emit_c(kernels, out, name, doc["model"]["hash"])
