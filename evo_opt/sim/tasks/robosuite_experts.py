"""Scripted experts for the robosuite tasks: waypoint controllers over OSC delta actions.

An expert reads the env's raw observation (object and end-effector poses) and emits ordinary
7-dim actions: a position step towards the current waypoint (at most ``speed`` of the
controller's 5 cm range per step), a yaw step that aligns the gripper with the object, and the
gripper command. The rng draws per-episode speeds, heights, grasp offsets and pauses, so
demonstrations differ between episodes.
"""

from __future__ import annotations

import numpy as np

POS_RANGE = 0.05  # m per unit action (OSC output_max)
ROT_RANGE = 0.5  # rad per unit action
GRASP_YAW = 0.0  # Square: the fingers close across the handle when the gripper's yaw is the nut's plus this
PEG_YAW = 0.0  # Square: the square peg's yaw (the nut fits at this yaw mod 90 degrees)


def quat_xyzw_to_mat(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def yaw_of(q) -> float:
    r = quat_xyzw_to_mat(q)
    return float(np.arctan2(r[1, 0], r[0, 0]))


def wrap(angle: float, period: float) -> float:
    """angle wrapped into [-period/2, period/2)."""
    return float((angle + period / 2) % period - period / 2)


class WaypointExpert:
    """Follows a list of phases; each phase gives a target position, a yaw error and a gripper command.

    A task's expert gives ``grasp_points(env)`` (eef, held point, above the grasp, grasp point,
    yaw error) and ``held_object(robosuite_env)`` (the model a grasp holds), which ``resume`` reads.
    """

    def __init__(self, rng: np.random.Generator, noise: float = 1.0):
        self.rng, self.noise = rng, noise

    def reset(self, env) -> None:
        self.phase, self.hold, self.descent, self.last_z = 0, 0, 0, np.inf
        r = self.rng
        self.speed = 0.6 + 0.3 * r.random()
        self.gain = 8.0 + 4.0 * r.random()
        self.hover = 0.06 + 0.04 * r.random() * self.noise

    def resume(self, env, last_action) -> None:
        """Take over an episode in progress (after ``reset``) in the phase the state shows, so that a
        takeover's labels agree with the demonstrations': the lift (phase 3) if the gripper holds
        the object, the descent (phase 1) if it is aligned over the grasp point, else the approach."""
        e = env.unwrapped.env
        if e._check_grasp(gripper=e.robots[0].gripper, object_geoms=self.held_object(e)):
            self.phase = 3
            return
        eef, _, above, grasp, yaw_err = self.grasp_points(env)
        over_grasp = np.linalg.norm(eef[:2] - grasp[:2]) < 0.01 and grasp[2] - 0.01 < eef[2] < above[2] + 0.01
        if over_grasp and abs(yaw_err) < 0.05:
            self.phase = 1

    def arrived(self, eef, grasp) -> bool:
        """At the grasp point, or stalled short of it (a finger on the object) for 10 steps."""
        self.descent += 1
        close = np.linalg.norm(eef[:2] - grasp[:2]) < 0.012 and abs(eef[2] - grasp[2]) < 0.012
        stalled = self.descent > 10 and abs(eef[2] - self.last_z) < 0.0005
        self.last_z = eef[2]
        if np.linalg.norm(eef - grasp) < 0.006 or (close and stalled):
            self.descent = 0
            return True
        return False

    def grasp(self, eef, above, grasp, yaw_err: float) -> np.ndarray | None:
        """Phases 0-2: above the grasp point (aligned), down to it, close. None once closed."""
        if self.phase == 0:
            if np.linalg.norm(eef - above) < 0.01 and abs(yaw_err) < 0.05:
                self.phase = 1
            return self.move(eef, above, yaw_err, -1.0)
        if self.phase == 1:
            if self.arrived(eef, grasp):
                self.phase = 2
            return self.move(eef, grasp, yaw_err, -1.0)
        if self.phase == 2:
            self.hold += 1
            if self.hold >= self.close_steps:
                self.phase, self.hold = 3, 0
            return self.move(eef, grasp, 0.0, 1.0)
        return None

    def restart_if_slipped(self, eef, held_point, tolerance: float) -> np.ndarray | None:
        """While carrying (phases 3-5): if the gripper is off the held point, open, rise, start over."""
        if self.phase in (3, 4, 5) and np.linalg.norm(eef - held_point) > tolerance:
            self.phase, self.hold = 0, 0
            return self.move(eef, eef + [0, 0, 0.02], 0.0, -1.0)
        return None

    def move(self, eef, target, yaw_err: float, grip: float) -> np.ndarray:
        step = self.gain * (np.asarray(target) - eef) / POS_RANGE * 0.1
        norm = np.linalg.norm(step)
        if norm > self.speed:
            step *= self.speed / norm
        action = np.zeros(7)
        action[:3] = step
        action[5] = np.clip(-yaw_err / ROT_RANGE * 0.8, -0.5, 0.5)
        action[6] = grip
        return np.clip(action, -1.0, 1.0)


class LiftExpert(WaypointExpert):
    """Reach above the cube, align, descend, close, lift."""

    def reset(self, env) -> None:
        super().reset(env)
        self.grasp_dz = -0.005 + 0.01 * self.rng.random() * self.noise
        self.close_steps = int(self.rng.integers(6, 11))

    @staticmethod
    def held_object(e):
        return e.cube

    def grasp_points(self, env):
        """(eef, held point, above the grasp, grasp point, yaw error) from the raw observation."""
        o = env.unwrapped.raw_obs
        eef, cube = np.asarray(o["robot0_eef_pos"]), np.asarray(o["cube_pos"])
        yaw_err = wrap(yaw_of(o["robot0_eef_quat"]) - yaw_of(o["cube_quat"]), np.pi / 2)
        return eef, cube, cube + [0, 0, self.hover], cube + [0, 0, self.grasp_dz], yaw_err

    def act(self, env) -> np.ndarray:
        eef, _, above, grasp, yaw_err = self.grasp_points(env)
        action = self.grasp(eef, above, grasp, yaw_err)
        if action is not None:
            return action
        return self.move(eef, grasp + [0, 0, 0.2], 0.0, 1.0)  # lift


class CanExpert(WaypointExpert):
    """Reach above the can, descend, close, lift, carry over its bin, lower, release."""

    def reset(self, env) -> None:
        super().reset(env)
        e = env.unwrapped.env
        self.bin_xy = np.asarray(e.target_bin_placements[e.object_to_id[e.obj_to_use.lower()]][:2])
        self.bin_xy = self.bin_xy + self.rng.uniform(-0.03, 0.03, 2) * self.noise
        self.carry_z = 1.0 + 0.05 * self.rng.random() * self.noise
        self.grasp_dz = 0.0 + 0.01 * self.rng.random() * self.noise
        self.close_steps = int(self.rng.integers(6, 11))

    @staticmethod
    def held_object(e):
        return e.objects[e.object_id]

    def grasp_points(self, env):
        o = env.unwrapped.raw_obs
        eef, can = np.asarray(o["robot0_eef_pos"]), np.asarray(o["Can_pos"])
        return eef, can, can + [0, 0, self.hover], can + [0, 0, self.grasp_dz], 0.0

    def act(self, env) -> np.ndarray:
        eef, can, above, grasp, yaw_err = self.grasp_points(env)
        action = self.grasp(eef, above, grasp, yaw_err)
        if action is None:
            action = self.restart_if_slipped(eef, can, 0.05)
        if action is not None:
            return action
        if self.phase == 3:  # up
            lifted = np.array([eef[0], eef[1], self.carry_z])
            if eef[2] > self.carry_z - 0.02:
                self.phase = 4
            return self.move(eef, lifted, 0.0, 1.0)
        over_bin = np.array([*self.bin_xy, self.carry_z])
        if self.phase == 4:  # carry
            if np.linalg.norm(eef[:2] - self.bin_xy) < 0.015:
                self.phase = 5
            return self.move(eef, over_bin, 0.0, 1.0)
        if self.phase == 5:  # lower
            low = np.array([*self.bin_xy, 0.92])
            if eef[2] < 0.93:
                self.phase = 6
            return self.move(eef, low, 0.0, 1.0)
        return self.move(eef, np.array([*self.bin_xy, 0.95]), 0.0, -1.0)  # release


class SquareExpert(WaypointExpert):
    """Grasp the nut's handle, lift, turn the nut square to the peg, centre it over the peg,
    lower it on, release and back off (success needs the gripper away from the nut)."""

    def reset(self, env) -> None:
        super().reset(env)
        e = env.unwrapped.env
        self.peg = np.array(e.sim.data.body_xpos[e.peg1_body_id])
        self.handle_site = e.sim.model.site_name2id(e.nuts[0].important_sites["handle"])
        self.table_z = float(e.table_offset[2])
        self.carry_z = self.table_z + 0.2 + 0.03 * self.rng.random() * self.noise
        self.close_steps = int(self.rng.integers(6, 11))
        self.grasp_dz = 0.003 * self.rng.random() * self.noise

    @staticmethod
    def held_object(e):
        return e.nuts[0]

    def grasp_points(self, env):
        o = env.unwrapped.raw_obs
        eef = np.asarray(o["robot0_eef_pos"])
        handle = np.array(env.unwrapped.env.sim.data.site_xpos[self.handle_site])
        # fingers close across the handle bar, whose direction is nut_yaw + GRASP_YAW
        yaw_err = wrap(yaw_of(o["robot0_eef_quat"]) - yaw_of(o["SquareNut_quat"]) - GRASP_YAW, np.pi)
        return eef, handle, handle + [0, 0, self.hover], handle + [0, 0, self.grasp_dz], yaw_err

    def act(self, env) -> np.ndarray:
        o = env.unwrapped.raw_obs
        nut, nut_yaw = np.asarray(o["SquareNut_pos"]), yaw_of(o["SquareNut_quat"])
        eef, handle, above, grasp, yaw_err = self.grasp_points(env)
        action = self.grasp(eef, above, grasp, yaw_err)
        if action is None:
            action = self.restart_if_slipped(eef, handle, 0.04)
        if action is not None:
            return action
        # once held, steer the nut: eef moves by the nut's offset from its target
        turn = wrap(nut_yaw - PEG_YAW, np.pi / 2)
        if self.phase == 3:  # lift
            if eef[2] > self.carry_z - 0.02:
                self.phase = 4
            return self.move(eef, np.array([eef[0], eef[1], self.carry_z]), 0.0, 1.0)
        if self.phase == 4:  # carry over the peg, square to it
            target = eef + np.array([*(self.peg[:2] - nut[:2]), self.carry_z - eef[2]])
            if np.linalg.norm(self.peg[:2] - nut[:2]) < 0.006 and abs(turn) < 0.04:
                self.phase = 5
            return self.move(eef, target, turn, 1.0)
        if self.phase == 5:  # lower onto the peg
            target = eef + np.array([*(self.peg[:2] - nut[:2]), -0.05])
            if nut[2] < self.table_z + 0.03:
                self.phase = 6
            return self.move(eef, target, turn, 1.0)
        if self.phase == 6:  # release
            self.hold += 1
            if self.hold >= 5:
                self.phase = 7
            return self.move(eef, eef, 0.0, -1.0)
        return self.move(eef, eef + [0, 0, 0.1], 0.0, -1.0)  # back off
