"""``python -m evo_opt.frontier``: the command line of :mod:`evo_opt.analysis.frontier` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.analysis.frontier import main
from evo_opt.search.runner import check_groups

if __name__ == "__main__":
    check_groups(sys.argv[1:])
    main()
