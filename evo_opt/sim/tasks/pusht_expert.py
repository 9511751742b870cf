"""Scripted Push-T expert: greedy search over push primitives with physics look-ahead.

Each time the previous primitive is done, the expert enumerates push primitives

* contact point on the T's outline (every ~12 px) x push direction (inward normal
  rotated by -35/0/+35 deg) x push length, started from a pre-contact point just off
  the outline, and
* "continue" pushes from the agent's current position when it already touches the
  block (around the previous push direction),

simulates each one in a private pymunk copy of the scene (same PD controller, same
physics step; the block stops as soon as it is no longer pushed because gym-pusht's
space damping is 0), and scores it by the mean distance of 10 block points to their
goal-pose positions after the push, plus a small penalty on the approach path length
(scaled down near the goal). Only primitives predicted to reduce the error count; if
none of the coarse set does, a finer set (6 px contact spacing, +-60 deg in 10 deg steps,
sub-px to 16 px lengths) is searched. The best primitive is executed: the agent target follows a collision-free path
around the block (visibility graph over the block's outline inflated by the agent
radius + margin) to the pre-contact point; on arrival the push is re-simulated from the
actual agent state and started as soon as it still gives most of the planned gain
(else the expert waits or re-plans); the target then moves along the push direction at
a fixed speed and holds one step.

The expert reads the unwrapped env's state (block pose, agent position/velocity) but
only emits ordinary env actions: absolute agent targets in [0, 512], and the target
moves at most ``max_step`` px per control step so the demonstrations are smooth.
The rng randomizes per-episode speeds/margins and breaks ties between near-equal
primitives, so demonstrations differ between episodes.
"""

from __future__ import annotations

import math

import numpy as np
import shapely.geometry as sg

from evo_opt.sim.tasks.pusht_planning import (AGENT_RADIUS, COARSE_CONTACTS, COARSE_NORMALS, FINE_CONTACTS, FINE_NORMALS,
                                          PushLookahead, RouteGraph, pose_error, rotation)


