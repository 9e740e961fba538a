"""``python -m fabshell.cli``: the same as ``fabshell``."""

import sys

from . import main

sys.exit(main())
