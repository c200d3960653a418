"""Progress lines: module loggers, handed to the entry point's ``log``; no stage carries one."""

from __future__ import annotations

import ast
import logging
from pathlib import Path

from toolbox.progress import progress_to, quiet, reports_progress

ROOT = Path(__file__).resolve().parents[1]
#: The functions a user calls with a ``log``: each runs inside progress_to(log).
ENTRY_POINTS = {
    ("toolbox/synthesis/design.py", "design"),
    ("toolbox/simulation/baseline.py", "design_baseline"),
    ("toolbox/simulation/monte_carlo.py", "simulate"),
    ("toolbox/app/model_report.py", "build_model_stage"),
    ("toolbox/app/pipeline.py", "simulate_and_write"),
    ("codegen/__init__.py", "generate"),
}
stage = logging.getLogger("toolbox.synthesis.some_stage")


def test_lines_reach_the_sink_of_the_outermost_entry_point():
    outer: list[str] = []
    inner: list[str] = []
    with progress_to(outer.append):
        stage.info("one")
        with progress_to(inner.append):  # a nested entry point: the outer sink stays
            stage.info("two")
        with quiet():
            stage.info("dropped")
        stage.info("three")
    stage.info("after")  # no entry point: nowhere
    assert outer == ["one", "two", "three"] and inner == []


def test_none_keeps_the_call_quiet_but_the_users_logging_still_sees_the_lines(caplog):
    lines: list[str] = []
    with caplog.at_level(logging.INFO, logger="toolbox"):
        with progress_to(None):
            stage.info("recorded")
            with progress_to(lines.append):  # a default print inside a quiet call stays quiet
                stage.info("still quiet")
    assert lines == [] and [r.getMessage() for r in caplog.records] == ["recorded", "still quiet"]


def test_an_entry_point_hands_its_stages_lines_to_its_log_and_restores_the_level():
    @reports_progress
    def entry(x: int, log=print) -> int:
        stage.info(f"x = {x}")
        return 2 * x

    lines: list[str] = []
    level = logging.getLogger("toolbox").level
    assert entry(3, log=lines.append) == 6 and lines == ["x = 3"]
    assert entry(4, log=None) == 8 and lines == ["x = 3"]
    assert logging.getLogger("toolbox").level == level


def _functions_with_a_log_parameter() -> set[tuple[str, str]]:
    found = set()
    for path in sorted((ROOT / "toolbox").rglob("*.py")) + sorted((ROOT / "codegen").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                names = [a.arg for a in node.args.args + node.args.kwonlyargs]
                if "log" in names:
                    found.add((str(path.relative_to(ROOT)), node.name))
    return found


def test_only_the_entry_points_take_a_log_and_each_reports_its_progress():
    """A stage logs to its module's logger; a ``log`` threaded through stages is the habit this
    replaces (it was threaded through 42 functions)."""
    assert _functions_with_a_log_parameter() == ENTRY_POINTS
    for path, name in ENTRY_POINTS:
        tree = ast.parse((ROOT / path).read_text())
        fn = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == name)
        decorators = [ast.unparse(d) for d in fn.decorator_list]
        assert "reports_progress" in decorators or any(
            "progress_to(log)" in ast.unparse(s) for s in ast.walk(fn) if isinstance(s, ast.With)
        ), f"{path}:{name} takes a log but does not hand it the lines"
