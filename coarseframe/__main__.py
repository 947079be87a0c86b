"""``python -m coarseframe`` runs the command line."""

import sys

from coarseframe.cli import main

if __name__ == "__main__":  # not in a worker process that re-imports it (spawn: Dask)
    sys.exit(main())
