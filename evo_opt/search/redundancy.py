"""Redundancy prior: how dissimilar each unit's residual at step t is to its other steps.

Residual-branch outputs are collected with forward hooks (no model edits) while the *uncached*
policy runs closed-loop rollouts; for every recorded action query r, unit b and step t the
score (paper Eq. 7, ``metric="cosine"``) is the mean over the other steps t' of
``1 - cos(a[r,b,t], a[r,b,t'])``, averaged over queries. ``mse``, ``l1`` and ``wasserstein``
(1-D Wasserstein-1 between the two activations' value distributions) replace the cosine
dissimilarity. Scores are min-max normalised to [0, 1] over the lattice (the prior w).

    python -m evo_opt.redundancy --checkpoint checkpoints/pusht --out runs/redundancy.json --figure runs/redundancy
"""

from __future__ import annotations

import numpy as np
import torch

from evo_opt.search.config import METRICS
from evo_opt.search.figures import heatmap
from evo_opt.sim.evaluate import LockstepEvaluator



class ResidualRecorder:
    """Hooks on every layer's ``self_attn``, ``multihead_attn`` and ``linear2`` (the three residuals)."""

    def __init__(self, policy, max_queries: int = 16, on_query=None):
        self.model, self.max_queries, self.on_query = policy.model, max_queries, on_query
        self.steps = policy.config.num_inference_steps
        self.queries: list[np.ndarray] = []  # each (B units, T steps, features)
        self._current: list[list[torch.Tensor]] = []
        self._handles = []

    def __enter__(self):
        n_units = 3 * len(self.model.decoder.layers)
        self._current = [[] for _ in range(n_units)]
        for layer_idx, layer in enumerate(self.model.decoder.layers):
            for kind, module in enumerate((layer.self_attn, layer.multihead_attn, layer.linear2)):
                self._handles.append(module.register_forward_hook(self._hook(3 * layer_idx + kind)))
        return self

    def _hook(self, unit: int):
        def record(module, args, output):
            out = output[0] if isinstance(output, tuple) else output
            self._current[unit].append(out[0].detach().flatten().clone())  # first batch element
            if unit == len(self._current) - 1 and len(self._current[unit]) == self.steps:
                if len(self.queries) < self.max_queries:
                    self.queries.append(torch.stack([torch.stack(u) for u in self._current]).numpy())
                    if self.on_query:
                        self.on_query()
                for u in self._current:
                    u.clear()
        return record

    def __exit__(self, *exc):
        for h in self._handles:
            h.remove()
        self._handles.clear()


def dissimilarity(activations: np.ndarray, metric: str = "cosine") -> np.ndarray:
    """``activations (R, B, T, F) -> d (B, T)``: mean over queries and other steps."""
    T = activations.shape[2]
    return pairwise(activations, metric).sum(-1).mean(0) / (T - 1)  # the diagonal is 0 for every metric


def pairwise(activations: np.ndarray, metric: str = "cosine") -> np.ndarray:
    """``activations (R, B, T, F) -> (R, B, T, T)`` dissimilarity of every pair of steps of a unit."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; one of {', '.join(METRICS)}")
    a = activations.astype(np.float64)
    R, B, T, F = a.shape
    if metric in ("cosine", "mse"):
        if metric == "cosine":
            a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
        gram = np.einsum("rbtf,rbsf->rbts", a, a)
        if metric == "cosine":
            pair = 1.0 - gram
        else:  # |x - y|^2 = |x|^2 + |y|^2 - 2 x.y, averaged over features
            sq = np.einsum("rbtt->rbt", gram)
            pair = np.maximum(sq[..., :, None] + sq[..., None, :] - 2 * gram, 0.0) / F
        np.einsum("rbtt->rbt", pair)[...] = 0.0
    else:
        if metric == "wasserstein":
            a = np.sort(a, axis=-1)  # W1 between equal-size empirical distributions
        pair = np.empty((R, B, T, T))
        for r in range(R):
            for b in range(B):  # one (T, T, F) block at a time keeps memory bounded
                pair[r, b] = np.abs(a[r, b][:, None] - a[r, b][None]).mean(-1)
    return pair


def normalize(d: np.ndarray) -> np.ndarray:
    span = d.max() - d.min()
    return (d - d.min()) / span if span > 0 else np.zeros_like(d)


def collect(policy, task, n_episodes: int = 2, max_queries: int = 16, seed_start: int = 500000) -> np.ndarray:
    """Residual activations of the uncached policy over short rollouts: (R, B, T, F)."""
    from tqdm import tqdm


    evaluator = LockstepEvaluator(task, batch_size=1)
    with tqdm(total=max_queries, desc="prior: recorded queries", disable=None, leave=False) as bar, \
            ResidualRecorder(policy, max_queries, on_query=lambda: bar.update()) as rec:  # bar: a TTY only
        for i in range(n_episodes):
            evaluator.run(policy, [seed_start + i], progress=False)
            if len(rec.queries) >= max_queries:
                break
    return np.stack(rec.queries)


def redundancy_prior(policy, task, metrics=METRICS, **kw) -> dict:
    acts = collect(policy, task, **kw)
    return {m: normalize(dissimilarity(acts, m)) for m in metrics} | {"n_queries": len(acts)}


# a study's prior is a system attribute, not a user attribute: its B x T numbers would fill the
# dashboard's attribute tables; the dashboard shows it as a figure and an artifact instead
PRIOR_ATTR = "evo_opt:prior"


def save_study_prior(study, weights: np.ndarray, metric: str) -> None:
    """Store ``weights`` (B, T), normalised by ``metric``, as the study's redundancy prior."""
    value = {"metric": metric, "weights": np.round(np.asarray(weights), 5).tolist()}
    study._storage.set_study_system_attr(study._study_id, PRIOR_ATTR, value)


def study_prior(study) -> tuple[np.ndarray, str] | None:
    """The study's redundancy prior (B, T) and its metric, or None (studies made before 2026-12-17 kept
    it as the user attributes ``prior`` and ``prior_metric``)."""
    stored = study._storage.get_study_system_attrs(study._study_id).get(PRIOR_ATTR)
    if stored is not None:
        return np.asarray(stored["weights"]), stored["metric"]
    if "prior" in study.user_attrs:
        return np.asarray(study.user_attrs["prior"]), study.user_attrs.get("prior_metric")
    return None


def prior_heatmap(weights: np.ndarray, metric: str | None):
    return heatmap(weights, f"Redundancy prior ({metric})")


def prior_figure(prior: dict, task: str):
    """The cosine prior of ``python -m evo_opt.redundancy --out`` as a heatmap (paper Fig. 1)."""
    return heatmap(np.asarray(prior["cosine"]),
                   f"Redundancy prior w, {task}: normalised cosine dissimilarity ({prior['n_queries']} queries)")