class PushTExpert:
    """Scripted Push-T expert (see module docstring).

    Usage: ``expert.reset(env)`` after ``env.reset(...)``, then ``action = expert.act(env)``
    each step. ``noise`` scales the per-episode randomization (0 = deterministic).
    """

    V_APP = 14.0  # approach speed of the target, px/step
    V_PUSH = 10.0  # push speed of the target, px/step
    PATH_W = 0.03  # approach-path penalty, px of pose error per px of path (far from goal)

    def __init__(self, rng: np.random.Generator | None = None, noise: float = 1.0,
                 max_step: float = 18.0):
        self.rng = rng if rng is not None else np.random.default_rng()
        self.noise = float(noise)
        self.max_step = float(max_step)
        self.sim = None
        self._sim_src = None

    # ------------------------------------------------------------------ setup
    def reset(self, env) -> None:
        u = env.unwrapped
        if self.sim is None or self._sim_src is not u:
            self.sim = PushLookahead(u)
            self._sim_src = u
        else:
            self.sim._build()
        r, z = self.rng, self.noise
        self.v_app = self.V_APP * (1.0 + 0.12 * z * r.uniform(-1, 1))  # approach speed, px/step
        self.v_push = self.V_PUSH * (1.0 + 0.15 * z * r.uniform(-1, 1))  # push speed, px/step
        self.gap = 4.0 + 1.0 * z * r.uniform(-1, 1)  # pre-contact clearance, px
        self.margin = 7.0 + 2.0 * z * r.uniform(-1, 1)  # path clearance beyond radius, px
        self.tie = 0.25 * z  # random tie-break amplitude (px of pose error, scaled by error)
        self.hold = 1
        self.path_w = self.PATH_W
        self.last_target = np.array(u.agent.position, dtype=np.float64)
        self.queue: list[np.ndarray] = []
        self.push_targets: list[np.ndarray] = []
        self.mode = "plan"
        self.p0 = None
        self.wait = 0
        self.last_dir = None
        self.n_plans = 0

    @staticmethod
    def _state(u):
        agent = np.array(u.agent.position, dtype=np.float64)
        vel = np.array(u.agent.velocity, dtype=np.float64)
        pose = np.array([u.block.position[0], u.block.position[1], u.block.angle], dtype=np.float64)
        return agent, vel, pose

    # ------------------------------------------------------------------ act
    def resume(self, env, last_action) -> None:
        """Take over an episode in progress (after ``reset``): the first target continues from
        ``last_action``, the policy's last one, rather than from the agent's position."""
        if last_action is not None:
            self.last_target = np.asarray(last_action, dtype=np.float64)

    def act(self, env) -> np.ndarray:
        u = env.unwrapped
        agent, vel, pose = self._state(u)
        for _ in range(3):
            if self.mode == "arrive":
                # Commit to the push as soon as it is predicted (from the actual state,
                # agent possibly still moving) to achieve most of the planned gain.
                err0 = pose_error(pose)
                pred = pose_error(self.sim.run(agent, vel, pose, self.push_targets, 0))
                settled = np.linalg.norm(agent - self.p0) < 1.0 and np.linalg.norm(vel) < 10.0
                if err0 - pred >= 0.7 * (err0 - self.plan_err) and err0 - pred > 0.02:
                    self.mode = "push"
                    self.queue = list(self.push_targets)
                elif settled or self.wait >= 12:
                    self.mode = "plan"
                else:
                    self.wait += 1
                    return self._emit(self.p0)
            if self.queue:
                tgt = self.queue.pop(0)
                if not self.queue:
                    if self.mode == "approach":
                        self.mode, self.wait = "arrive", 0
                    elif self.mode == "push":
                        self.mode = "plan"
                return self._emit(tgt)
            self._plan(agent, vel, pose)
        return self._emit(self.last_target)

    def _emit(self, tgt) -> np.ndarray:
        d = np.asarray(tgt, dtype=np.float64) - self.last_target
        n = float(np.linalg.norm(d))
        if n > self.max_step:
            d *= self.max_step / n
        self.last_target = np.clip(self.last_target + d, 0.0, 512.0)
        return self.last_target.astype(np.float32)

    # ------------------------------------------------------------------ planning
    def _ramp(self, start, direction, travel):
        n = max(1, int(math.ceil(travel / self.v_push - 1e-9)))
        return [start + direction * min(travel, self.v_push * (k + 1)) for k in range(n)]

    def _search(self, graph, agent, vel, pose, err0, fine: bool):
        """Best (score, pred_err, kind, data) over the primitive set."""
        rng, sim = self.rng, self.sim
        tie = self.tie * min(1.0, err0 / 30.0)
        if fine:
            cp_b, cn_b = FINE_CONTACTS, FINE_NORMALS
            offsets = np.deg2rad(np.arange(-60.0, 61.0, 10.0))
            lengths = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0) if err0 < 10 else (2.0, 5.0, 10.0, 20.0, 40.0)
        else:
            cp_b, cn_b = COARSE_CONTACTS, COARSE_NORMALS
            offsets = np.deg2rad([-35.0, 0.0, 35.0])
            if err0 > 40:
                lengths = (5.0, 15.0, 30.0, 50.0)
            elif err0 > 8:
                lengths = (2.0, 5.0, 10.0, 20.0, 40.0)
            else:
                lengths = (1.0, 2.0, 4.0, 8.0, 14.0)
        R = rotation(pose[2])
        cps = cp_b @ R.T + pose[:2]
        cns = cn_b @ R.T
        tee = graph.tee
        path_w = self.path_w * float(np.clip(err0 / 40.0, 0.1, 1.0))
        need = err0 - 0.02  # only primitives that are predicted to improve
        best = None
        for c, n in zip(cps, cns):
            p0 = c + n * (AGENT_RADIUS + self.gap)
            if not (2.0 <= p0[0] <= 510.0 and 2.0 <= p0[1] <= 510.0):
                continue
            if tee.distance(sg.Point(*p0)) < AGENT_RADIUS + self.gap - 1.0:
                continue
            entry = c + n * (graph.r_go + 1.0)
            if graph.obstacle.contains(sg.Point(*entry)):
                continue
            plen, k = graph.route(entry)
            if k < 0:
                continue
            pen = path_w * (graph.base_len + plen + float(np.linalg.norm(entry - p0)))
            if best is not None and pen > best[0]:
                continue
            for off in offsets:
                d = -(rotation(off) @ n)
                for L in lengths:
                    travel = self.gap + L
                    tg = self._ramp(p0, d, travel)
                    e1 = pose_error(sim.run(p0, (0.0, 0.0), pose, tg, self.hold))
                    if e1 > need:
                        continue
                    score = e1 + pen + tie * rng.random()
                    if best is None or score < best[0]:
                        best = (score, e1, "pre", (p0, d, travel, k, entry))
        # continue pushes from where the agent is, when it is (nearly) touching the block
        if tee.distance(sg.Point(*agent)) < AGENT_RADIUS + 6.0:
            dirs = []
            q = tee.exterior.interpolate(tee.exterior.project(sg.Point(*agent)))
            nrm = np.array([q.x, q.y]) - agent
            if np.linalg.norm(nrm) > 1e-6:
                nrm /= np.linalg.norm(nrm)
                offs = np.arange(-60.0, 61.0, 10.0) if fine else np.array([-35.0, -15.0, 0.0, 15.0, 35.0])
                dirs += [rotation(o) @ nrm for o in np.deg2rad(offs)]
            if self.last_dir is not None:
                dirs += [rotation(o) @ self.last_dir for o in np.deg2rad([-10.0, 0.0, 10.0])]
            for d in dirs:
                for L in lengths:
                    tg = self._ramp(self.last_target, d, L + 2.0)
                    e1 = pose_error(sim.run(agent, vel, pose, tg, self.hold))
                    if e1 > need:
                        continue
                    score = e1 + tie * rng.random()
                    if best is None or score < best[0]:
                        best = (score, e1, "cont", (d, L + 2.0))
        return best

    def _plan(self, agent, vel, pose):
        self.n_plans += 1
        err0 = pose_error(pose)
        graph = RouteGraph(pose, self.last_target, agent, self.margin)
        best = self._search(graph, agent, vel, pose, err0, fine=False)
        if best is None or best[1] > err0 - max(0.05, 0.02 * err0):
            fb = self._search(graph, agent, vel, pose, err0, fine=True)
            if fb is not None and (best is None or fb[1] < best[1]):
                best = fb
        if best is None:  # nothing reachable: drift towards the arena centre
            self.queue = [self.last_target + np.clip(np.array([256.0, 256.0]) - self.last_target, -10, 10)]
            self.mode = "push"
            return
        _, self.plan_err, kind, data = best
        if kind == "cont":
            d, travel = data
            self.last_dir = d
            tg = self._ramp(self.last_target, d, travel)
            self.queue = tg + [tg[-1]] * self.hold
            self.mode = "push"
            return
        p0, d, travel, k, entry = data
        self.queue = self._resample(graph.waypoints(k, entry, p0), self.v_app)
        self.p0 = p0
        self.last_dir = d
        tg = self._ramp(p0, d, travel)
        self.push_targets = tg + [tg[-1]] * self.hold
        self.mode = "approach"
        if not self.queue:
            self.mode, self.wait = "arrive", 0

    @staticmethod
    def _resample(waypoints, step):
        """Points every ``step`` px along the polyline (excluding its start)."""
        out = []
        carry = 0.0
        for a, b in zip(waypoints[:-1], waypoints[1:]):
            seg = b - a
            L = float(np.linalg.norm(seg))
            if L < 1e-9:
                continue
            s = step - carry
            while s <= L:
                out.append(a + seg * (s / L))
                s += step
            carry = L - (s - step)
        if not out or np.linalg.norm(out[-1] - waypoints[-1]) > 1e-6:
            out.append(np.asarray(waypoints[-1], dtype=np.float64))
        return out
