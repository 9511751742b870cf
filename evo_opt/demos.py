"""``python -m evo_opt.demos``: the command line of :mod:`evo_opt.sim.demos` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.sim.demos import main

if __name__ == "__main__":
    sys.exit(main())
