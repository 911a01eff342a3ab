"""``python -m rovlib`` is the ``rovlib`` command."""

import sys

from rovlib.cli import main

sys.exit(main())
