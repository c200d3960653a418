"""Sphinx configuration of the API reference, built from the docstrings (numpydoc).

    python -m sphinx -W --keep-going -b html docs/api build/api

``tests/test_api_reference.py`` builds it with warnings as errors.
"""

project = "spfs-toolbox"
author = "the spfs-toolbox authors"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary", "numpydoc"]
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "none"  # the numpydoc sections give the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
templates_path = []
exclude_patterns = ["_build"]
html_theme = "alabaster"
# a module's page documents what the module defines, not what it imports (``__all__`` of
# the package re-exports would describe each class twice)
autodoc_default_options["ignore-module-all"] = True


def _skip_type_aliases(app, what, name, obj, skip, options):
    """Type aliases (``Poly = dict[...]``) are documented by their ``#:`` comments in the
    source; autodoc cannot format a generic alias as a class."""
    import types
    import typing

    if isinstance(obj, types.GenericAlias | typing._GenericAlias):
        return True
    return None


def setup(app):
    app.connect("autodoc-skip-member", _skip_type_aliases)
