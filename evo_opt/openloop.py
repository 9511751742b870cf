"""``python -m evo_opt.openloop``: the command line of :mod:`evo_opt.analysis.openloop` (the top of evo_opt holds the commands)."""

from evo_opt.analysis.openloop import main

if __name__ == "__main__":
    raise SystemExit(main())
