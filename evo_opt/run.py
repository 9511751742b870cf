"""``python -m evo_opt.run``: the command line of :mod:`evo_opt.search.runner` (the top of evo_opt holds the commands)."""

import sys

from evo_opt.search.runner import check_groups, main

if __name__ == "__main__":
    check_groups(sys.argv[1:])
    main()
