"""Block Push (Implicit BC's multimodal block pushing, as Diffusion Policy evaluates it) on MuJoCo.

Two blocks, two targets, a planar end effector; either block may go to either target (the demonstrations are
multimodal in which block goes first and where). Metrics, per episode: ``p1`` = a block reached a target, ``p2`` =
both blocks sat in the two targets at once; the score the search maximises is ``(p1 + p2) / 2`` (0, 0.5 or 1: graded,
so a schedule that loses the second block scores below one that keeps it, and it is 1 exactly on a p2 episode).

Observation (16, Diffusion Policy's ``blockpush`` low-dim order): block xy, block yaw, block2 xy, block2 yaw,
effector xy, effector target xy, target xy, target yaw, target2 xy, target2 yaw. Action (2): the effector target's next position
(m, absolute, as Push-T's agent target), kept within ``MAX_STEP`` of the current one and within the workspace; the
effector is a kinematic (mocap) cylinder that moves to its target over the step's physics substeps. (Absolute, not
the original's displacement: a chunk of positions is a smooth path, which Diffusion Policy fits far better than the
displacements' sharp turns; its first policy here, on displacements, never pushed a block in.)

Differences from the original (pybullet, an xArm's end effector at a fixed height): the effector is a mocap body, not
an arm under IK; the workspace, block size (4 cm cubes), target tolerance (5 cm), randomisation ranges, friction and
the 10 Hz control are this module's constants; the horizon is 350 steps as in Diffusion Policy's runner; the reward
is the score above, not IBC's shaped reward.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

OBS_DIM, ACTION_DIM = 16, 2
MAX_EPISODE_STEPS = 350
TEST_SEED_START = 100000
CONTROL_DT, SUBSTEPS = 0.1, 20
MAX_STEP = 0.03  # m per control step: 0.3 m/s
HALF = 0.02  # a block's half side
TOLERANCE = 0.05  # a block is in a target when its centre is this close to the target's
WORKSPACE = np.array([[0.1, -0.5], [0.75, 0.5]])  # where the effector target may go
# the original's start: blocks around (0.4, -0.2), targets 24 cm apart around (0.4, 0.2), the effector at (0.3, -0.4)
BLOCK_CENTRE, BLOCK_SPREAD, MIN_BLOCK_DIST = np.array([0.4, -0.2]), np.array([0.1, 0.15]), 0.1
TARGET_CENTRE, TARGET_OFFSET, TARGET_SPREAD = np.array([0.4, 0.2]), 0.12, np.array([0.005, 0.0075])
EFFECTOR_START = np.array([0.3, -0.4])

XML = f"""
<mujoco model="blockpush">
  <option timestep="{CONTROL_DT / SUBSTEPS}"/>
  <default><geom friction="0.6 0.005 0.0001" solref="0.01 1"/></default>
  <worldbody>
    <geom name="table" type="plane" pos="0.4 0 0" size="0.6 0.6 0.01" rgba="0.85 0.85 0.8 1" contype="1" conaffinity="1"/>
    <body name="effector" mocap="true" pos="{EFFECTOR_START[0]} {EFFECTOR_START[1]} {HALF}">
      <geom type="cylinder" size="0.015 {HALF}" rgba="0.2 0.2 0.8 1" contype="2" conaffinity="2"/>
    </body>
    <body name="block" pos="0 0.05 {HALF}"><freejoint/>
      <geom type="box" size="{HALF} {HALF} {HALF}" mass="0.05" rgba="0.8 0.2 0.2 1" contype="3" conaffinity="3"/>
    </body>
    <body name="block2" pos="0 -0.05 {HALF}"><freejoint/>
      <geom type="box" size="{HALF} {HALF} {HALF}" mass="0.05" rgba="0.2 0.7 0.2 1" contype="3" conaffinity="3"/>
    </body>
    <site name="target" type="box" size="0.03 0.03 0.001" pos="0.28 0.2 0" rgba="0.8 0.2 0.2 0.3"/>
    <site name="target2" type="box" size="0.03 0.03 0.001" pos="0.52 0.2 0" rgba="0.2 0.7 0.2 0.3"/>
  </worldbody>
