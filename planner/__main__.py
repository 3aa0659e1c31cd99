"""``python -m planner`` runs the ``stanceplan`` command line."""

import sys

from planner.cli import main

sys.exit(main())
