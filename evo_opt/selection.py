"""``python -m evo_opt.selection``: the command line of :mod:`evo_opt.analysis.selection` (the top of evo_opt holds the commands)."""

from evo_opt.analysis.selection import main

if __name__ == "__main__":
    raise SystemExit(main())
