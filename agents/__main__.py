from agents.companion.cli import main
from contracts.lifecycle import exit_now

exit_now(main())
