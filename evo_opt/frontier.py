"""``python -m evo_opt.frontier [study=PRESET] [frontier.key=value ...]``: the FLOPs-score frontier of every method
(:mod:`evo_opt.analysis.frontier`), a ladder of searches from the most expensive budget down; rerun to go on."""

import shlex
import sys

import hydra
from omegaconf import DictConfig

from evo_opt.analysis.frontier import frontier
from evo_opt.search.runner import run_job
from evo_opt.search.settings import check_groups


@hydra.main(version_base=None, config_path="conf", config_name="frontier")
def main(cfg: DictConfig) -> None:
    command = "python -m evo_opt.frontier " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    run_job(lambda: frontier(cfg, command.strip()), cfg)


if __name__ == "__main__":
    check_groups(sys.argv[1:])
    main()
