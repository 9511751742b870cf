"""States a policy visits, labelled by the scripted expert (DAgger, Ross et al. 2011).

    python -m evo_opt.dagger --checkpoint checkpoints/pusht --episodes 150 --seed 7 --out data/pusht_dagger.npz
    python -m evo_opt.dagger --checkpoint checkpoints/square --episodes 40 --label-every 2 --label-steps 30 --seed 7 --out data/square_dagger_s7.npz

Behaviour cloning drifts off the expert's path and then meets states no demonstration shows.
Here the policy (of any task with a scripted expert: Push-T, Lift, Can, Square) drives episodes
``i`` (reset seed ``seed * 100000 + i``) in lockstep batches, one batched call per action chunk
as in evaluation (noise seed: the batch's first reset seed); at every ``--label-every``-th action
chunk a second env is put into the same state (``task.copy_state``) and the expert takes over
there for ``--label-steps`` steps (expert rng ``[seed, i, chunk]``; ``expert.resume`` picks up the
episode: Push-T's first target continues from the policy's last one, a robosuite expert carries
on lifting if the gripper already holds the object). Each takeover is saved as one short episode
in ``evo_opt.sim.demos``' npz layout: the policy's previous observation and action, then the expert's
observations and actions. The policy's own rollout goes on unchanged, so the labelled states are
the ones it really reaches. The file depends only on the arguments.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from evo_opt.sim.demos import SEED_STRIDE, episode_seed

SHADOW_SEED_UNUSED = 0  # the shadow env's own reset state is overwritten by copy_state


def expert_takeover(shadow, expert, task, obs, last_action, steps: int):
    """The expert's next ``steps`` observations and actions from the shadow env's state."""
    expert.reset(shadow)
    expert.resume(shadow, last_action)
    obs_l, act_l = [], []
    for _ in range(steps):
        a = expert.act(shadow)
        obs_l.append(obs)
        act_l.append(np.asarray(a, dtype=np.float32))
        # the bare env: the shadow's time limit would count every takeover's steps
        raw, _, terminated, _, _ = shadow.unwrapped.step(a)
        obs = task.observe(raw)
        if terminated:
            break
    return obs_l, act_l


class ExpertTakeovers(gym.Wrapper):
    """Under the policy's action chunking, one env of a batch: before the first step of every
    ``label_every``-th chunk it puts ``shadow`` into this env's state and lets the expert take over
    there, appending the takeover to ``takeovers``; the env itself steps on unchanged."""

    def __init__(self, env, shadow, task, Expert, args, n_action_steps: int, takeovers: list):
        super().__init__(env)
        self.shadow, self.task, self.Expert, self.args = shadow, task, Expert, args
        self.n_action_steps, self.takeovers = n_action_steps, takeovers

    def reset(self, *, seed=None, options=None):
        self.obs, info = self.env.reset(seed=seed, options=options)
        self.seed, self.steps, self.prev = seed, 0, (None, None)  # prev: the last (obs, action)
        return self.obs, info

    def step(self, action):
        chunk, offset = divmod(self.steps, self.n_action_steps)
        if offset == 0 and chunk % self.args.label_every == 0:
            self.task.copy_state(self.env, self.shadow)
            expert = self.Expert(np.random.default_rng([self.args.seed, self.seed - self.args.seed * SEED_STRIDE, chunk]))
            prev_obs, prev_action = self.prev
            obs_l, act_l = expert_takeover(self.shadow, expert, self.task, self.obs, prev_action, self.args.label_steps)
            if prev_obs is not None:
                obs_l, act_l = [prev_obs] + obs_l, [prev_action] + act_l
            self.takeovers.append({"obs": np.stack(obs_l), "action": np.stack(act_l), "seed": self.seed})
        self.prev = (self.obs, action)
        self.obs, *rest = self.env.step(action)
        self.steps += 1
        return self.obs, *rest


def run_batch(policy, task, Expert, args, first: int, n: int):
    """Episodes ``first .. first + n - 1`` in lockstep on the evaluator's loop (one batched policy call
    per chunk; noise seed: the batch's first reset seed) and their expert takeovers; randomness from
    (seed, first) and (seed, i, chunk) only."""
    # imported here: dagger loads without torch, so the commands importing it start fast
    from evo_opt.sim.evaluate import LockstepEvaluator

    seeds = [episode_seed(args.seed, i) for i in range(first, first + n)]
    shadow = task.make_env()
    shadow.reset(seed=SHADOW_SEED_UNUSED)
    takeovers = []
    evaluator = LockstepEvaluator(task, n, inner=lambda env: ExpertTakeovers(
        env, shadow, task, Expert, args, policy.config.n_action_steps, takeovers))
    try:
        episodes = evaluator.run(policy, seeds, noise_seed=seeds[0], progress=False)
    finally:
        evaluator.close()
        shadow.close()
    return takeovers, [{"seed": e.seed, "score": e.score, "steps": e.steps} for e in episodes]
