"""The code base is ruff clean (configuration in pyproject.toml)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff is installed by the test extra")
def test_ruff_clean():
    res = subprocess.run(["ruff", "check", str(ROOT)], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stdout + res.stderr
