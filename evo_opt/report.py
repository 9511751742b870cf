"""``python -m evo_opt.report``: the command line of :mod:`evo_opt.analysis.report` (the top of evo_opt holds the commands)."""

from evo_opt.analysis.report import main

if __name__ == "__main__":
    raise SystemExit(main())
