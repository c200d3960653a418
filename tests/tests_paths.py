"""Paths of the committed artefacts the tests read."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
AGV_DESIGN = ROOT / "examples" / "agv" / "design.json"
GENERATED = ROOT / "generated"
AGV_HINF_TOML = ROOT / "examples" / "agv" / "design_hinf.toml"
ZOO = ROOT / "examples" / "zoo"
