"""How predictable a scripted expert's action is from the state it acted in: a k-nearest-neighbour regression from the
demonstrations' observations (min-max scaled, the chosen dimensions) to their actions, fitted on the first 80% of the
episodes and scored on the rest. The ratio is the held-out error over the labels' own spread (mean absolute
deviation), averaged over the action's dimensions that vary: near 0, the state tells the action; near 1, it hardly does (a
behaviour-cloned policy has little to go on). A diagnosis of a dataset, not of a policy.

    python scripts/expert_predictability.py data/pusht_demos.npz --relative-to 16
    python scripts/expert_predictability.py data/blockpush_demos.npz --features 0,1,3,4,6,7,10,13 --relative-to 8
    python scripts/expert_predictability.py data/kitchen_demos.npz

``--relative-to I`` predicts the action minus the observation's dimensions I.. (an absolute target's step from where
the agent is, so that staying put is not credited as prediction).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).parents[1]))
from evo_opt.sim.demos import load_demos  # noqa: E402


def predictability(demos: dict, features=None, relative_to: int | None = None, k: int = 5, holdout: float = 0.2) -> dict:
    obs, action, ends = demos["obs"], demos["action"], demos["episode_ends"]
    label = action - obs[:, relative_to:relative_to + action.shape[1]] if relative_to is not None else action
    lo, hi = obs.min(0), obs.max(0)
    x = ((obs - lo) / np.maximum(hi - lo, 1e-9))[:, features if features is not None else slice(None)]
    episode = np.repeat(np.arange(len(ends)), np.diff(np.concatenate([[0], ends])))
    train = episode < round((1 - holdout) * len(ends))
    _, nearest = cKDTree(x[train]).query(x[~train], k)
    predicted = label[train][nearest].reshape(len(nearest), -1, label.shape[1]).mean(1)
    error = np.abs(predicted - label[~train]).mean(0)
    spread = np.abs(label[~train] - label[~train].mean(0)).mean(0)
    varied = spread > 0  # an action dimension the expert never changes (e.g. a fixed rotation) has nothing to predict
    return {"ratio": float(np.mean(error[varied] / spread[varied])), "error": error.tolist(), "spread": spread.tolist(),
            "train_steps": int(train.sum()), "heldout_steps": int((~train).sum())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("demos")
    parser.add_argument("--features", help="observation dimensions to use, e.g. 0,1,3 (default: all)")
    parser.add_argument("--relative-to", type=int, help="predict the action minus the observation's dimensions from here")
    parser.add_argument("-k", type=int, default=5)
    args = parser.parse_args(argv)
    features = [int(f) for f in args.features.split(",")] if args.features else None
    r = predictability(load_demos(args.demos), features, args.relative_to, args.k)
    print(f"{args.demos}: held-out {args.k}-NN error / label spread {r['ratio']:.2f} "
          f"({r['train_steps']} steps fitted, {r['heldout_steps']} held out)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
