"""A scripted Kitchen expert on privileged state: four subtasks one after another, in an order drawn per episode.

The subtasks need no lifting: open the microwave (pinch its handle, pull it along the door's arc), turn the bottom
and the top burner's knob (grasp the bar, turn the wrist) and slide the sliding cabinet (push it). Each is a list of
moves, waypoints of the end effector anchored at the subtask's handle when it begins; the arm follows them with
damped least-squares inverse kinematics on the simulator's Jacobian, turned into the env's joint-velocity action.
Multimodal as the original demonstrations: the order of the four varies (24 orders)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np

from evo_opt.sim.tasks.kitchen import SUBTASKS

DONE_BY_EXPERT = ("microwave", "bottom burner", "top burner", "slide cabinet")
CONTROL_DT = 0.08  # the env's 40 physics steps of 2 ms
VELOCITY_SCALE = 2.0  # rad/s of a unit action
LEAD = 0.15  # m: the position error the controller acts on at most
MAX_TURN = 0.15  # rad per step of the wrist
OPEN, HALF_OPEN, CLOSED = 0.04, 0.025, 0.0  # finger positions
BACK = np.array([0.0, -0.12, 0.0])  # in front of a handle, towards the robot
AISLE = 0.30  # m (y): the free space in front of the kitchen, through which the arm goes between subtasks
POSTURE = 0.3  # on the way through it, the arm's posture is drawn back to the start's (away from awkward branches)


@dataclass(frozen=True)
class Move:
    """Go to ``target`` (m, world) with the fingers at ``grip`` and the wrist turned by ``turn`` (rad, about the
    approach axis); done within ``tol`` of it (None: after ``steps``), after ``steps`` at most, or as soon as
    the subtask is complete if ``until_done``; a ``relative`` move's target is an offset from where the move begins."""
    target: np.ndarray
    grip: float = CLOSED
    turn: float = 0.0
    tol: float | None = 0.02
    steps: int = 40
    until_done: bool = False
    relative: bool = False
    posture: float = 0.0  # the pull of the arm's redundant freedom back to the start's posture (null space; per step)


class KitchenExpert:
    """``reset(env)`` after ``env.reset(...)``, then ``act(env)`` each step (a 9-dim joint-velocity action)."""

    def __init__(self, rng: np.random.Generator | None = None, noise: float = 1.0):
        self.rng = rng if rng is not None else np.random.default_rng()
        self.noise = float(noise)

    def reset(self, env) -> None:
        u = env.unwrapped
        order = self.rng.permutation(len(DONE_BY_EXPERT)) if self.noise else range(len(DONE_BY_EXPERT))
        self.todo = [DONE_BY_EXPERT[i] for i in order]
        self.moves, self.subtask, self.elapsed = [], None, 0
        site = u.model.site("end_effector").id
        self.site, self.rest = site, u.data.site_xmat[site].reshape(3, 3).copy()
        self.posture = u.data.qpos[:7].copy()

    def act(self, env) -> np.ndarray:
        u = env.unwrapped
        while True:
            if not self.moves:
                if not self.todo:
                    return np.zeros(9, dtype=np.float32)
                first = self.subtask is None
                self.subtask = self.todo.pop(0)
                self.moves, self.elapsed = PLANS[self.subtask](u), 0
                if not first:  # from one handle to the next through the free space in front of the kitchen
                    here, there = u.data.site_xpos[self.site], self.moves[0].target
                    self.moves[:0] = [Move(np.array([here[0], AISLE, here[2]]), tol=0.06, posture=POSTURE),
                                      Move(np.array([there[0], AISLE, there[2]]), tol=0.06, posture=POSTURE)]
            move = self.moves[0]
            if move.relative:
                move = self.moves[0] = replace(move, target=u.data.site_xpos[self.site] + move.target, relative=False)
            reached = move.tol is not None and np.linalg.norm(u.data.site_xpos[self.site] - move.target) < move.tol
            done = move.until_done and self.subtask in u.completed()
            if not (reached or done or self.elapsed >= move.steps):
                break
            self.moves.pop(0)
            self.elapsed = 0
        self.elapsed += 1
        return self._toward(u, move)

    def _toward(self, u, move: Move) -> np.ndarray:
        m, d = u.model, u.data
        position, rotation = d.site_xpos[self.site], d.site_xmat[self.site].reshape(3, 3)
        linear = move.target - position
        linear *= min(1.0, LEAD / max(np.linalg.norm(linear), 1e-9))
        goal = _turn_about_y(move.turn) @ self.rest
        angular = 0.5 * sum(np.cross(rotation[:, i], goal[:, i]) for i in range(3))
        angular *= min(1.0, MAX_TURN / max(np.linalg.norm(angular), 1e-9))
        jac_pos, jac_rot = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jac_pos, jac_rot, self.site)
        jac = np.vstack([jac_pos, jac_rot])[:, :7]
        pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-4 * np.eye(6))
        null_space = np.eye(7) - pinv @ jac
        dq = pinv @ np.concatenate([linear, angular]) + null_space @ (move.posture * (self.posture - d.qpos[:7]))
        # the actuators are position servos: lead them by the force that holds the arm against gravity
        hold = d.qfrc_bias[:9] / m.actuator_gainprm[:9, 0]
        action = (np.concatenate([dq, move.grip - d.qpos[7:9]]) + hold) / (CONTROL_DT * VELOCITY_SCALE)
        return np.clip(action, -1.0, 1.0).astype(np.float32)


