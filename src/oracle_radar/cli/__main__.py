"""``python -m oracle_radar.cli``: the ``oracle`` command."""

import sys

from oracle_radar.cli import main

sys.exit(main())
