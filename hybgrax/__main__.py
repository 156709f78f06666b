"""``python -m hybgrax ...`` is the ``hybgrax`` command."""

import sys

from hybgrax.cli import main

sys.exit(main())
