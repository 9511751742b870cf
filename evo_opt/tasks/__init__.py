"""Tasks: an environment factory plus the scoring protocol of its benchmark.

A task object has ``name``, ``obs_dim``, ``action_dim``, ``max_steps``, ``test_seed_start``,
``default_batch_size`` (envs the evaluator keeps; None: one per episode),
``make_env()`` (a gymnasium env), ``observe(obs) -> np.ndarray`` (the flat low-dim vector the
policy sees), ``episode_metrics(rewards, infos) -> (score, success)``, and for scripted experts
``progress(info)`` with ``success_progress`` (an expert episode succeeds once progress reaches it),
and ``copy_state(src_env, dst_env)`` (DAgger's takeovers: dst then steps like src).
"""

from __future__ import annotations

import importlib
import importlib.util

TASKS = {"pusht": "evo_opt.tasks.pusht:PushTTask", "lift": "evo_opt.tasks.robosuite_tasks:LiftTask",
         "can": "evo_opt.tasks.robosuite_tasks:CanTask", "square": "evo_opt.tasks.robosuite_tasks:SquareTask"}


# the optional module a task's simulator needs, and the extra that installs it
NEEDS = {"lift": ("robosuite", "robosuite"), "can": ("robosuite", "robosuite"), "square": ("robosuite", "robosuite")}


def get_task(name: str):
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known: {', '.join(sorted(TASKS))}")
    module_needed, extra = NEEDS.get(name, (None, None))
    if module_needed and importlib.util.find_spec(module_needed) is None:
        raise ValueError(f"task {name!r} needs {module_needed}, not installed here: pip install 'evo_opt[{extra}]'")
    module, cls = TASKS[name].split(":")
    return getattr(importlib.import_module(module), cls)()
