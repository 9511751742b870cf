"""Batched closed-loop evaluation: all live episodes advance in lockstep.

One batched ``predict_action`` per action chunk serves every live episode; each episode then
executes the chunk's ``n_action_steps`` actions until it terminates or reaches the task's step
limit (Diffusion Policy's ``MultiStepWrapper``, here Gymnasium wrappers: ``evo_opt.sim.tasks.wrappers``).
This is the one loop that plays a policy's episodes: evaluation, GIFs (:func:`record_gif`) and
DAgger's takeovers (``evo_opt.sim.dagger``) run on it, the latter two through a wrapper of each env. The result is one JSON-able dict in the style of
LeRobot's eval: per-episode records and aggregates.

With fewer environments than episodes (``batch_size``), an environment whose episode ends
starts the next seed at once, so long episodes do not hold up the rest (robosuite episodes run
from ~40 to 400 steps) and the policy keeps serving a full batch.

Determinism, two ways (``noise``): ``"episode"`` gives every episode its own ``torch.Generator``, seeded from
``noise_seed`` and its reset seed alone (:func:`episode_noise_seed`), so an episode is the same whatever the batch
size, chunking, workers or resume (bitwise at a given torch thread count: with several threads CPU kernels split a
batch by its size and round rows differently), and a schedule and full precision play the same episode (paired
evaluation, :mod:`evo_opt.common.paired`); ``"batch"`` (the paper's protocol, that of every result before 2026-12-24) draws the noise
of one evaluation from one generator seeded with ``noise_seed``, so an episode's noise depends on which other
episodes are live in its batch, and only the same seeds, batch size, workers and noise seed give the same scores.

    python -m evo_opt.evaluate --checkpoint checkpoints/pusht --episodes 50 --groups 3
    python -m evo_opt.evaluate --checkpoint checkpoints/pusht --schedule best.json --out eval.json
"""

from __future__ import annotations

import math
import statistics
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TypedDict

import numpy as np
import torch
from tqdm.auto import tqdm

from evo_opt.common.files import write_atomically
from evo_opt.policy.cache import apply_schedule, remove_schedule
from evo_opt.sim.env_groups import EnvGroup, WorkerEnvGroup, check_episode_steps
from evo_opt.sim.tasks import check_policy_fits, get_task


@dataclass
class Episode:
    seed: int
    score: float
    success: bool
    steps: int
    values: dict | None = None  # the task's own per-episode metrics where it has some (Block Push's p1, p2)

    def record(self) -> dict:
        """As results keep it (``values`` only where the task has some)."""
        return {k: v for k, v in asdict(self).items() if k != "values" or v is not None}


class _Evaluation(TypedDict):
    """What :func:`evaluate` returns, the record that ``evaluate --out`` files, studies' trials and frontiers hold as
    JSON (one shape in memory and on disk, LeRobot's evaluation JSON): the aggregates, then how it was played."""
    n_episodes: int
    n_groups: int
    mean_score: float
    success_rate: float
    group_mean_scores: list[float]
    group_success_rates: list[float]
    std_across_groups: float
    ci95: list[float] | None  # 95% interval of the mean over episodes (None for one episode)
    mean_steps: float
    wall_time_s: float
    task: str
    schedule_k: int | None  # None: the uncached policy
    schedule_signature: str | None
    schedule_lattice: str | None
    seed_start: int
    noise_seed: int
    noise: str
    batch_size: int
    workers: int
    max_episode_steps: int | None
    per_episode: list[dict]  # Episode's fields and its group


class Evaluation(_Evaluation, total=False):
    values: dict  # the mean of each of the task's per-episode metrics, where it has some (Block Push's p1, p2)


