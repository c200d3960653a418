"""The code base is ruff clean and ruff formatted (configuration in pyproject.toml).

ruff is a dependency of the test extra, so these run wherever the tests run. A statement kept
as written (a matrix laid out by rows, a message split where it reads best) carries
``# fmt: skip``, which the formatter honours.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", *args, str(ROOT)], capture_output=True,
                          text=True, check=False, cwd=ROOT)  # fmt: skip


def test_ruff_clean():
    res = _ruff("check")
    assert res.returncode == 0, res.stdout + res.stderr


def test_ruff_formatted():
    """``ruff format --check``: a file the formatter would change fails, naming it."""
    res = _ruff("format", "--check")
    assert res.returncode == 0, res.stdout + res.stderr
