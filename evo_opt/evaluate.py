"""``python -m evo_opt.evaluate``: the command line of :mod:`evo_opt.sim.evaluate` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.sim.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
