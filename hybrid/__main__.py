"""``python -m hybrid`` runs the ``softdubins`` command line."""

import sys

from hybrid.cli import main

sys.exit(main())
