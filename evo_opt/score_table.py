"""``python -m evo_opt.score_table``: the command line of :mod:`evo_opt.analysis.score_table` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.analysis.score_table import main

if __name__ == "__main__":
    sys.exit(main())
