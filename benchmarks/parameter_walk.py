"""The walk of the design parameters from the CLI to Step II (the architecture issue's measure).

A design is run through ``spfs design`` (``toolbox.app.cli.main``) and stopped where Step II's
program is first built. Every toolbox function called on the way that receives the tracked
object as an argument is a step of its walk:

- ``DesignParameters`` (any instance: ``dataclasses.replace`` makes new ones), and
- the resolved objects that carry them on from where they are resolved:
  ``ResolvedDesign`` and its ``Posed`` (Steps I and II's data), walked as one.

Methods of the tracked class itself (its properties and accessors) are not steps: they are
the object answering, not a room it is carried into. The walk is read in the vocabulary of
the issue:

- a **stay** is a run of consecutive steps in one module (a *room*);
- a **climb** is a move to the next stay at a shallower call depth than the previous stay's
  last step: the object went back up the stack to a caller, which hands it on again;
- a **hand-back** (reported beside, stricter) is any move to the next stay after the previous
  stay's last step has returned, at whatever depth: a sibling call counts too;
- a **revisit** is a stay in a room already left.

Run ``python benchmarks/parameter_walk.py`` for the table, or ``--json`` for the record
(``benchmarks/results/parameter_walk.json``). ``tests/test_layout.py`` holds the walk to the
issue's targets.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The walks are taken on these designs (model, design file): a zoo plant (scaled, the fault
#: leak and the gains "auto") and the AGV's default (Kalman gains, matched compensation).
PLANTS = {
    "pendulum": ("examples/zoo/pendulum.py:make_system", "examples/zoo/pendulum.toml"),
    "agv": ("agv", "examples/agv/design.toml"),
}
#: Where Step II's program is built: the walk ends at the first call.
STEP2 = {
    ("toolbox.synthesis.step2", name) for name in ("build_step2", "solve_posed", "solve_step2")
}


class _ReachedStep2Error(Exception):
    """Raised by the tracer where Step II begins."""


@dataclass
class Walk:
    """The steps of one tracked type's walk and what they add up to."""

    name: str
    steps: list[tuple[str, str, int, int]] = field(default_factory=list)  # module, name, id, depth
    stays: list[str] = field(default_factory=list)
    climbs: int = 0
    hand_backs: int = 0
    revisits: int = 0

    def to_dict(self) -> dict:
        """The counts and the stays in order."""
        return {"stays": len(self.stays), "rooms": len(set(self.stays)), "climbs": self.climbs,
                "hand_backs": self.hand_backs, "revisits": self.revisits,
                "path": self.stays}  # fmt: skip


def _tracked(frame, kinds: dict[str, type | tuple[type, ...]]) -> list[str]:
    """The names of the tracked kinds among the frame's arguments (not their own methods)."""
    code = frame.f_code
    names = code.co_varnames[: code.co_argcount + code.co_kwonlyargcount]
    hits = []
    for label, cls in kinds.items():
        values = [frame.f_locals.get(n) for n in names]
        if not any(isinstance(v, cls) for v in values):
            continue
        if names and names[0] == "self" and isinstance(values[0], cls):
            continue  # the object's own method
        hits.append(label)
    return hits


def trace_walk(plant: tuple[str, str]) -> dict[str, Walk]:
    """Run ``spfs design`` on ``plant`` (model, design file) up to Step II and return the walks."""
    sys.path.insert(0, str(ROOT))
    from toolbox.app import cli
    from toolbox.synthesis.parameters import DesignParameters

    kinds: dict[str, type | tuple[type, ...]] = {"DesignParameters": DesignParameters}
    try:
        from toolbox.synthesis.resolve import Posed, ResolvedDesign
    except ImportError:  # a tree from before the resolved objects
        pass
    else:
        kinds["ResolvedDesign"] = (ResolvedDesign, Posed)
    walks = {k: Walk(k) for k in kinds}
    live: set[int] = set()  # frames on the stack that are steps

    def profile(frame, event, _arg):
        module = frame.f_globals.get("__name__", "")
        if event == "return":
            live.discard(id(frame))
            return
        if event != "call" or not module.startswith("toolbox"):
            return
        if (module, frame.f_code.co_name) in STEP2:
            raise _ReachedStep2Error
        for label in _tracked(frame, kinds):
            walks[label].steps.append((module, frame.f_code.co_name, id(frame), _depth(frame)))
            live.add(id(frame))
            _extend(walks[label], module, live)

    with tempfile.TemporaryDirectory() as tmp:
        argv = ["design", plant[0], "--config", str(ROOT / plant[1]), "--out",
                str(Path(tmp) / "design.json")]  # fmt: skip
        sys.setprofile(profile)
        try:
            cli.main(argv)
        except _ReachedStep2Error:
            pass
        finally:
            sys.setprofile(None)
    return walks


def _depth(frame) -> int:
    """The frame's depth on the stack."""
    depth = 0
    while frame is not None:
        depth, frame = depth + 1, frame.f_back
    return depth


def _extend(walk: Walk, module: str, live: set[int]) -> None:
    """Add the last step: a new stay when the room changes; a climb when it is shallower than
    the previous step, a hand-back when the previous step has returned."""
    if walk.stays and walk.stays[-1] == module:
        return
    if walk.stays:
        _m, _f, previous, depth = walk.steps[-2]
        walk.climbs += walk.steps[-1][3] < depth
        walk.hand_backs += previous not in live
        walk.revisits += module in walk.stays
    walk.stays.append(module)


def main(argv: list[str] | None = None) -> int:
    """Print the walks (or write their record with ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--json", action="store_true", help="write benchmarks/results/parameter_walk.json"
    )
    args = ap.parse_args(argv)
    record = {}
    for plant, files in PLANTS.items():
        walks = {k: w.to_dict() for k, w in trace_walk(files).items()}
        record[plant] = {"model": files[0], "design_file": files[1], "walks": walks}
        for name, w in walks.items():
            print(f"{plant}, {name}: {w['stays']} stays in {w['rooms']} rooms, {w['climbs']} "
                  f"climbs ({w['hand_backs']} hand-backs), {w['revisits']} revisits")  # fmt: skip
            print("   " + " → ".join(s.removeprefix("toolbox.") for s in w["path"]))
    if args.json:
        path = ROOT / "benchmarks" / "results" / "parameter_walk.json"
        path.write_text(json.dumps(record, indent=1, ensure_ascii=False) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
