# @package _global_
# The paper's acceptance (Eqs. 8-9), that of every result recorded before 2026-12-24: a quick score >= q_base
# triggers one formal evaluation, accepted when formal >= q_base - study.delta_acc; one noise stream per batch.
study:
  protocol:
    noise: batch
acceptance:
  name: paper
