"""Every Python block of README.md and docs/*.md runs as a plain script and prints what it says.

Each block is saved as a file and run with ``python file.py`` in a fresh process, from a fresh
working directory, with no ``if __name__ == "__main__":`` guard: the way a user copies it. The
quick tour once made its first solve die with BrokenPipeError there (the solver's child
re-imported the script), while a test that ran it inside pytest passed.
"""

from __future__ import annotations

import json
import shutil

import pytest
from docs_blocks import all_blocks, blocks, matches, missing, run_python, workdir

BLOCKS = all_blocks()
HAS_GCC = shutil.which("gcc") is not None

#: A check appended to the README's tour (after it, so the block itself runs as it stands).
_TOUR_TRAILER = """
import json as _json
print("round trip:", _json.dumps(d2.to_dict(), sort_keys=True) == _json.dumps(d.to_dict(), sort_keys=True))
print("frozen loop:", frozen.A.shape)
print("vertex LMIs hold:", d.step2.summary["vertex_lmis"]["holds"])
"""


def test_the_docs_have_python_blocks_and_each_promises_its_output():
    """The README's tour, the SOS example and the user guide's three blocks are found, and each
    says what it prints (a block that promised nothing would be checked for its exit code only)."""
    names = [b.name for b in BLOCKS]
    assert any(n.startswith("README.md") for n in names), names
    assert len(BLOCKS) >= 5, names
    assert all(b.promised for b in BLOCKS), [b.name for b in BLOCKS if not b.promised]


def test_a_promised_line_matches_to_the_digits_it_shows():
    assert matches("ρ = 558.3, holds: True", "ρ = 558.33, holds: True")
    assert not matches("ρ = 558.3, holds: True", "ρ = 558.36, holds: True")
    assert not matches("ρ = 558.3, holds: True", "ρ = 558.3, holds: False")
    assert matches("error 1.2e-16, solved in ... s", "error 1.24e-16, solved in 0.31 s")
    assert not matches("error 1.2e-16", "error 1.3e-16")
    assert matches("error 0.0e+00", "error 0.0e+00")
    assert not matches("error 0.0e+00", "error 4.9e-17")  # a zero shown is exactly zero
    assert missing(("a 1", "b 2"), "log\na 1\nlog\nb 2\n") == []
    assert missing(("b 2", "a 1"), "a 1\nb 2\n") == ["a 1"]  # in order


@pytest.mark.parametrize("block", BLOCKS, ids=[b.name for b in BLOCKS])
def test_a_docs_block_runs_as_a_plain_script(block, tmp_path):
    if "codegen" in block.code and not HAS_GCC:
        pytest.skip("gcc is not installed")
    cwd = workdir(tmp_path)
    is_tour = block.doc.name == "README.md"
    script = cwd / "block.py"
    script.write_text(block.code + (_TOUR_TRAILER if is_tour else ""))
    done = run_python([script.name], cwd)
    assert done.returncode == 0, f"{block.name} exited {done.returncode}:\n{done.stderr[-3000:]}"
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    lost = missing(block.promised, done.stdout)
    assert not lost, f"{block.name} did not print {lost}; it printed:\n{done.stdout[-3000:]}"
    if is_tour:
        assert "round trip: True" in done.stdout and "frozen loop: (30, 30)" in done.stdout
        assert "vertex LMIs hold: True" in done.stdout
        written = {p.relative_to(cwd).as_posix() for p in (cwd / "results").rglob("*")
                   if p.is_file()}  # fmt: skip
        expected = {
            "results/metrics.json",
            "results/design.json",
            *(f"results/c/agv_ftc{s}" for s in (".h", ".c", "_kernels.h", "_kernels.c")),
        }
        assert {w for w in written if not w.startswith("results/figures/")} == expected
        assert json.loads((cwd / "results" / "design.json").read_text())["rho"] > 0


def test_the_readme_tour_is_the_first_block_of_the_quick_tour():
    """The entry-point tests run this block: it must be the quick tour itself."""
    from docs_blocks import ROOT

    tour = blocks(ROOT / "README.md")[0]
    text = (ROOT / "README.md").read_text()
    assert text.index("## Quick tour") < text.index(tour.code.splitlines()[0])
    assert "toolbox.design(" in tour.code and "codegen.generate(" in tour.code
