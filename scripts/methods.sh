#!/usr/bin/env bash
# The method comparison of docs/results_<task>.md for one policy at one M: final-protocol scores (3 x 50) of
# full precision, EfficientVLA, BAC, a searched schedule (EVO, when given) and DDIM at matched FLOPs,
# the schedule table, the single-unit stress test; then the paper's latency protocol for each method.
# Outputs in RESULTS/POLICY_mM_methods (RESULTS default runs/results). After a search, `python -m
# evo_opt.analysis.report --run runs/<study>` compares at that search's budget (scripts/robosuite_search.sh).
#   EVO=runs/pusht_m8-evo/best_schedule.json FULL=docs/results/pusht_full.json bash scripts/methods.sh pusht 8
# POLICY names a policy folder under checkpoints/. EVO: the searched schedule; FULL: the policy's own 3 x 50
# (python -m evo_opt.evaluate --out), used instead of evaluating it again if it matches.
# Env workers: WORKERS (default: report's, 0 for Push-T, 2 for robosuite, whose stepping dominates). Episodes per
# unit of the stress test: STRESS (default 10; 0 skips it: its schedules leave 23 of 24 units uncached, so
# on robosuite it costs about as much as 24 x STRESS uncached episodes).
set -euo pipefail
policy=${1:?policy}; m=${2:?M}
# then the wall clock of every method: batch 1, 10 warm-up + 50 timed calls x 3 fresh processes, one thread
python -m evo_opt.report --checkpoint "checkpoints/$policy" --m "$m" ${EVO:+--schedule "EVO=$EVO"} \
    ${FULL:+--full-result "$FULL"} ${WORKERS:+--workers "$WORKERS"} --stress-episodes "${STRESS:-10}" --time-latency \
    --out "${RESULTS:-runs/results}/${policy}_m${m}_methods"
