"""Where a Square policy fails: for each episode, how high it lifted the nut and how close (in the
table plane) it brought the nut's body to the square peg.

    python scripts/square_failures.py --checkpoint checkpoints/square --episodes 6

One env, batch 1, uncached, test seeds from 100000, generator seed = episode index (a look at
the failure modes, not the evaluation protocol: python -m evo_opt.evaluate is that).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

from evo_opt.policy.checkpoint import load_policy
from evo_opt.sim.evaluate import LockstepEvaluator


class NutProbe(gym.Wrapper):
    """After every step: how high the nut is above its start, and how far (in the table plane) from the peg."""

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        e = self.env.unwrapped.env
        self.nut, self.peg = e.obj_body_id[e.nuts[0].name], e.sim.model.body_name2id("peg1")
        self.z0, self.lift, self.closest = e.sim.data.body_xpos[self.nut][2], 0.0, np.inf
        return out

    def step(self, action):
        out = self.env.step(action)
        xpos = self.env.unwrapped.env.sim.data.body_xpos
        self.lift = max(self.lift, xpos[self.nut][2] - self.z0)
        self.closest = min(self.closest, float(np.linalg.norm(xpos[self.nut][:2] - xpos[self.peg][:2])))
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="checkpoints/square")
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.checkpoint)
    probes = []
    evaluator = LockstepEvaluator("square", 1, inner=lambda env: probes.append(NutProbe(env)) or probes[-1])
    for episode in range(args.episodes):
        seed = evaluator.task.test_seed_start + episode
        e = evaluator.run(policy, [seed], noise_seed=episode, progress=False)[0]
        probe = probes[-1]
        print(f"seed {seed}: {'success' if e.success else 'failure'} after {e.steps} steps, "
              f"nut lifted {probe.lift * 100:.1f} cm at most, nut-peg distance {probe.closest * 100:.1f} cm at least")
    evaluator.close()


if __name__ == "__main__":
    main()
