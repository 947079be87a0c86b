"""``python -m coarseframe`` runs the command line."""

import sys

from coarseframe.cli import main

sys.exit(main())
