"""``python -m toolbox`` is the ``spfs`` command."""

import sys

from toolbox.app.cli import main

sys.exit(main())
