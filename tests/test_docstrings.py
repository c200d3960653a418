"""Every public function and method has numpydoc sections that match its signature.

In python-control's way (its ``test_docstrings``): the parameters in a ``Parameters``
section are the signature's, each documented, none that is not there; a function that
returns a value has a ``Returns`` (or ``Yields``) section. Public means a name without a
leading underscore, in a module without one, in ``toolbox/`` and ``codegen/``; properties
need a docstring only.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_HEADER = re.compile(r"^\s*(\w[\w ]*)\n\s*-{3,}\s*$", re.M)
_SECTION = r"{}\n\s*-{{3,}}\n(.*?)(?=\n\s*\n\s*\w[\w ]*\n\s*-{{3,}}|\Z)"


def _modules() -> list[Path]:
    files = sorted((ROOT / "toolbox").rglob("*.py")) + sorted((ROOT / "codegen").rglob("*.py"))
    return [
        p
        for p in files
        if not any(part.startswith("_") and part != "__init__.py" for part in p.parts)
    ]


def _public_functions(path: Path):
    """``(qualified name, node, is method)`` of every public function and method."""

    def visit(body, owner):
        for node in body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                yield from visit(node.body, node.name)
            elif isinstance(
                node, ast.FunctionDef | ast.AsyncFunctionDef
            ) and not node.name.startswith("_"):
                yield (f"{owner}.{node.name}" if owner else node.name), node, owner is not None

    yield from visit(ast.parse(path.read_text()).body, None)


def _decorators(node) -> set[str]:
    return {ast.unparse(d) for d in node.decorator_list}


def _documented(doc: str, section: str = "Parameters") -> list[str]:
    """The names a section documents (``a, b : type`` documents a and b)."""
    m = re.search(_SECTION.format(section), doc, re.S)
    if not m:
        return []
    names = []
    for line in m.group(1).splitlines():
        if line.strip() and not line.startswith((" ", "\t")):
            head = line.split(" : ")[0]
            names += [n.strip().lstrip("*") for n in head.split(",")]
    return names


def _problems(node, method: bool) -> list[str]:
    doc = ast.get_docstring(node) or ""
    if not doc:
        return ["no docstring"]
    decorators = _decorators(node)
    if decorators & {"property", "functools.cached_property", "cached_property"} or any(
        d.endswith(".setter") for d in decorators
    ):
        return []
    args = node.args
    names = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs]
    if method and names and names[0] in ("self", "cls"):
        names = names[1:]
    names += [a.arg for a in (args.vararg, args.kwarg) if a is not None]
    documented = _documented(doc)
    out = []
    missing = [n for n in names if n not in documented]
    if missing:
        out.append(f"parameters not documented: {', '.join(missing)}")
    stale = [n for n in documented if n not in names]
    if stale:
        out.append(f"documented but not parameters: {', '.join(stale)}")
    returns = node.returns is not None and ast.unparse(node.returns) != "None"
    if returns and not {"Returns", "Yields"} & set(_HEADER.findall(doc)):
        out.append("no Returns section")
    return out


def _all_problems() -> dict[str, list[str]]:
    found = {}
    for path in _modules():
        for name, node, method in _public_functions(path):
            problems = _problems(node, method)
            if problems:
                found[f"{path.relative_to(ROOT)}:{name}"] = problems
    return found


def test_every_public_function_has_numpydoc_sections_matching_its_signature():
    problems = _all_problems()
    assert not problems, "\n".join(f"{k}: {'; '.join(v)}" for k, v in sorted(problems.items()))


def test_the_check_sees_what_it_should():
    """The check itself can fail: an undocumented parameter, a stale one and a missing Returns."""
    src = '''
def f(a, b, *args, c=1, **kw) -> int:
    """Summary.

    Parameters
    ----------
    a, z : int
        One.
    *args
        More.
    """
'''
    node = ast.parse(src).body[0]
    assert _problems(node, method=False) == [
        "parameters not documented: b, c, kw",
        "documented but not parameters: z",
        "no Returns section",
    ]


@pytest.mark.parametrize("path", _modules()[:1])
def test_modules_are_found(path):
    assert path.exists() and len(_modules()) > 50
