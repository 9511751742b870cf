"""``python -m evo_opt.redundancy``: the command line of :mod:`evo_opt.search.redundancy` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.search.redundancy import main

if __name__ == "__main__":
    sys.exit(main())
