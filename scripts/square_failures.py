"""Where a Square policy fails: for each episode, how high it lifted the nut and how close (in the
table plane) it brought the nut's body to the square peg.

    python scripts/square_failures.py --checkpoint checkpoints/square --episodes 6

One env, batch 1, uncached, test seeds from 100000, generator seed = episode index (a look at
the failure modes, not the evaluation protocol: python -m evo_opt.evaluate is that).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from evo_opt.checkpoint import load_policy
from evo_opt.recording import play_episode
from evo_opt.tasks import get_task


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="checkpoints/square")
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy, task = load_policy(args.checkpoint), get_task("square")
    env = task.make_env()
    sim = env.env.sim
    nut, peg = env.env.obj_body_id[env.env.nuts[0].name], sim.model.body_name2id("peg1")
    for episode in range(args.episodes):
        play = play_episode(policy, task, env, task.test_seed_start + episode, torch.Generator().manual_seed(episode))
        next(play)  # the reset
        z0, lift, closest, success, n = sim.data.body_xpos[nut][2], 0.0, np.inf, False, 0
        for _, terminated in play:
            n += 1
            lift = max(lift, sim.data.body_xpos[nut][2] - z0)
            closest = min(closest, float(np.linalg.norm(sim.data.body_xpos[nut][:2] - sim.data.body_xpos[peg][:2])))
            success = bool(terminated)
        print(f"seed {task.test_seed_start + episode}: {'success' if success else 'failure'} after {n} steps, "
              f"nut lifted {lift * 100:.1f} cm at most, nut-peg distance {closest * 100:.1f} cm at least")
    env.close()


if __name__ == "__main__":
    main()
