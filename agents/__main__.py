import sys

from agents.companion.cli import main

sys.exit(main())