class LockstepEvaluator:
    """Keeps ``batch_size`` environments of ``task`` and runs episodes on them in lockstep.

    With ``workers`` > 0 the environments are split over that many worker processes and the
    evaluator pipelines: while one worker steps its environments through their action chunks,
    the policy predicts the next chunks of another worker's episodes. Memory stays bounded at
    ``batch_size`` environments whatever the number of episodes. ``inner`` and ``env_kwargs``: see
    :class:`EnvGroup` (in this process only); ``max_episode_steps`` (None: the task's ``max_steps``) ends
    episodes earlier.
    """

    def __init__(self, task, batch_size: int = 50, workers: int = 0, inner: Callable | None = None,
                 env_kwargs: dict | None = None, max_episode_steps: int | None = None):
        self.task = get_task(task) if isinstance(task, str) else task
        check_episode_steps(self.task, max_episode_steps)
        self.batch_size, self.max_episode_steps = batch_size, max_episode_steps
        self.workers = min(workers, batch_size)
        if self.workers and (inner or env_kwargs):
            raise ValueError("env wrappers and env options need the envs in this process (workers=0)")
        if self.workers:
            import multiprocessing

            context = multiprocessing.get_context("spawn")  # no forked copy of torch's thread pools
            sizes = [len(part) for part in np.array_split(np.arange(batch_size), self.workers)]
            self.groups = [WorkerEnvGroup(self.task.name, n, context, max_episode_steps) for n in sizes]
        else:
            self.groups = [EnvGroup(self.task, batch_size, inner, env_kwargs, max_episode_steps)]

    def close(self) -> None:
        for group in self.groups:
            group.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def run(self, policy, seeds, noise_seed: int = 0, progress: bool | None = None, desc: str = "episodes",
            noise: str = "batch") -> list[Episode]:
        """Play one episode per reset seed; the episodes come back in the order of ``seeds``.
        ``progress``: a bar of finished episodes (None: only on a terminal); ``noise``: see the module's docstring."""
        check_policy_fits(self.task, policy.config)
        check_noise(noise)
        seeds = [int(s) for s in seeds]
        generator = torch.Generator().manual_seed(noise_seed) if noise == "batch" else noise_seed
        queue = deque(enumerate(seeds))  # (position in seeds, seed)
        first = [queue.popleft() for _ in range(min(self.batch_size, len(seeds)))]
        finished: dict[int, Episode] = {}  # by position in seeds
        with tqdm(total=len(seeds), desc=desc, disable=None if progress is None else not progress, leave=False) as bar:
            shape = (policy.config.n_obs_steps, policy.config.n_action_steps)
            runs = [_GroupRun(group, [first[i] for i in part], shape, queue, self.task, finished)
                    for group, part in zip(self.groups, np.array_split(np.arange(len(first)), len(self.groups)))
                    if len(part)]
            for run in runs:
                run.send(policy, generator)
            while any(run.pending for run in runs):
                for run in runs:  # each group's envs step while the policy serves the next group
                    if run.pending:
                        bar.update(run.receive())
                        run.send(policy, generator)
        return [finished[i] for i in range(len(seeds))]


NOISE_KINDS = ("batch", "episode")


def check_noise(noise: str) -> None:
    if noise not in NOISE_KINDS:
        raise ValueError(f"noise={noise!r}: expected one of {', '.join(NOISE_KINDS)}")


def episode_noise_seed(noise_seed: int, seed: int) -> int:
    """The seed of one episode's diffusion noise: a function of the evaluation's noise seed and the episode's reset
    seed alone (NumPy's SeedSequence mixes the two, so nearby seeds give unrelated streams)."""
    return int(np.random.SeedSequence([noise_seed, seed]).generate_state(1, np.uint64)[0] >> np.uint64(1))


