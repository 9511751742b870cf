"""Training windows from demonstration episodes, as Diffusion Policy's ``SequenceSampler``.

A dataset is ``obs (N, Do)``, ``action (N, Da)`` and cumulative ``episode_ends (E,)`` (the
replay-buffer layout of Diffusion Policy). Every window of ``horizon`` steps is a sample; windows
may start ``n_obs_steps - 1`` steps before an episode (padded with its first step) and end
``n_action_steps - 1`` steps after it (padded with its last step), never crossing episodes.

Example:
    >>> import numpy as np
    >>> demos = {"obs": np.arange(10.0)[:, None], "action": np.arange(10.0)[:, None],
    ...          "episode_ends": np.array([4, 10])}
    >>> windows = EpisodeWindows(demos, horizon=4, pad_before=1, pad_after=1)
    >>> len(windows), windows.batch(np.array([0]))[0][0, :, 0].tolist()
    (8, [0.0, 0.0, 1.0, 2.0])
"""

from __future__ import annotations

import numpy as np
import torch


class EpisodeWindows:
    def __init__(self, demos: dict, horizon: int, pad_before: int, pad_after: int):
        self.obs = np.asarray(demos["obs"], dtype=np.float32)
        self.action = np.asarray(demos["action"], dtype=np.float32)
        ends = np.asarray(demos["episode_ends"], dtype=np.int64)
        if len(self.obs) != len(self.action) or (len(ends) and ends[-1] != len(self.obs)):
            raise ValueError("demos: obs, action and episode_ends disagree on the number of steps")
        starts = np.concatenate([[0], ends[:-1]])
        rows = []
        for start, end in zip(starts, ends):
            first = np.arange(start - pad_before, end - horizon + pad_after + 1)
            # index of every step of every window, clamped into its own episode (edge padding)
            rows.append(np.clip(first[:, None] + np.arange(horizon)[None], start, end - 1))
        self.index = np.concatenate(rows) if rows else np.zeros((0, horizon), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.index)

    def batch(self, which: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        idx = self.index[which]
        return torch.from_numpy(self.obs[idx]), torch.from_numpy(self.action[idx])
