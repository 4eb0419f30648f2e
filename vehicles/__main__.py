"""``python -m vehicles``: one vehicle process."""

from contracts.lifecycle import exit_now
from vehicles.cli import main

exit_now(main())
