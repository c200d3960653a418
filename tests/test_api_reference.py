"""The API reference (docs/api, Sphinx with numpydoc) builds from the docstrings, warnings as errors."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _build(src: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(src), str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=900, check=False,
    )  # fmt: skip


def test_the_api_reference_builds_without_a_warning(tmp_path):
    src = tmp_path / "api"
    shutil.copytree(ROOT / "docs" / "api", src)  # autosummary writes its stubs beside the source
    res = _build(src, tmp_path / "html")
    assert res.returncode == 0, res.stderr[-4000:]
    page = (tmp_path / "html" / "generated" / "toolbox.synthesis.design.html").read_text()
    assert "Parameters" in page and "Returns" in page
    sos = (tmp_path / "html" / "generated" / "toolbox.sos.fallback.html").read_text()
    assert "Fallback" in sos and "verdict" in sos


def test_a_docstring_sphinx_cannot_read_fails_the_build(tmp_path):
    """The build can fail: an undefined substitution (``|u|`` outside a literal) is an error."""
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "badmod.py").write_text('def f(u):\n    """The size |u| of u."""\n')
    src = str(tmp_path / "src")
    (tmp_path / "src" / "conf.py").write_text(
        f"import sys\nsys.path.insert(0, {src!r})\nextensions = ['sphinx.ext.autodoc', 'numpydoc']\n"
    )
    (tmp_path / "src" / "index.rst").write_text(
        "Bad\n===\n\n.. automodule:: badmod\n   :members:\n"
    )
    res = _build(tmp_path / "src", tmp_path / "html")
    assert res.returncode != 0 and "Undefined substitution" in res.stderr, res.stderr
