# Primary config of `python -m evo_opt.run`. Groups: study (studies/*.yaml), sampler (samplers/*.yaml).
defaults:
  - study: pusht_m8
  - sampler: evo
  - _self_

runs_dir: runs
# Optuna storage URL; null = SQLite file in the run folder (rerun the same command to resume)
storage: null
study_name: ${study.name}-${sampler.name}
seed: 0
n_jobs: 1
# final 3 x 50 evaluation of the best schedule (and of the uncached policy) at the end
final_eval: true
progress: true

hydra:
  run:
    dir: ${runs_dir}/${study_name}/hydra
  output_subdir: null
  job:
    chdir: false
