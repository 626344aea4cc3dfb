"""``python -m mjnav``: the ``mjnav`` command."""

import sys

from mjnav.cli import main

sys.exit(main())
