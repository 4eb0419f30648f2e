import sys

from vehicles.cli import main

sys.exit(main())
