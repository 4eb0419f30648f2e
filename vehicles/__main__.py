"""``python -m vehicles``: one vehicle process."""

import sys

from vehicles.cli import main

sys.exit(main())
