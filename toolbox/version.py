"""The toolbox version, recorded in every artefact."""

__version__ = "0.1.0"
