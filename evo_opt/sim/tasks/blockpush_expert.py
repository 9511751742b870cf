"""A scripted Block Push expert on privileged state: the blocks one after another, each pushed into its target.

Multimodal as the original demonstrations: which block goes first is drawn per episode, and each block's target is
the assignment of least total distance (or, with probability ``swap``, the other one). Pushing a block is a function
of the state alone (no push/stage mode to remember, so a policy seeing the state can tell what the expert does): from
behind the block, within its width, the effector heads for a point ahead of the block's centre on the line from it to
its target (so a block that drifts off the line is steered back); from anywhere else it goes round the block to the
staging point behind it. Once a block is in, it backs off before turning to the next.
"""

from __future__ import annotations

import numpy as np

from evo_opt.sim.tasks.blockpush import HALF, MAX_STEP

RADIUS = 0.015  # the effector's
CONTACT = HALF + RADIUS  # effector centre to block centre when touching a face head-on
PUSH_STEP = 0.02  # m per step while pushing: slower than MAX_STEP, so the block keeps up
STEER = 0.8  # the push's correction across the line, per metre the effector is off it
BEHIND = HALF  # |offset across the line| within which the effector counts as behind the block
DONE = 0.015  # a block this close to its target's centre is in (well inside the 5 cm tolerance)


class BlockPushExpert:
    """``reset(env)`` after ``env.reset(...)``, then ``act(env)`` each step (the effector target's next position)."""

    def __init__(self, rng: np.random.Generator | None = None, noise: float = 1.0, swap: float = 0.25):
        self.rng = rng if rng is not None else np.random.default_rng()
        self.noise, self.swap = float(noise), float(swap)

    def reset(self, env) -> None:
        u = env.unwrapped
        blocks, targets = u.blocks(), u.targets()
        straight = np.linalg.norm(blocks - targets, axis=1).sum()
        crossed = np.linalg.norm(blocks - targets[::-1], axis=1).sum()
        goals = [0, 1] if straight <= crossed else [1, 0]
        if self.noise and self.rng.random() < self.swap:
            goals = goals[::-1]
        first = int(self.rng.integers(2)) if self.noise else 0
        self.plan = [(first, goals[first]), (1 - first, goals[1 - first])]
        self.backoff = 0

    def act(self, env) -> np.ndarray:
        u = env.unwrapped
        effector = u.effector_target.copy()
        while self.plan and np.linalg.norm(u.blocks()[self.plan[0][0]] - u.targets()[self.plan[0][1]]) < DONE:
            self.plan.pop(0)
            self.backoff = 4
        return (effector + self._displacement(u, effector)).astype(np.float32)

    def _displacement(self, u, effector) -> np.ndarray:
        if not self.plan:
            return np.zeros(2)
        block, goal = u.blocks()[self.plan[0][0]], u.targets()[self.plan[0][1]]
        line = (goal - block) / max(np.linalg.norm(goal - block), 1e-9)
        if self.backoff:  # away from the block just placed, so as not to drag it along
            self.backoff -= 1
            return _toward(effector, effector - line * MAX_STEP, MAX_STEP)
        offset = effector - block
        along, across = float(offset @ line), float(offset @ _perp(line))
        if -CONTACT - 0.03 < along < -RADIUS and abs(across) < BEHIND:
            return _toward(effector, effector + line * PUSH_STEP - _perp(line) * across * STEER, MAX_STEP)
        return _toward(effector, _staging(block, line, along, across), MAX_STEP)


def _staging(block, line, along: float, across: float) -> np.ndarray:
    """The next waypoint to the staging point behind ``block`` that keeps clear of it: from behind its back,
    straight there; from beside or ahead, out to the side first, then behind it on that side."""
    back, clear = CONTACT + 0.01, CONTACT * 1.8
    if along <= -back + 0.005:
        return block - line * back
    side = _perp(line) * (1.0 if across >= 0 else -1.0)
    if abs(across) < clear - 0.005:
        return block + side * clear + line * along
    return block + side * clear - line * back


def _toward(effector, point, speed: float) -> np.ndarray:
    step = np.asarray(point) - effector
    norm = np.linalg.norm(step)
    return (step if norm <= speed else step * (speed / norm)).astype(np.float32)


def _perp(v) -> np.ndarray:
    return np.array([-v[1], v[0]])
