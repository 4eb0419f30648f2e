"""``python -m harness.cli``: the ``swarm`` command."""

import sys

from harness.cli.main import main

sys.exit(main())
