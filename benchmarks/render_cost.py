"""Render cost per step of image observations, against the same steps without them (headless).

    MUJOCO_GL=egl python benchmarks/render_cost.py --steps 200 --repeats 3 --json docs/results/render_cost.json

Push-T: gym-pusht's ``pixels_agent_pos`` observation (96 x 96 RGB + agent position) against its keypoint
state; Lift (robosuite): robomimic's cameras (``agentview`` and ``robot0_eye_in_hand``, 84 x 84 each)
against no camera. Each variant is built once; per repeat it is reset (seed 0) and stepped ``--steps``
times with the same random actions, the variants alternating. Prints the median milliseconds per step
of each and the render cost (the difference); MuJoCo renders offscreen through ``MUJOCO_GL`` (EGL here).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def variants(tasks: list[str]) -> dict:
    """name -> env factory, in pairs (without, with images)."""
    import gymnasium as gym

    made = {}
    if "pusht" in tasks:
        from evo_opt.sim.tasks.pusht import ENV_ID

        made["pusht state"] = lambda: gym.make(ENV_ID, obs_type="environment_state_agent_pos", disable_env_checker=True)
        made["pusht pixels 96"] = lambda: gym.make(ENV_ID, obs_type="pixels_agent_pos", observation_width=96,
                                                   observation_height=96, disable_env_checker=True)
    if "lift" in tasks:
        from evo_opt.sim.tasks.robosuite_tasks import ROBOMIMIC_CAMERAS, RobosuiteEnv

        made["lift low-dim"] = lambda: RobosuiteEnv("Lift")
        made["lift cameras 2 x 84"] = lambda: RobosuiteEnv("Lift", cameras=ROBOMIMIC_CAMERAS, camera_size=84)
    return made


def run_steps(env, actions: np.ndarray) -> float:
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    return (time.perf_counter() - start) / len(actions) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["pusht", "lift"], choices=["pusht", "lift"])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    envs, build_s = {}, {}
    for name, make in variants(args.tasks).items():
        start = time.perf_counter()
        envs[name] = make()
        build_s[name] = time.perf_counter() - start
    rng = np.random.default_rng(0)
    actions = {name: rng.uniform(env.action_space.low, env.action_space.high, (args.steps, *env.action_space.shape))
               for name, env in envs.items()}
    ms = {name: [] for name in envs}
    for _ in range(args.repeats):
        for name, env in envs.items():
            ms[name].append(run_steps(env, actions[name]))
    names = list(envs)
    result = {"steps": args.steps, "repeats": args.repeats, "mujoco_gl": os.environ["MUJOCO_GL"], "variants": {
        name: {"median_ms_per_step": statistics.median(ms[name]), "ms_per_step": ms[name], "build_s": build_s[name]}
        for name in names}}
    for plain, images in zip(names[::2], names[1::2]):
        a, b = result["variants"][plain]["median_ms_per_step"], result["variants"][images]["median_ms_per_step"]
        result["variants"][images]["render_ms_per_step"] = b - a
        print(f"{plain}: {a:.2f} ms/step; {images}: {b:.2f} ms/step; rendering {b - a:.2f} ms/step ({b / a:.2f}x)")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
