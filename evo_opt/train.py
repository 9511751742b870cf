"""``python -m evo_opt.train``: the command line of :mod:`evo_opt.sim.train` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.sim.train import main

if __name__ == "__main__":
    sys.exit(main())
