"""``python -m evo_opt.latency``: the command line of :mod:`evo_opt.analysis.latency` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.analysis.latency import main

if __name__ == "__main__":
    sys.exit(main())
