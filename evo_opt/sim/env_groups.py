"""Environments of one task hosted for the lockstep evaluator: in this process (:class:`EnvGroup`) or in a
worker process (:class:`WorkerEnvGroup`, requests and replies over a pipe), each env as a policy sees it
(``evo_opt.sim.tasks.wrappers.policy_env``)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from contextlib import contextmanager

import numpy as np
from gymnasium.wrappers import TimeLimit

from evo_opt.sim.tasks import get_task
from evo_opt.sim.tasks.wrappers import policy_env


class EnvGroup:
    """Environments of one task, stepped in this process, as a policy sees them (``policy_env``).

    ``reset({env index: seed}, (n_obs_steps, n_action_steps))`` starts episodes and returns their
    observation histories; ``run_chunk(chunks)`` executes, for each env index in ``chunks``, its
    action chunk until the episode ends, and returns per env ``(history, rewards, infos, done)``.
    ``inner`` wraps each per-step env (a GIF's frames, DAgger's takeovers); ``env_kwargs`` go to
    ``task.make_env``; ``max_episode_steps`` (at most the task's ``max_steps``) ends episodes earlier.
    """

    def __init__(self, task, n_envs: int, inner: Callable | None = None, env_kwargs: dict | None = None,
                 max_episode_steps: int | None = None):
        self.task = get_task(task) if isinstance(task, str) else task
        self.base = [self.task.make_env(**(env_kwargs or {})) for _ in range(n_envs)]
        if max_episode_steps is not None:
            self.base = [TimeLimit(env, max_episode_steps) for env in self.base]
        self.inner, self.envs, self.shape = inner, None, None
        self._result = None

    def reset(self, seeds: dict[int, int], shape: tuple[int, int]) -> dict[int, np.ndarray]:
        """Start an episode with reset seed ``seeds[i]`` on env ``i``; its observation history per env."""
        if shape != self.shape:  # the policy's n_obs_steps and n_action_steps
            self.envs, self.shape = [policy_env(env, *shape, inner=self.inner) for env in self.base], shape
        with ctrl_c_after_stepping():
            return {i: self.envs[i].reset(seed=int(seed))[0] for i, seed in seeds.items()}

    def run_chunk(self, chunks: dict[int, np.ndarray]) -> dict[int, tuple]:
        out = {}
        with ctrl_c_after_stepping():
            for i, actions in chunks.items():
                history, _, terminated, truncated, info = self.envs[i].step(actions)
                out[i] = (history, info["rewards"], info["infos"], terminated or truncated)
        return out

    # the same calls split in two, so that a worker process can step while the policy runs
    def send(self, chunks):
        self._result = self.run_chunk(chunks)

    def receive(self):
        result, self._result = self._result, None
        return result

    def close(self):
        for env in self.base:
            env.close()


@contextmanager
def ctrl_c_after_stepping():
    """Holds back SIGINT (Ctrl-C) while simulators step and delivers it when they are done: raised inside a physics
    engine's C callback (pymunk's collision handlers, through cffi) a KeyboardInterrupt is printed and swallowed, and
    the run would go on."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, None):
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            signal.raise_signal(signal.SIGINT)  # to the handler that was there: Python's raises KeyboardInterrupt here


def check_episode_steps(task, max_episode_steps: int | None) -> None:
    """ValueError (one line) unless ``max_episode_steps`` is None (the task's limit) or 1 to the task's ``max_steps``."""
    ok = max_episode_steps is None or (isinstance(max_episode_steps, int) and not isinstance(max_episode_steps, bool)
                                       and 1 <= max_episode_steps <= task.max_steps)
    if not ok:
        raise ValueError(f"max_episode_steps={max_episode_steps!r}: expected null or 1 to {task.name}'s {task.max_steps} steps")


def _env_worker(conn, task_name: str, n_envs: int, max_episode_steps: int | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it closes us
    group = EnvGroup(task_name, n_envs, max_episode_steps=max_episode_steps)
    while True:
        try:
            command, payload = conn.recv()
        except EOFError:  # the parent is gone
            group.close()
            return
        if command == "close":
            group.close()
            return
        conn.send(getattr(group, command)(*payload))


class WorkerEnvGroup:
    """An :class:`EnvGroup` living in a worker process (requests and replies over a pipe)."""

    def __init__(self, task_name: str, n_envs: int, context, max_episode_steps: int | None = None):
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_env_worker, args=(child, task_name, n_envs, max_episode_steps), daemon=True)
        self.process.start()
        child.close()

    def reset(self, seeds, shape):
        self.conn.send(("reset", (dict(seeds), shape)))
        return self.conn.recv()

    def send(self, chunks):
        self.conn.send(("run_chunk", (chunks,)))

    def receive(self):
        return self.conn.recv()

    def close(self):
        if self.process.is_alive():
            self.conn.send(("close", None))
            self.process.join(timeout=10)
