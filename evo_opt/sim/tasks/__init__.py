"""Tasks: an environment factory plus the scoring protocol of its benchmark, behind one protocol and one registry.

A new task is one module with a class that satisfies :class:`Task` and one entry in :data:`TASKS`.
The episode protocol a policy sees on top of ``make_env()`` (observation history, action chunks) is
the same for every task: :mod:`evo_opt.sim.tasks.wrappers`.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Protocol

import gymnasium as gym
import numpy as np


class Task(Protocol):
    name: str
    obs_dim: int  # the flat observation's size (an image task's: its keys packed, see wrappers.pack)
    obs_shapes: dict | None  # an image task's keys in order, (C, H, W) or (D,) (None: a low-dim vector)
    action_dim: int
    max_steps: int  # the TimeLimit of make_env's env
    test_seed_start: int  # the benchmark's test seeds start here (final evaluations)
    default_batch_size: int | None  # envs the evaluator keeps (None: one per episode)
    success_progress: float  # a scripted expert's episode succeeds once progress(info) reaches it

    def make_env(self, **kwargs) -> gym.Env:
        """A Gymnasium env with flat float32 ``(obs_dim,)`` observations (``observe``) and a TimeLimit of
        ``max_steps``; ``render_mode="rgb_array"`` for frames."""

    def observe(self, raw_obs) -> np.ndarray:
        """The flat observation of the bare env's (``env.unwrapped``) observation."""

    def episode_metrics(self, rewards: list[float], infos: list[dict]) -> tuple[float, bool]:
        """(score, success) of an episode from its per-step rewards and infos."""

    def progress(self, info: dict) -> float:
        """How far an episode is towards success (scripted experts)."""

    def copy_state(self, src: gym.Env, dst: gym.Env) -> None:
        """Put ``dst`` into ``src``'s state, so that it then steps like ``src`` (DAgger's takeovers)."""

    # optional: a multi-stage task's own metrics of an episode from its infos, e.g. Block Push's {"p1": 1.0, "p2": 0.0};
    # the evaluator records them per episode and their means as the result's "values"
    # def episode_values(self, infos: list[dict]) -> dict[str, float]: ...


# name -> (the Task class as "module:attribute", the optional module its simulator needs, or None);
# a task that needs a module is offered by the extra of the same name (pip install 'evo_opt[robosuite]')
TASKS = {"pusht": ("evo_opt.sim.tasks.pusht:PushTTask", None),
         "pusht_keypoints": ("evo_opt.sim.tasks.pusht_keypoints:PushTKeypointsTask", None),
         "pusht_image": ("evo_opt.sim.tasks.pusht:PushTImageTask", None),
         "lift": ("evo_opt.sim.tasks.robosuite_tasks:LiftTask", "robosuite"),
         "can": ("evo_opt.sim.tasks.robosuite_tasks:CanTask", "robosuite"),
         "square": ("evo_opt.sim.tasks.robosuite_tasks:SquareTask", "robosuite"),
         "lift_image": ("evo_opt.sim.tasks.robosuite_tasks:LiftImageTask", "robosuite"),
         "can_image": ("evo_opt.sim.tasks.robosuite_tasks:CanImageTask", "robosuite"),
         "square_image": ("evo_opt.sim.tasks.robosuite_tasks:SquareImageTask", "robosuite"),
         "blockpush": ("evo_opt.sim.tasks.blockpush:BlockPushTask", "mujoco"),
         "kitchen": ("evo_opt.sim.tasks.kitchen:KitchenTask", "gymnasium_robotics")}

# task name -> its scripted expert class (privileged state: an image task's is its low-dim task's), imported when asked
EXPERTS = {"pusht": "evo_opt.sim.tasks.pusht_expert:PushTExpert",
           "lift": "evo_opt.sim.tasks.robosuite_experts:LiftExpert",
           "can": "evo_opt.sim.tasks.robosuite_experts:CanExpert",
           "square": "evo_opt.sim.tasks.robosuite_experts:SquareExpert",
           "blockpush": "evo_opt.sim.tasks.blockpush_expert:BlockPushExpert",
           "kitchen": "evo_opt.sim.tasks.kitchen_expert:KitchenExpert"}


def get_task(name: str) -> Task:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known: {', '.join(sorted(TASKS))}")
    target, needs = TASKS[name]
    if needs and importlib.util.find_spec(needs) is None:
        raise ValueError(f"task {name!r} needs {needs}, not installed here: pip install 'evo_opt[{needs}]'")
    module, attribute = target.split(":")
    return getattr(importlib.import_module(module), attribute)()


def get_expert(name: str):
    """The scripted expert class of task ``name`` (``_image`` tasks: their low-dim task's)."""
    name = name.removesuffix("_image")
    if name not in EXPERTS:
        raise ValueError(f"no scripted expert for task {name!r}")
    get_task(name)  # an expert needs its task's simulator: told as get_task tells it
    module, attribute = EXPERTS[name].split(":")
    return getattr(importlib.import_module(module), attribute)


def check_policy_fits(task: Task, config) -> None:
    """ValueError (one line) when a policy (its ``PolicyConfig``) does not observe or act as ``task`` does, naming
    the tasks (of those that need no extra simulator) it would fit."""
    def shapes(t) -> list | None:  # a task's or policy's image keys in order (None: a low-dim vector)
        return None if getattr(t, "obs_shapes", None) is None else [(k, tuple(v)) for k, v in t.obs_shapes.items()]

    def observes(t) -> str:
        return f"{t.obs_dim} numbers" if shapes(t) is None else ", ".join(f"{k} {shape}" for k, shape in shapes(t))

    def same(t) -> bool:
        return shapes(t) == shapes(config) and (shapes(t) is not None or t.obs_dim == config.obs_dim) \
            and t.action_dim == config.action_dim

    if same(task):
        return
    fits = [n for n, (_, needs) in TASKS.items() if needs is None and n != task.name and same(get_task(n))]
    raise ValueError(f"the policy observes {observes(config)} and acts with {config.action_dim}; task {task.name!r} observes "
                     f"{observes(task)} and acts with {task.action_dim}" + (f" (task {', '.join(fits)} fits it)" if fits else ""))
