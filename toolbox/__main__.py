"""``python -m toolbox`` is the ``spfs`` command."""

import sys

from .cli import main

sys.exit(main())
