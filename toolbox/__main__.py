"""``python -m toolbox`` is the ``spfs`` command."""

from toolbox.app.cli import run

if __name__ == "__main__":  # not when another process imports this module
    run()