def _turn_about_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _site(u, name: str) -> np.ndarray:
    return u.data.site(name).xpos.copy()


def _arc(u, joint: str, site: str, values) -> list[np.ndarray]:
    """Where ``site`` is with ``joint`` at each of ``values`` (forward kinematics on a copy of the state)."""
    data = mujoco.MjData(u.model)
    data.qpos[:] = u.data.qpos
    points = []
    for v in values:
        data.qpos[u.model.jnt_qposadr[u.model.joint(joint).id]] = v
        mujoco.mj_kinematics(u.model, data)
        points.append(data.site(site).xpos.copy())
    return points


def _slide_cabinet(u) -> list[Move]:
    at = _site(u, "slide_site")
    return [Move(at + [-0.08, -0.12, 0.0], tol=0.04), Move(at + [-0.06, 0.0, 0.0], tol=0.015, steps=8),
            Move(at + [0.12, 0.0, 0.0], tol=0.015, steps=30, until_done=True), Move(at + [0.08, -0.12, 0.0], tol=0.03)]


def _microwave(u) -> list[Move]:
    # the bar stands out of the door by a centimetre: pinched near its top, towards the door's free edge, and pulled
    # along the door's arc until the door is open enough (it swings shut when let go)
    grasp = _site(u, "microhandle_site") + [0.015, 0.0, 0.07]
    arc = _arc(u, "microwave", "microhandle_site", np.linspace(-0.06, -1.0, 16))
    door = [Move(p + [0.015, 0.0, 0.07], steps=3, until_done=True) for p in arc]
    return [Move(grasp + BACK, OPEN, tol=0.04), Move(grasp, OPEN, tol=None, steps=7),
            Move(grasp, CLOSED, tol=None, steps=4), *door,
            Move(np.zeros(3), OPEN, tol=None, steps=2, relative=True), Move(BACK, OPEN, tol=0.03, relative=True)]


def _burner(site: str):
    def plan(u) -> list[Move]:
        knob = _site(u, site) + [0.0, -0.02, 0.0]  # the knob's bar, in front of its dial
        return [Move(knob + BACK, HALF_OPEN, tol=0.04), Move(knob, HALF_OPEN, tol=None, steps=7),
                Move(knob, CLOSED, tol=None, steps=4), Move(knob, CLOSED, turn=0.9, tol=None, steps=25, until_done=True),
                Move(np.zeros(3), OPEN, turn=0.9, tol=None, steps=2, relative=True), Move(BACK, OPEN, tol=0.03, relative=True)]
    return plan


PLANS = {"microwave": _microwave, "bottom burner": _burner("knob2_site"), "top burner": _burner("knob4_site"),
         "slide cabinet": _slide_cabinet}
assert set(PLANS) <= set(SUBTASKS)
