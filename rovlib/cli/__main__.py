"""``python -m rovlib.cli`` is the ``rovlib`` command, as ``python -m rovlib`` is."""

import sys

from rovlib.cli import main

sys.exit(main())
