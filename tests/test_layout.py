"""The layout follows the paper's pipeline: each stage imports only the stages before it.

Every import statement is read from the source (``ast``), including imports
inside functions, so a lazy import cannot hide a backward edge or a circle.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The stages in the paper's order; a module may import its own stage and earlier ones.
STAGES = (
    "toolbox.sos",  # the SOS engine, a library on its own
    "toolbox.version",
    "toolbox.errors",
    "toolbox.arguments",  # the public API's arguments checked against their annotations
    "toolbox.artefacts",
    "toolbox.progress",  # the progress lines: module loggers, handed to the entry points' log
    "toolbox.toolchain",  # the C compiler and its flags, for the simulator and the codegen
    "toolbox.model",  # (1)
    "toolbox.fuzzy",  # (2)-(3)
    "toolbox.augmented",  # (4)-(14), (19)
    "toolbox.synthesis",  # Theorem 3
    "toolbox.simulation",  # (36), Monte Carlo
    "toolbox.models",  # the catalogue of example plants
    "codegen",  # C deployment
    "toolbox.app",  # CLI, design files, reports
)
#: The package façade re-exports the API; ``python -m toolbox`` runs the CLI.
TOP = ("toolbox", "toolbox.__main__")


def _modules() -> dict[str, Path]:
    out = {}
    for base in ("toolbox", "codegen"):
        for p in (ROOT / base).rglob("*.py"):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every toolbox or codegen module ``name`` imports, at any depth of the file."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        found.update(t for t in targets if t in MODULES and t != name)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _stage(name: str) -> int | None:
    hits = [k for k, s in enumerate(STAGES) if name == s or name.startswith(s + ".")]
    return max(hits) if hits else None


def test_every_module_has_a_stage():
    lost = [m for m in MODULES if m not in TOP and _stage(m) is None]
    assert not lost, f"modules outside every stage: {lost}"


@pytest.mark.parametrize("name", sorted(m for m in MODULES if m not in TOP))
def test_no_stage_imports_a_later_one(name):
    later = sorted(d for d in GRAPH[name] if d in TOP or _stage(d) > _stage(name))
    assert not later, f"{name} (stage {STAGES[_stage(name)]}) imports later stages: {later}"


def test_sos_imports_nothing_else_of_the_toolbox():
    outside = {
        (m, d) for m, deps in GRAPH.items() if m.startswith("toolbox.sos")
        for d in deps if not d.startswith("toolbox.sos")
    }  # fmt: skip
    assert not outside, f"toolbox.sos imports the rest of the toolbox: {sorted(outside)}"


def test_no_import_circle():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(GRAPH[m]):
            if state.get(d) == 1:
                return [*stack[stack.index(d) :], d]
            if d not in state and (cycle := visit(d)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(GRAPH):
        if m not in state and (cycle := visit(m)):
            pytest.fail("import circle: " + " → ".join(cycle))


def test_the_checker_sees_a_lazy_backward_import(tmp_path):
    """The checker itself can fail: a function-level import of a later stage is found."""
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from toolbox.app.cli import main\n    return main\n")
    MODULES_BAK = dict(MODULES)
    try:
        MODULES["toolbox.fuzzy.fake"] = src
        deps = _imports("toolbox.fuzzy.fake", src)
    finally:
        MODULES.clear()
        MODULES.update(MODULES_BAK)
    assert "toolbox.app.cli" in deps
    assert _stage("toolbox.app.cli") > _stage("toolbox.fuzzy.fake")


@pytest.mark.parametrize(
    ("statement", "heavy"),
    [
        # a solver's child process imports the SOS engine alone (0.9 s, not 3.5 s)
        (
            "import toolbox.sos.lmi",
            (
                "control",
                "matplotlib",
                "scipy.stats",
                "toolbox.simulation",
                "toolbox.synthesis",
                "casadi",
            ),
        ),
        # the package itself defers python-control and the figures to their first use
        ("import toolbox", ("control", "matplotlib", "scipy.stats")),
    ],
)
def test_imports_stay_light(statement, heavy):
    import subprocess
    import sys

    probe = f"{statement}; import sys; print(','.join(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.strip()  # fmt: skip
    assert out == "", f"`{statement}` imports {out}"


def test_the_lazy_entry_points_resolve():
    import toolbox

    assert toolbox.design.__module__ == "toolbox.synthesis.design"
    assert toolbox.fuzzy_model.__name__ == "polynomial_fuzzy_model"
    assert {"design", "simulate", "sos"} <= set(dir(toolbox))
    with pytest.raises(AttributeError, match="no attribute 'desing'"):
        toolbox.desing  # noqa: B018


def _layout_rows() -> dict[str, str]:
    """docs/layout.md's table: the package (or base modules) cell → the modules cell."""
    rows = {}
    for line in (ROOT / "docs" / "layout.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and "`" in cells[1]:
            rows[cells[1]] = cells[3]
    return rows


def _items(cell: str) -> list[str]:
    """The first backticked name of each top-level item of a modules cell (items are split at
    commas outside parentheses)."""
    items, depth, start = [], 0, 0
    for k, ch in enumerate(cell + ","):
        depth += ch == "("
        depth -= ch == ")"
        if ch == "," and depth == 0:
            found = re.search(r"`([A-Za-z_][\w.]*)", cell[start:k])
            if found:
                items.append(found.group(1))
            start = k + 1
    return items


def test_the_layout_page_names_every_module_and_only_modules():
    """docs/layout.md lists each stage's modules: a module missing from it, or a listed one
    that is not in the tree, fails (the page once omitted scaling, mismatch, alternation and
    sos/interrupt)."""
    rows = _layout_rows()
    packages = {"toolbox.sos", "toolbox.model", "toolbox.fuzzy", "toolbox.augmented",
                "toolbox.synthesis", "toolbox.simulation", "toolbox.app", "codegen/"}  # fmt: skip
    problems = []
    for key, cell in rows.items():
        package = key.strip("`")
        if package not in packages:
            continue
        folder = ROOT / package.replace("toolbox.", "toolbox/").rstrip("/")
        tree = {p.stem for p in folder.glob("*.py") if p.stem != "__init__"}
        listed = set(_items(cell))
        problems += [f"{package}: {m} not on the page" for m in sorted(tree - listed)]
        problems += [f"{package}: {m} listed, not in the tree" for m in sorted(listed - tree)]
    top = {
        p.stem for p in (ROOT / "toolbox").glob("*.py") if p.stem not in ("__init__", "__main__")
    }
    base_key = next(key for key in rows if "toolbox.errors" in key)
    named = {n.removeprefix("toolbox.") for n in re.findall(r"`([\w.]+)`", base_key)}
    problems += [f"toolbox.{m} not on the page" for m in sorted(top - named)]
    problems += [f"toolbox.{m} listed, not in the tree" for m in sorted(named - top)]
    assert not problems, problems


@pytest.mark.parametrize(
    "package", ["model", "fuzzy", "augmented", "synthesis", "simulation", "app"]
)
def test_a_stage_package_lists_each_of_its_modules_once(package):
    """A stage's docstring lists its modules (synthesis once listed 8 of 17, and placed Design
    in the wrong one)."""
    folder = ROOT / "toolbox" / package
    doc = ast.get_docstring(ast.parse((folder / "__init__.py").read_text()))
    listed = re.findall(rf":mod:`~toolbox\.{package}\.(\w+)`", doc)
    tree = sorted(p.stem for p in folder.glob("*.py") if p.stem != "__init__")
    assert sorted(listed) == tree, (
        sorted(set(tree) - set(listed)),
        sorted(set(listed) - set(tree)),
    )


#: The longest a function of toolbox/ may be, docstring included: one that grows past it
#: holds more than one step of the procedure.
MAX_FUNCTION_LINES = 120


def test_no_function_of_the_toolbox_is_longer_than_the_limit():
    long = []
    for name, path in MODULES.items():
        if not name.startswith("toolbox"):
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                size = node.end_lineno - node.lineno + 1
                if size > MAX_FUNCTION_LINES:
                    long.append(f"{name}.{node.name}: {size} lines")
    assert not long, long


#: The architecture issue's target for the walk of the design parameters, and of the resolved
#: objects that carry them on, from the CLI to Step II (benchmarks/parameter_walk.py).
WALK_STAYS, WALK_CLIMBS = 15, 3


def test_the_design_parameters_walk_to_step2_in_few_stays_and_climbs():
    """``spfs design`` on a zoo plant, traced up to Step II: the parameters and the resolved
    design each make at most WALK_STAYS stays and WALK_CLIMBS climbs, and no room is left
    and entered again more than once (the parameters used to alternate between the design and
    the certificate's module 14 times)."""
    import sys

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from parameter_walk import PLANTS, trace_walk

    walks = trace_walk(PLANTS["pendulum"])
    assert set(walks) == {"DesignParameters", "ResolvedDesign"}
    for name, walk in walks.items():
        w = walk.to_dict()
        assert w["stays"] <= WALK_STAYS and w["climbs"] <= WALK_CLIMBS, (name, w)
        assert w["revisits"] <= 1, (name, w)
    # the walk reaches Step II through the resolved design: Steps I and II are on its path
    path = walks["ResolvedDesign"].to_dict()["path"]
    assert path[-1] == "toolbox.synthesis.step2_design" and "toolbox.synthesis.step1_design" in path
