"""``python -m twip``: the same as the ``twip`` command."""

import sys

from twip.cli import main

sys.exit(main())
