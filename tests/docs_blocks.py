"""The Python blocks of README.md and docs/*.md, what each promises to print, and how to check it.

A block promises its output in the fenced ``text`` block that follows it, introduced by a line
that starts with "Prints". Each promised line must appear in the output, in order, among other
lines (the design's log). In a promised line, ``...`` stands for any text, and a number matches
the printed one to the digits it shows (``558.3`` matches 558.33); a zero in scientific notation
(``0.0e+00``) means exactly zero.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_FENCE = re.compile(r"^```(\w*)\s*$")
_NUMBER = r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?"


@dataclass(frozen=True)
class Block:
    """One Python block of a document and the lines it promises to print."""

    doc: Path
    line: int
    code: str
    promised: tuple[str, ...]

    @property
    def name(self) -> str:
        return f"{self.doc.relative_to(ROOT).as_posix()}:{self.line}"


def _fences(lines: list[str]) -> list[tuple[str, int, int]]:
    """``(language, first line, end line)`` of every fenced block (0-based, end exclusive)."""
    out, k = [], 0
    while k < len(lines):
        m = _FENCE.match(lines[k])
        if m:
            end = next(j for j in range(k + 1, len(lines)) if lines[j].startswith("```"))
            out.append((m.group(1), k + 1, end))
            k = end + 1
        else:
            k += 1
    return out


def blocks(doc: Path) -> list[Block]:
    """Every ``python`` block of ``doc`` with the output promised after it."""
    lines = doc.read_text().splitlines()
    fences = _fences(lines)
    out = []
    for i, (lang, start, end) in enumerate(fences):
        if lang != "python":
            continue
        promised: tuple[str, ...] = ()
        k = end + 1
        while k < len(lines) and not lines[k].strip():
            k += 1
        if k < len(lines) and lines[k].startswith("Prints") and i + 1 < len(fences):
            _lang, s, e = fences[i + 1]
            promised = tuple(lines[s:e])
        out.append(Block(doc, start, "\n".join(lines[start:end]) + "\n", promised))
    return out


def all_blocks() -> list[Block]:
    return [b for doc in DOCS for b in blocks(doc)]


def _pattern(promised: str) -> tuple[re.Pattern, list[str]]:
    """A regex for one promised line, and the numbers it shows (matched to their digits)."""
    parts, numbers = [], []
    for k, piece in enumerate(promised.rstrip().split("...")):
        if k:
            parts.append(".*?")
        pos = 0
        for m in re.finditer(_NUMBER, piece):
            parts.append(re.escape(piece[pos : m.start()]))
            parts.append(f"({_NUMBER})")
            numbers.append(m.group(0))
            pos = m.end()
        parts.append(re.escape(piece[pos:]))
    return re.compile("^" + "".join(parts) + r"\s*$"), numbers


def _agrees(shown: str, printed: str) -> bool:
    """``printed`` rounds to ``shown`` at the digits ``shown`` has."""
    mantissa, _, exponent = shown.lower().partition("e")
    if exponent and float(shown) == 0.0:
        return float(printed) == 0.0
    decimals = len(mantissa.partition(".")[2])
    half = 0.5 * 10.0 ** (int(exponent or 0) - decimals)
    return math.isclose(float(printed), float(shown), rel_tol=0.0, abs_tol=half * (1 + 1e-9))


def matches(promised: str, line: str) -> bool:
    pattern, shown = _pattern(promised)
    m = pattern.match(line)
    return bool(m) and all(_agrees(s, p) for s, p in zip(shown, m.groups(), strict=True))


def missing(promised: tuple[str, ...], output: str) -> list[str]:
    """The promised lines not found in ``output``, in order (empty when all are)."""
    lines, k, lost = output.splitlines(), 0, []
    for want in promised:
        j = next((j for j in range(k, len(lines)) if matches(want, lines[j])), None)
        if j is None:
            lost.append(want)
        else:
            k = j + 1
    return lost


def workdir(tmp: Path) -> Path:
    """A fresh working directory in which the docs' relative paths (``examples/...``) resolve
    and whatever a block writes (``results/``, ``generated/``) stays out of the tree."""
    (tmp / "examples").symlink_to(ROOT / "examples", target_is_directory=True)
    return tmp


def run_python(args: list[str], cwd: Path, stdin: str | None = None,
               timeout: float = 900.0) -> subprocess.CompletedProcess:  # fmt: skip
    """``python ARGS`` in a fresh process, as a user would start it (headless plots)."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, *args], cwd=cwd, input=stdin, capture_output=True,
                          text=True, timeout=timeout, env=env)  # fmt: skip
