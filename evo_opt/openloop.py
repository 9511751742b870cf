"""Open-loop fidelity of a cache schedule: how far its action chunks fall from the uncached policy's on a bank of
observations from uncached rollouts, under the same noise. It costs a few batched denoising calls and no simulator.

The bank holds the observation histories of every action query of ``n_episodes`` uncached rollouts (the policy's
own inputs, in environment units). A schedule's open-loop error is the mean squared difference of its predicted
action sequences (``action_pred``, in the policy's normalized [-1, 1] action space) from the uncached policy's on the
bank, both sampled from the same noise (``noise_seed``).

Does it predict the closed-loop score? ``python -m evo_opt.openloop`` measures it: for schedules drawn as a search
draws them at one budget (uniformly random, guided by the redundancy prior as the GA's generation 0, and step-aligned:
every unit refreshing at the same random steps), the open-loop error and the quick-protocol score (20 episodes
from seed 300000, noise seed 0), and their Spearman correlation, overall and per kind:

    python -m evo_opt.openloop --checkpoint checkpoints/pusht_v --m 8 --schedules 210 --json docs/results/pusht_v_openloop.json

Example:
    >>> from evo_opt.policy import DiffusionPolicy, PolicyConfig
    >>> from evo_opt.schedule import Schedule
    >>> policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=32, num_inference_steps=10)).eval()
    >>> bank = ObservationBank(torch.randn(4, 2, 18, generator=torch.Generator().manual_seed(0)))
    >>> bank.error(policy, Schedule.full(2, 10)) < 1e-12  # the full schedule is the uncached policy
    True
    >>> bank.error(policy, Schedule.uniform(2, 10, 2)) > 0
    True
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from evo_opt.cache import apply_schedule
from evo_opt.cli import Parser, count, output_file, positive_int, threads, write_json


class ObservationBank:
    """Observation histories ``(N, n_obs_steps, obs_dim)`` and the uncached policy's actions on them."""

    def __init__(self, obs: torch.Tensor, noise_seed: int = 0, batch_size: int = 256):
        self.obs, self.noise_seed, self.batch_size = torch.as_tensor(obs, dtype=torch.float32), noise_seed, batch_size
        self._reference: dict[int, torch.Tensor] = {}  # by id(policy)

    @classmethod
    def record(cls, policy, task: str, n_episodes: int, seed_start: int, **kwargs) -> "ObservationBank":
        """Every action query's observation history of ``n_episodes`` uncached rollouts from ``seed_start``."""
        from evo_opt.evaluate import LockstepEvaluator

        recorder = _Recorder(policy)
        LockstepEvaluator(task, batch_size=n_episodes).run(recorder, range(seed_start, seed_start + n_episodes), progress=False)
        return cls(torch.cat(recorder.obs), **kwargs)

    def actions(self, policy) -> torch.Tensor:
        """``action_pred`` of ``policy`` (with whatever schedule is attached) on the bank, normalized."""
        generator = torch.Generator().manual_seed(self.noise_seed)
        out = [policy.predict_action({"obs": part}, generator=generator)["action_pred"] for part in self.obs.split(self.batch_size)]
        return policy.action_normalizer.normalize(torch.cat(out))

    def error(self, policy, schedule) -> float:
        """Mean squared difference of ``schedule``'s actions from the uncached policy's, same noise."""
        if id(policy) not in self._reference:
            self._reference = {id(policy): self.actions(policy)}
        with apply_schedule(policy, schedule):
            cached = self.actions(policy)
        return float(((cached - self._reference[id(policy)]) ** 2).mean())

    def to_npz(self, path) -> None:
        np.savez_compressed(path, obs=self.obs.numpy(), noise_seed=self.noise_seed)

    @classmethod
    def from_npz(cls, path) -> "ObservationBank":
        data = np.load(path)
        return cls(torch.from_numpy(data["obs"]), noise_seed=int(data["noise_seed"]))


class _Recorder:
    """The policy, noting the observation history of every query it answers."""

    def __init__(self, policy):
        self.policy, self.config, self.obs = policy, policy.config, []

    def predict_action(self, obs_dict: dict, generator=None) -> dict:
        self.obs.append(torch.as_tensor(obs_dict["obs"], dtype=torch.float32)[:, : self.config.n_obs_steps].clone())
        return self.policy.predict_action(obs_dict, generator=generator)


KINDS = ("random", "guided", "aligned")
QUICK = {"n_episodes": 20, "seed_start": 300000, "noise_seed": 0}  # the study presets' quick protocol
BANK_SEED_START = 400000  # rollouts of the bank: seeds none of the protocols use


