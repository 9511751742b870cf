# Primary config of `python -m evo_opt.run`. Groups: study (studies/*.yaml), sampler (samplers/*.yaml),
# acceptance (conf/acceptance: paired, the default, or paper, the paper's protocol).
defaults:
  - study: pusht_m24
  - sampler: evo
  - acceptance: paired
  - override hydra/job_logging: stdout
  - _self_

runs_dir: runs
# Optuna storage URL; null = SQLite file in the run folder (rerun the same command to resume)
storage: null
study_name: ${study.name}-${sampler.name}
seed: 0
n_jobs: 1
# torch threads per process: a positive integer, or auto: the machine's cores divided by the evo_opt
# processes running on it (counted again after every trial), so workers sharing the cores never oversubscribe them
threads: auto
# final 3 x 50 evaluation of the best schedule (and of the uncached policy) at the end
final_eval: true
# the uncached policy's final evaluation, made before under the same protocol (python -m evo_opt.evaluate
# --out, e.g. docs/results/can_full.json), used instead of running it again; checked against the preset
full_result: null
progress: true
# open-loop pruning (docs/search.md): each schedule's open-loop error on a bank of uncached rollouts' observations
# first, and the rollouts of one whose error is above ratio x the worst of the `parents` best schedules' skipped;
# use it only where the error predicts the score (python -m evo_opt.openloop)
openloop:
  prune: false
  bank_episodes: 4
  parents: 10
  ratio: 1.5
  # multi-fidelity seeds (with or without prune): `screen` schedules drawn from the step spaces (half shared warps,
  # half shared step sets) ranked by their open-loop error on the bank, the `screen_keep` best enqueued before the
  # sampler's own (0: off)
  screen: 0
  screen_keep: 10
# allow a Diffusion Policy .ckpt (a pickle: loading it runs code from the file)
trust_pickle: false
# only create the study, q_base and the prior, then exit (run once before parallel workers)
init_only: false

hydra:
  run:
    dir: .  # Hydra writes nothing: the study's own files go to runs/<study>
  output_subdir: null
  job:
    chdir: false