class _GroupRun:
    """The episodes running on one env group: observation histories and records per env.

    An env whose episode ends takes the next ``(position, seed)`` from the shared ``queue``;
    finished episodes go into ``finished`` by position. ``send``'s ``generator``: the evaluation's one generator,
    or its noise seed (an int) for one generator per episode.
    """

    def __init__(self, group, episodes: list[tuple[int, int]], shape: tuple[int, int], queue: deque, task, finished: dict):
        self.group, self.queue, self.task, self.finished = group, queue, task, finished
        self.shape = shape
        n = len(episodes)
        self.episodes = list(episodes)  # per env: (position, seed) of its current episode
        self.history = None
        self.rewards = [[] for _ in range(n)]
        self.infos = [[] for _ in range(n)]
        self.steps = np.zeros(n, dtype=int)
        self.live = np.zeros(n, dtype=bool)
        self.generators = [None] * n  # per env: its episode's own generator (per-episode noise)
        self.pending = False
        self._start(dict(enumerate(episodes)))

    def _start(self, episodes: dict[int, tuple[int, int]]) -> None:
        """Reset env ``i`` for ``episodes[i] = (position, seed)``."""
        first = self.group.reset({i: seed for i, (_, seed) in episodes.items()}, self.shape)
        for i, history in first.items():
            if self.history is None:
                self.history = np.zeros((len(self.episodes), *history.shape), dtype=history.dtype)  # (N, To, Do)
            self.history[i] = history
            self.episodes[i], self.rewards[i], self.infos[i], self.steps[i], self.live[i] = episodes[i], [], [], 0, True
            self.generators[i] = None

    def send(self, policy, generator) -> None:
        idx = np.flatnonzero(self.live)
        if not len(idx):
            return
        if isinstance(generator, int):  # per-episode noise: each live episode draws from its own generator
            for i in idx:
                if self.generators[i] is None:
                    self.generators[i] = torch.Generator().manual_seed(episode_noise_seed(generator, self.episodes[i][1]))
            generator = [self.generators[i] for i in idx]
            if len(idx) == 1:  # CPU kernels round a batch of one differently: a throwaway second row keeps it bitwise
                generator = [*generator, torch.Generator()]
        rows = np.resize(idx, len(generator)) if isinstance(generator, list) else idx
        actions = policy.predict_action({"obs": torch.from_numpy(self.history[rows])}, generator=generator)["action"].numpy()
        self.group.send({int(i): actions[row] for row, i in enumerate(idx)})
        self.pending = True

    def receive(self) -> int:
        """Record the executed chunks, start queued seeds on freed envs; returns how many episodes ended."""
        self.pending = False
        ended = []
        for i, (history, rewards, infos, done) in self.group.receive().items():
            self.history[i] = history
            self.rewards[i] += rewards
            self.infos[i] += infos
            self.steps[i] += len(rewards)
            if done:
                score, success = self.task.episode_metrics(self.rewards[i], self.infos[i])
                values = self.task.episode_values(self.infos[i]) if hasattr(self.task, "episode_values") else None
                position, seed = self.episodes[i]
                self.finished[position] = Episode(seed=seed, score=float(score), success=bool(success),
                                                  steps=int(self.steps[i]), values=values)
                self.live[i] = False
                ended.append(i)
        refill = {i: self.queue.popleft() for i in ended[: len(self.queue)]}
        if refill:
            self._start(refill)
        return len(ended)


def default_batch_size(task, n_episodes: int) -> int:
    """Envs to keep for ``n_episodes``: the task's default (robosuite: 10), else one per episode."""
    return min(n_episodes, task.default_batch_size or n_episodes)


def summarize(groups: list[list[Episode]], wall_time_s: float) -> dict:
    """Aggregates over all episodes plus mean ± std across seed groups and a 95% interval."""
    episodes = [e for g in groups for e in g]
    scores = np.array([e.score for e in episodes])
    group_means = [float(np.mean([e.score for e in g])) for g in groups]
    n = len(scores)
    half = 1.96 * float(scores.std(ddof=1)) / math.sqrt(n) if n > 1 else None  # one episode: no interval (strict JSON)
    return {
        "n_episodes": n,
        "n_groups": len(groups),
        "mean_score": float(scores.mean()),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "group_mean_scores": group_means,
        "group_success_rates": [float(np.mean([e.success for e in g])) for g in groups],
        "std_across_groups": float(statistics.stdev(group_means)) if len(groups) > 1 else 0.0,
        "ci95": None if half is None else [float(scores.mean()) - half, float(scores.mean()) + half],
        "mean_steps": float(np.mean([e.steps for e in episodes])),
        "wall_time_s": wall_time_s,
    }


