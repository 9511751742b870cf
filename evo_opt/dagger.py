"""``python -m evo_opt.dagger``: the command line of :mod:`evo_opt.sim.dagger` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.sim.dagger import main

if __name__ == "__main__":
    sys.exit(main())
