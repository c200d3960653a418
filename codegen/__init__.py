"""C code generation for the observer and controller: standalone C99 with CasADi kernels.

:func:`generate` turns a :class:`~toolbox.synthesis.record.Design` into ``<model>_ftc.{h,c}`` (the C API)
and ``<model>_ftc_kernels.{h,c}`` (CasADi's generated math); see
:mod:`codegen.emit` for the embedded rules the code follows and
``docs/codegen.md`` for its use.
"""

from __future__ import annotations

import logging
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from codegen.check import check_kernels
from codegen.emit import emit_c
from codegen.harness import CController, CInTheLoop, build_shared
from codegen.kernels import Kernels, build_kernels, flop_count
from toolbox.arguments import checked
from toolbox.artefacts import staged_set
from toolbox.errors import ToolboxError, refuse_while_reimported
from toolbox.progress import reports_progress
from toolbox.simulation.step import check_step
from toolbox.synthesis.record import Design
from toolbox.toolchain import C_FLAGS, KERNEL_FLAGS, find_gcc

logger = logging.getLogger(__name__)

__all__ = [
    "C_FLAGS",
    "KERNEL_FLAGS",
    "TOLERANCE",
    "Deployment",
    "Kernels",
    "build_kernels",
    "c_in_the_loop",
    "emit_c",
    "flop_count",
    "generate",
]


def c_name(system) -> str:
    """The C prefix of a plant's deployment: ``<model name>_ftc`` as a C identifier.

    Parameters
    ----------
    system : StochasticSystem
        The plant.

    Returns
    -------
    str
        A valid C identifier.
    """
    import re

    stem = re.sub(r"\W", "_", system.name)
    return f"{'m_' if stem[:1].isdigit() else ''}{stem}_ftc"


@dataclass
class Deployment:
    """The C files of a design and how they compare with the Python reference.

    Attributes
    ----------
    paths : list of Path
        ``<name>.h, <name>.c, <name>_kernels.h, <name>_kernels.c``.
    errors : dict of str to float or None
        Largest relative error of each kernel against Python at the check
        points (:func:`codegen.check.check_kernels`); None when not checked.
    samples : int
        Check points (a tenth on the region's boundary).
    kernels : Kernels
        The CasADi kernels the C was emitted from (their sizes and functions).
    """

    paths: list[Path]
    errors: dict[str, float] | None
    samples: int
    kernels: Kernels | None = None

    def summary(self) -> str:
        """One line per fact, for a terminal.

        Returns
        -------
        str
            The files written, the check's errors and the kernels' sizes.
        """
        lines = [f"wrote {', '.join(str(p) for p in self.paths)}"]
        if self.errors is None:
            lines.append("check against Python skipped")
        else:
            lines.append(
                f"C against Python, max relative error at {self.samples} points (a tenth on the "
                "boundary): " + ", ".join(f"{k} {v:.1e}" for k, v in self.errors.items())
            )
        return "\n".join(lines)


#: Largest relative error of a kernel against the Python reference that passes.
TOLERANCE = 1e-12


@checked(
    "codegen.generate",
    design="toolbox.design(...) or toolbox.Design.load(path, plant)",
    out="a directory path",
)
@reports_progress
def generate(
    design: Design,
    out: str | Path,
    dt: float,
    check: bool = True,
    samples: int = 2000,
    log: Callable[[str], None] | None = None,
) -> Deployment:
    """Emit the C deployment of a design into ``out``, compiled and checked against Python first.

    The files are generated into a staging directory in ``out``, compiled
    warning-free and compared with the Python reference kernel by kernel; only
    then are the four moved into place together. A failed check leaves ``out``
    as it was.

    Parameters
    ----------
    design : Design
    out : path
        Output directory.
    dt : float
        Sample time of the deployed loop (s): the Python simulator's Δt of the
        scenario the design is meant for (no default: it is the plant's, not ours).
    check : bool
        Compile with gcc and compare with Python (needs gcc on PATH).
    samples : int
        Check points.
    log : callable, optional
        Receives a line per stage.

    Returns
    -------
    Deployment

    Raises
    ------
    ToolboxError
        A bad ``dt`` (not positive, or too long for the loop's fastest mode:
        :func:`toolbox.simulation.step.check_step`), no gcc (with ``check``), a compile error, or a kernel
        that differs from Python by more than :data:`TOLERANCE`.
    """
    refuse_while_reimported("codegen.generate")
    if (
        isinstance(dt, bool)
        or not isinstance(dt, int | float)
        or not (math.isfinite(dt) and dt > 0)
    ):
        raise ToolboxError(f"codegen: the sample time dt must be positive and finite, got {dt}")
    check_step(design, dt, "codegen")  # an Euler step the loop cannot take diverges in the C
    out = Path(out)
    name = c_name(design.system)
    if check:
        find_gcc()  # before any work: say so now, not after the kernels are built
    kernels = build_kernels(design, dt, prefix=f"{name}_k_")
    errors = None
    with staged_set(out) as stage, tempfile.TemporaryDirectory() as build:
        staged = emit_c(kernels, stage, name, design.model_hash, design.digest)
        if check:
            logger.info(
                f"[codegen] compiling with {' '.join(C_FLAGS)}, checking {samples} points ..."
            )
            c = CController(build_shared(stage, name, build), name, kernels.sizes)
            errors = check_kernels(c, kernels, design, samples, 0)
            if max(errors.values()) > TOLERANCE:
                raise ToolboxError(
                    f"the generated C differs from the Python reference by more than {TOLERANCE:g} "
                    f"({errors}); {out} is left as it was"
                )
    paths = [out / p.name for p in staged]
    return Deployment(paths, errors, samples if check else 0, kernels)


def c_in_the_loop(design, dt: float, build: str | Path):
    """Emit, check and build the C deployment of a design; ``loop → CInTheLoop``.

    Parameters
    ----------
    design : Design
    dt : float
        Sample time of the deployment and of the simulation.
    build : path
        A directory for the generated files and the library.

    Raises
    ------
    ToolboxError
        Without gcc, or when the generated C differs from Python (:func:`codegen.generate`).
    """
    build = Path(build)
    name = c_name(design.system)
    deployment = generate(design, build / "src", dt=dt)
    lib = build_shared(build / "src", name, build / "lib")
    c = CController(lib, name, deployment.kernels.sizes)
    return lambda loop: CInTheLoop(loop, c, dt)
