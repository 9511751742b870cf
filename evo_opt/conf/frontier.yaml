# Primary config of `python -m evo_opt.frontier`: every option of `python -m evo_opt.run` (config.yaml),
# plus the ladder. The preset's refreshes_per_unit and max_evaluations are replaced by each rung's.
defaults:
  - config
  # the frontier decides its points by the paper's rule (its committed results); its cheapest points are certified
  # afterwards with `python -m evo_opt.certify --frontier <frontier.json>` (docs/frontier.md)
  - override acceptance: paper
  - _self_

frontier:
  # the methods to run: evo (the ladder of searches), efficientvla, bac, the uncached solvers in fewer steps
  # (ddim, dpm++2m, dpm++3m: DPM-Solver++ multistep of order 2 / 3, unipc: UniPC), evo_ddim (EVO on a DDIM lattice),
  # evo_auto (EVO with the lattice chosen per budget, below; not in the default list)
  methods: [efficientvla, bac, ddim, dpm++2m, dpm++3m, unipc, evo, evo_ddim]
  # budgets M (refreshes per unit on average, K = B * M), searched from the most expensive down
  rungs: [32, 24, 16, 12, 10, 8]
  # evaluated schedules per rung; the ladder stops at the first rung that reaches it without an accepted schedule
  cap: 150
  # how an accepted schedule is cut down to the next rung's K: thin (each unit keeps its share, evenly
  # spaced among its own steps) or prior (drop the most redundant positions by the study's prior)
  descent: thin
  # seeds of a rung from the schedule accepted above: its cut by `descent` (verified formally at once)
  # and descent_seeds - 1 random cuts of it, so the GA's first generation starts near it
  descent_seeds: 10
  # step counts of the uncached solvers ("fewer steps" methods), each clipping the clean-action estimate as the
  # policy's own sampler does
  ddim_steps: [32, 24, 16, 12, 10, 8, 6, 4, 3, 2]
  # EVO on a DDIM lattice: the policy sampled with DDIM at lattice_steps, searched at M in lattice_rungs
  # (K = B * M there costs about as much as DDIM with M steps)
  lattice_steps: 16
  # the lattice's solver (ddim, dpm++2m, dpm++3m, unipc, ddpm); the points' schedules carry it
  lattice_solver: ddim
  lattice_rungs: [12, 10, 8]
  # evo_auto: per budget (full precision's GFLOP / speedup, the smallest speed-up first) the solver, N and schedule
  # chosen together: the cheapest accepted uncached solver that fits, else each lattice whose uncached solver is accepted
  # (solvers at steps; evaluated as peer points where missing) and the policy's own, at the largest M that fits, ranked
  # by the best open-loop error of `screen` candidates on it, the best `lattices` of them searched (frontier.cap each)
  auto:
    speedups: [4, 8, 16, 32, 50]
    solvers: [ddim, dpm++2m, unipc]
    steps: [16, 8, 4]
    lattices: 2
    screen: 100
  # BAC's bubbling union on the most volatile units, as in the methods table
  bubble_units: 3
  # write frontier.json and the figure from the points already in the storage, evaluating nothing
  # (e.g. to look at a ladder while it runs)
  report_only: false
  # an earlier frontier.json of the same weights, task, protocol and delta_acc (e.g. the committed
  # docs/results/<policy>_frontier/frontier.json): its points, q_base and uncached final are taken over,
  # so the frontier goes on from another machine's results without evaluating them again
  resume_from: null