def draw(kind: str, policy, m: int, prior, rng: np.random.Generator):
    """A schedule with K = 3 x n_layer x m, as a search draws it (``kind`` of :data:`KINDS`)."""
    from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
    from evo_opt.schedule import Schedule

    n_layers, n_steps = policy.config.n_layer, policy.config.num_inference_steps
    if kind == "aligned":
        steps = [0, *sorted(rng.choice(np.arange(1, n_steps), size=m - 1, replace=False).tolist())]
        return Schedule.together(steps, n_layers, n_steps)
    k = 3 * n_layers * m
    sampler = FixedCardinalityGASampler(n_items=3 * n_layers * n_steps, k=k, required=Schedule.required_items(n_layers, n_steps),
                                        prior=None if kind == "random" else prior.ravel())
    return Schedule.from_items(sampler.random_individual(rng, guided=kind == "guided").tolist(), n_layers, n_steps, k=k)


def spearman(x, y) -> float | None:
    from evo_opt.methods import pearson, ranks

    return pearson(ranks(x), ranks(y))


def main(argv=None) -> int:
    from evo_opt.checkpoint import CheckpointError, checkpoint_task, load_policy
    from evo_opt.evaluate import evaluate
    from evo_opt.redundancy import redundancy_prior
    from evo_opt.workers import use_threads

    parser = Parser(description="Does a schedule's open-loop error predict its quick-protocol score? (Spearman)")
    parser.add_argument("--checkpoint", default="checkpoints/pusht_v")
    parser.add_argument("--m", type=positive_int, default=8, help="refreshes per unit of every schedule (K = 3 x n_layer x M)")
    parser.add_argument("--schedules", type=positive_int, default=210, help="schedules in all, a third of each kind")
    parser.add_argument("--bank-episodes", type=positive_int, default=4)
    parser.add_argument("--seed", type=count, default=0)
    parser.add_argument("--threads", type=threads, default="auto")
    parser.add_argument("--json", type=output_file, required=True)
    args = parser.parse_args(argv)
    use_threads(args.threads)
    try:
        policy = load_policy(args.checkpoint)
        task = checkpoint_task(args.checkpoint) or "pusht"
        if not 1 <= args.m <= policy.config.num_inference_steps:
            raise ValueError(f"--m {args.m} is outside [1, {policy.config.num_inference_steps}]")
    except (CheckpointError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    bank = ObservationBank.record(policy, task, args.bank_episodes, BANK_SEED_START)
    prior = redundancy_prior(policy, task, metrics=("cosine",), n_episodes=2, max_queries=16)["cosine"]
    rng = np.random.default_rng(args.seed)
    rows = []
    for i in tqdm(range(args.schedules), desc="schedules", disable=None):
        kind = KINDS[i % len(KINDS)]
        schedule = draw(kind, policy, args.m, prior, rng)
        quick = evaluate(policy, task, QUICK["n_episodes"], 1, seed_start=QUICK["seed_start"], schedule=schedule,
                         noise_seed=QUICK["noise_seed"], progress=False)["mean_score"]
        rows.append({"kind": kind, "signature": schedule.signature(), "items": schedule.items(), "openloop_error": bank.error(policy, schedule), "quick": quick})
        write_json(args.json, _result(args, task, len(bank.obs), rows))  # kept as it goes: a long run can be read early
    result = _result(args, task, len(bank.obs), rows)
    print(f"| schedules (K = {3 * policy.config.n_layer * args.m}) | n | Spearman (open-loop error, quick score) |\n|---|---|---|")
    for name, value in result["spearman"].items():
        print(f"| {name} | {result['n'][name]} | {value:.3f} |" if value is not None else f"| {name} | {result['n'][name]} | - |")
    return 0


def _result(args, task: str, bank_size: int, rows: list[dict]) -> dict:
    groups = {"all": rows} | {k: [r for r in rows if r["kind"] == k] for k in KINDS}
    return {"checkpoint": args.checkpoint, "task": task, "m": args.m, "bank_queries": bank_size,
            "bank_episodes": args.bank_episodes, "bank_seed_start": BANK_SEED_START, "quick": QUICK,
            "n": {g: len(r) for g, r in groups.items()},
            "spearman": {g: spearman([x["openloop_error"] for x in r], [x["quick"] for x in r]) if len(r) > 2 else None
                         for g, r in groups.items()},
            "rows": rows}


if __name__ == "__main__":
    raise SystemExit(main())
