"""``python -m evo_opt.run [study=PRESET] [key=value ...]``: one cache-schedule search as an Optuna study
(:mod:`evo_opt.search.runner`); rerun the same command to resume it, or start it on more machines as workers."""

import sys

import hydra
from omegaconf import DictConfig

from evo_opt.search.runner import run_job, search
from evo_opt.search.settings import check_groups


@hydra.main(version_base=None, config_path="conf", config_name="config")
def main(cfg: DictConfig) -> None:
    def job():
        search(cfg)
        if cfg.init_only:  # the hint belongs to the command line (the frontier screens lattices with init_only too)
            print("start workers with the same command and init_only=false")

    run_job(job, cfg)


if __name__ == "__main__":
    check_groups(sys.argv[1:])
    main()
