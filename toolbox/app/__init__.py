"""The application layer: the ``spfs`` command line, design files, reports.

Everything here reads or writes files; the stages below it do not need it.

- :mod:`~toolbox.app.cli`: ``spfs``.
- :mod:`~toolbox.app.config`: the design file (design.toml).
- :mod:`~toolbox.app.workflow`: the scenario of a design, reuse of a design.json.
- :mod:`~toolbox.app.pipeline`: simulate a design and write metrics and figures.
- :mod:`~toolbox.app.model_report`: model.json.
- :mod:`~toolbox.app.report`: report.md.
"""
