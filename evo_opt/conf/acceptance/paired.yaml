# @package _global_
# Paired, sequential acceptance (docs/search.md#paired-acceptance): every schedule is screened on paired quick episodes
# against full precision's on the same episodes, and the ones the screen passes are certified by an anytime-valid
# non-inferiority test on the formal seeds (evo_opt.common.paired). "accepted" then means: retained >= 1 - margin, with the
# stated confidence, across the whole study.
study:
  protocol:
    noise: episode  # each episode's noise from its own seed, so a schedule and full precision play the same episode
acceptance:
  name: paired
  # relative margin: the schedule must keep >= 1 - margin of full precision's mean score (0.03: keeps 97%)
  margin: 0.03
  # the certificate's confidence across the study: the chance that any decision of the study accepts a schedule
  # that keeps less is <= 1 - confidence (alpha spent over the decisions: alpha / (j (j + 1)) for the j-th)
  confidence: 0.9
  # paired episodes added per look (the formal seeds, in lockstep batches) and the most one decision may spend
  chunk: 25
  cap: 300
  # the screen on the quick seeds: up to screen_episodes in chunks of `chunk`; dropped as soon as its upper bound at
  # screen_confidence is below the margin; passed on to the certificate if its retained estimate then reaches 1 - margin
  screen_episodes: 50
  screen_confidence: 0.7