</mujoco>
"""


def yaw(quat_wxyz) -> float:
    """The heading in [0, pi), as the original reports it (a block's and a target's look the same turned by pi)."""
    w, x, y, z = quat_wxyz
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)) % np.pi)


def in_targets(blocks: np.ndarray, targets: np.ndarray) -> tuple[bool, bool]:
    """(some block is in some target, the two blocks are in the two targets at once)."""
    near = np.linalg.norm(blocks[:, None, :] - targets[None, :, :], axis=-1) < TOLERANCE  # block x target
    return bool(near.any()), bool((near[0, 0] and near[1, 1]) or (near[0, 1] and near[1, 0]))


class BlockPushEnv(gym.Env):
    """The bare env: ``reset(seed)`` draws the blocks', targets' and effector's start; ``step`` moves the effector
    target to the action; ``info`` holds ``p1``/``p2`` of this step and ``reached`` (blocks in targets, 0-2)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(1 / CONTROL_DT)}

    def __init__(self, render_mode: str | None = None):
        self.model = mujoco.MjModel.from_xml_string(XML)
        self.data = mujoco.MjData(self.model)
        self.render_mode, self._renderer = render_mode, None
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(*WORKSPACE.astype(np.float32), dtype=np.float32)
        self._block_qpos = [self.model.jnt_qposadr[self.model.body_jntadr[self.model.body(n).id]] for n in ("block", "block2")]
        self._target_sites = [self.model.site(n).id for n in ("target", "target2")]
        self.effector_target = np.zeros(2)

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        rng = self.np_random
        mujoco.mj_resetData(self.model, self.data)
        side = rng.choice([-1.0, 1.0])  # which target is on the left: drawn, as the original flips them
        for site, offset in zip(self._target_sites, (side * TARGET_OFFSET, -side * TARGET_OFFSET)):
            self.model.site_pos[site][:2] = TARGET_CENTRE + [offset, 0.0] + rng.uniform(-TARGET_SPREAD, TARGET_SPREAD)
            self.model.site_quat[site] = _quat(np.pi + rng.uniform(-np.pi / 30, np.pi / 30))
        while True:  # two blocks apart from each other
            xy = BLOCK_CENTRE + rng.uniform(-BLOCK_SPREAD, BLOCK_SPREAD, (2, 2))
            if np.linalg.norm(xy[0] - xy[1]) > MIN_BLOCK_DIST:
                break
        for adr, p in zip(self._block_qpos, xy):
            self.data.qpos[adr:adr + 3] = [p[0], p[1], HALF]
            self.data.qpos[adr + 3:adr + 7] = _quat(rng.uniform(0, np.pi))
        self.effector_target = EFFECTOR_START.copy()
        self.data.mocap_pos[0][:2] = self.effector_target
        mujoco.mj_forward(self.model, self.data)
        return self.get_obs(), self._info()

    def step(self, action):
        start = self.data.mocap_pos[0][:2].copy()
        step = np.clip(np.asarray(action, dtype=float) - self.effector_target, -MAX_STEP, MAX_STEP)
        self.effector_target = np.clip(self.effector_target + step, *WORKSPACE)
        for i in range(1, SUBSTEPS + 1):  # the effector glides to its target over the step
            self.data.mocap_pos[0][:2] = start + (self.effector_target - start) * i / SUBSTEPS
            mujoco.mj_step(self.model, self.data)
        info = self._info()
        return self.get_obs(), 0.5 * (info["p1"] + info["p2"]), info["p2"], False, info

    def blocks(self) -> np.ndarray:
        return np.stack([self.data.qpos[a:a + 2] for a in self._block_qpos])

    def targets(self) -> np.ndarray:
        return np.stack([self.model.site_pos[s][:2] for s in self._target_sites])

    def _info(self) -> dict:
        p1, p2 = in_targets(self.blocks(), self.targets())
        return {"p1": float(p1), "p2": float(p2), "reached": int(p1) + int(p2)}

    def get_obs(self) -> np.ndarray:
        blocks, targets = self.blocks(), self.targets()
        block_yaw = [yaw(self.data.qpos[a + 3:a + 7]) for a in self._block_qpos]
        target_yaw = [yaw(self.model.site_quat[s]) for s in self._target_sites]
        return np.concatenate([blocks[0], [block_yaw[0]], blocks[1], [block_yaw[1]], self.data.mocap_pos[0][:2],
                               self.effector_target, targets[0], [target_yaw[0]], targets[1], [target_yaw[1]]]).astype(np.float32)

    def render(self):
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, 256, 256)
        self._renderer.update_scene(self.data, camera=-1)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _quat(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


class BlockPushTask:
    """Block Push under Diffusion Policy's protocol: 350 steps, score (p1 + p2) / 2 at its best step, success = p2."""

    name = "blockpush"
    obs_dim, obs_shapes, action_dim = OBS_DIM, None, ACTION_DIM
    max_steps = MAX_EPISODE_STEPS
    test_seed_start = TEST_SEED_START
    default_batch_size = None  # envs are cheap: all episodes in lockstep
    success_progress = 1.0  # both blocks in

    def make_env(self, **kwargs) -> gym.Env:
        return gym.wrappers.TimeLimit(BlockPushEnv(**kwargs), MAX_EPISODE_STEPS)

    def observe(self, raw_obs) -> np.ndarray:
        return np.asarray(raw_obs, dtype=np.float32)

    @staticmethod
    def progress(info: dict) -> float:
        return 0.5 * (info.get("p1", 0.0) + info.get("p2", 0.0))

    def episode_metrics(self, rewards, infos) -> tuple[float, bool]:
        return max(rewards, default=0.0), any(info.get("p2", 0.0) for info in infos)

    @staticmethod
    def episode_values(infos) -> dict:
        """The paper's p_x of one episode: p1 = a block reached a target at some step, p2 = both at once."""
        return {"p1": float(any(i.get("p1") for i in infos)), "p2": float(any(i.get("p2") for i in infos))}

    @staticmethod
    def copy_state(src: gym.Env, dst: gym.Env) -> None:
        s, d = src.unwrapped, dst.unwrapped
        d.model.site_pos[:], d.model.site_quat[:] = s.model.site_pos, s.model.site_quat
        d.data.qpos[:], d.data.qvel[:], d.data.mocap_pos[:] = s.data.qpos, s.data.qvel, s.data.mocap_pos
        d.effector_target = s.effector_target.copy()
        mujoco.mj_forward(d.model, d.data)
