"""Open-loop fidelity of a cache schedule: how far its action chunks fall from the uncached policy's on a bank of
observations from uncached rollouts, under the same noise. It costs a few batched denoising calls and no simulator.

The bank holds the observation histories of every action query of ``n_episodes`` uncached rollouts (the policy's
own inputs, in environment units), from seeds none of the protocols use (:data:`BANK_SEED_START`). A schedule's
open-loop error is the mean squared difference of its predicted action sequences (``action_pred``, in the policy's
normalized [-1, 1] action space) from the uncached policy's on the bank, both sampled from the same noise
(``noise_seed``). Whether it predicts the closed-loop score: ``python -m evo_opt.openloop``.

Example:
    >>> from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig
    >>> from evo_opt.policy.schedule import Schedule
    >>> policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=32, num_inference_steps=10)).eval()
    >>> bank = ObservationBank(torch.randn(4, 2, 18, generator=torch.Generator().manual_seed(0)))
    >>> bank.error(policy, Schedule.full(2, 10)) < 1e-12  # the full schedule is the uncached policy
    True
    >>> bank.error(policy, Schedule.uniform(2, 10, 2)) > 0
    True
"""

from __future__ import annotations

import numpy as np
import torch

from evo_opt.common.files import write_atomically
from evo_opt.policy.cache import apply_schedule
from evo_opt.sim.evaluate import LockstepEvaluator

BANK_SEED_START = 400000  # rollouts of the bank: seeds none of the protocols use


class ObservationBank:
    """Observation histories ``(N, n_obs_steps, obs_dim)`` and the uncached policy's actions on them."""

    def __init__(self, obs: torch.Tensor, noise_seed: int = 0, batch_size: int = 256):
        self.obs, self.noise_seed, self.batch_size = torch.as_tensor(obs, dtype=torch.float32), noise_seed, batch_size
        self._reference: dict[int, torch.Tensor] = {}  # by id(policy)

    @classmethod
    def record(cls, policy, task: str, n_episodes: int, seed_start: int, **kwargs) -> "ObservationBank":
        """Every action query's observation history of ``n_episodes`` uncached rollouts from ``seed_start``."""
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
            self._reference[id(policy)] = self.actions(policy)  # one per policy copy (n_jobs > 1: one per thread)
        with apply_schedule(policy, schedule):
            cached = self.actions(policy)
        return float(((cached - self._reference[id(policy)]) ** 2).mean())

    def to_npz(self, path) -> None:
        write_atomically(path, lambda p: np.savez_compressed(p, obs=self.obs.numpy(), noise_seed=self.noise_seed))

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

