"""``python -m toolbox`` is the ``spfs`` command."""

import sys

from toolbox.app.cli import main

if __name__ == "__main__":  # not when a spawned solver process imports this module
    sys.exit(main())
