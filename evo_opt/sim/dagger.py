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

import sys
import time

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from evo_opt.common.arguments import Parser, count, episodes, output_file_in_new_folder, positive_int, threads
from evo_opt.sim.demos import SEED_STRIDE, episode_seed, expert_for, save_demos
from evo_opt.common.workers import use_threads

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


def main(argv=None) -> int:
    ap = Parser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="checkpoints/pusht", help="policy folder that drives the episodes")
    ap.add_argument("--task", default=None, help="task (default: the checkpoint's, else pusht)")
    ap.add_argument("--episodes", type=episodes, default=150)
    ap.add_argument("--seed", type=count, default=7, help="master seed (reset seeds seed*100000 + i)")
    ap.add_argument("--label-every", type=positive_int, default=1, help="label every n-th action chunk")
    ap.add_argument("--label-steps", type=positive_int, default=20, help="expert steps per takeover")
    ap.add_argument("--batch-size", type=positive_int, default=None,
                    help="episodes in lockstep (part of the protocol: one noise stream per batch; default: the task's "
                         "evaluation batch, 10 for robosuite, else 20)")
    ap.add_argument("--out", type=output_file_in_new_folder, default="data/pusht_dagger.npz")
    ap.add_argument("--threads", type=threads, default="auto", help="torch threads (auto: the cores divided by the evo_opt processes running here)")
    args = ap.parse_args(argv)

    from evo_opt.policy.checkpoint import checkpoint_task, load_policy
    from evo_opt.sim.tasks import get_task

    use_threads(args.threads)
    try:
        policy = load_policy(args.checkpoint).eval()
        trained_on = checkpoint_task(args.checkpoint)
        if args.task and trained_on and args.task != trained_on:
            raise ValueError(f"{args.checkpoint} is a {trained_on} policy, not a {args.task} one")
        task = get_task(args.task or trained_on or "pusht")
        Expert = expert_for(task.name)  # fails here, before any episode, for a task without a scripted expert
        args.batch_size = args.batch_size or task.default_batch_size or 20
        if policy.config.obs_dim != task.obs_dim:
            raise ValueError(f"{args.checkpoint} takes {policy.config.obs_dim}-dim observations; {task.name} gives {task.obs_dim}")
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.time()
    takeovers, stats = [], []
    bar = tqdm(total=args.episodes, desc=f"{task.name} dagger", unit="episode", dynamic_ncols=True)
    for first in range(0, args.episodes, args.batch_size):
        batch_takeovers, batch_stats = run_batch(policy, task, Expert, args, first, min(args.batch_size, args.episodes - first))
        takeovers += batch_takeovers
        stats += batch_stats
        bar.update(len(batch_stats))
        bar.set_postfix(policy_score=f"{np.mean([s['score'] for s in stats]):.3f}", labels=len(takeovers))
    bar.close()
    meta = {
        "task": task.name,
        "command": "python -m evo_opt.dagger " + " ".join(sys.argv[1:] if argv is None else argv),
        "args": vars(args),
        "policy_mean_score": float(np.mean([s["score"] for s in stats])),
        "n_takeovers": len(takeovers),
        "n_transitions": int(sum(len(t["action"]) for t in takeovers)),
        "wall_s": round(time.time() - t0, 1),
        "episodes": stats,
    }
    out = save_demos(args.out, takeovers, meta)
    print(f"[{task.name} dagger] {args.episodes} policy episodes (mean score {meta['policy_mean_score']:.3f}), "
          f"{len(takeovers)} expert takeovers, {meta['n_transitions']} steps, {meta['wall_s']:.0f}s -> {out}")
    return 0
