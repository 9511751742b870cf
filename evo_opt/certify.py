"""``python -m evo_opt.certify``: the command line of :mod:`evo_opt.analysis.certify` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.analysis.certify import main

if __name__ == "__main__":
    sys.exit(main())