def evaluate(policy, task, n_episodes: int = 50, n_groups: int = 1, seed_start: int | None = None,
             schedule=None, batch_size: int | None = None, noise_seed: int = 0, progress: bool | None = None,
             evaluator: LockstepEvaluator | None = None, workers: int = 0, desc: str = "episodes",
             done_groups: list[list[Episode]] = (), on_group=None, max_episode_steps: int | None = None,
             noise: str = "batch") -> Evaluation:
    """Evaluate ``policy`` (under ``schedule`` if given) on ``n_groups`` × ``n_episodes`` seeds.

    Group g uses reset seeds ``seed_start + g * n_episodes + i`` (default start: the task's test
    seeds) and noise seed ``noise_seed + g`` (``noise="episode"``: every episode its own, from ``noise_seed`` and its
    seed), so groups are independent: ``done_groups`` (the first groups' episodes, from an interrupted evaluation)
    are not played again, and ``on_group(episodes)`` is called as each further group ends. ``max_episode_steps``: see
    :class:`LockstepEvaluator` (``evaluator``'s own where one is given); ``noise``: see the module's docstring.
    """
    own_evaluator = evaluator is None
    if evaluator is None:
        task = get_task(task) if isinstance(task, str) else task
        evaluator = LockstepEvaluator(task, batch_size or default_batch_size(task, n_episodes), workers,
                                      max_episode_steps=max_episode_steps)
    seed_start = evaluator.task.test_seed_start if seed_start is None else seed_start
    if schedule is not None:
        apply_schedule(policy, schedule)
    start = time.perf_counter()
    groups = list(done_groups)
    try:
        for g in range(len(groups), n_groups):
            groups.append(evaluator.run(policy, range(seed_start + g * n_episodes, seed_start + (g + 1) * n_episodes),
                                        noise_seed=noise_seed + g if noise == "batch" else noise_seed, progress=progress, noise=noise,
                                        desc=desc if n_groups == 1 else f"{desc}, group {g + 1}/{n_groups}"))
            if on_group is not None:
                on_group(groups[-1])
    finally:
        if schedule is not None:
            remove_schedule(policy)
        if own_evaluator:
            evaluator.close()
    result = summarize(groups, time.perf_counter() - start)
    result.update(
        task=evaluator.task.name, schedule_k=None if schedule is None else schedule.k,
        schedule_signature=None if schedule is None else schedule.signature(),
        schedule_lattice=None if schedule is None else schedule.lattice_name(policy.config.num_inference_steps),
        seed_start=seed_start, noise_seed=noise_seed, noise=noise, batch_size=evaluator.batch_size, workers=evaluator.workers,
        max_episode_steps=evaluator.max_episode_steps,
        per_episode=[e.record() | {"group": g} for g, group in enumerate(groups) for e in group],
    )
    values = [e.values for group in groups for e in group if e.values is not None]
    if values:
        result["values"] = {key: float(np.mean([v[key] for v in values])) for key in values[0]}
    return result


def record_gif(policy, task, seeds, path, schedule=None, noise_seed: int = 0, size: int = 256) -> tuple[int, Path]:
    """Play ``seeds`` one after another on one env (as the evaluator does at batch 1) and write the
    rendered frames (the reset's, then one per step) as an animated GIF at the task's control rate.
    Returns the frame count and where the GIF went (``path``, or a fallback: evo_opt.common.files.write_atomically)."""
    from gymnasium.wrappers import RenderCollection
    from PIL import Image

    evaluator = LockstepEvaluator(task, 1, inner=lambda env: RenderCollection(env, pop_frames=True, reset_clean=False),
                                  env_kwargs={"render_mode": "rgb_array"})
    if schedule is not None:
        apply_schedule(policy, schedule)
    try:
        evaluator.run(policy, seeds, noise_seed=noise_seed, progress=False)
        frames = evaluator.groups[0].envs[0].render()
    finally:
        if schedule is not None:
            remove_schedule(policy)
        evaluator.close()
    images = [Image.fromarray(f).resize((size, size)) for f in frames]
    return len(images), write_atomically(path, lambda p: images[0].save(p, save_all=True, append_images=images[1:],
                                                                        duration=100, loop=0, optimize=True))
