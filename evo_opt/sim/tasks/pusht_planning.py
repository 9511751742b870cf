"""The Push-T expert's planning pieces: the T's geometry and pose error, a private pymunk copy of the scene
that predicts a push (look-ahead), and a visibility graph that routes the agent around the block."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pymunk
import shapely.geometry as sg
from gym_pusht.envs.pusht import PushTEnv

AGENT_RADIUS = 15.0
GOAL_POSE = np.array([256.0, 256.0, np.pi / 4])

# T outline in the block's body frame (counter-clockwise in pymunk's y-up frame).
_T_OUTLINE = np.array(
    [(-60, 0), (60, 0), (60, 30), (15, 30), (15, 120), (-15, 120), (-15, 30), (-60, 30)],
    dtype=np.float64,
)
# 10 block points used for the pose error: 8 keypoints + bar centre + stem centre.
_COST_POINTS = np.array(
    [(-60, 0), (60, 0), (60, 30), (-60, 30), (-15, 30), (15, 30), (15, 120), (-15, 120),
     (0, 15), (0, 75)],
    dtype=np.float64,
)


def rotation(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def _to_world(pose, pts_b: np.ndarray) -> np.ndarray:
    return pts_b @ rotation(pose[2]).T + np.asarray(pose[:2])


def pose_error(pose, goal=GOAL_POSE) -> float:
    """Mean distance (px) of 10 block points between ``pose`` and ``goal``."""
    return float(np.linalg.norm(_to_world(pose, _COST_POINTS) - _to_world(goal, _COST_POINTS), axis=1).mean())


def _contact_points_body(spacing: float = 12.0, end_clear: float = 3.0):
    """Points along the T outline with their outward unit normals (body frame)."""
    pts, nrm = [], []
    n = len(_T_OUTLINE)
    # signed area -> orientation
    area = 0.5 * sum(
        _T_OUTLINE[i, 0] * _T_OUTLINE[(i + 1) % n, 1] - _T_OUTLINE[(i + 1) % n, 0] * _T_OUTLINE[i, 1]
        for i in range(n)
    )
    for i in range(n):
        a, b = _T_OUTLINE[i], _T_OUTLINE[(i + 1) % n]
        e = b - a
        length = float(np.linalg.norm(e))
        t = e / length
        normal = np.array([t[1], -t[0]]) if area > 0 else np.array([-t[1], t[0]])
        k = max(1, int(round((length - 2 * end_clear) / spacing)) + 1)
        for s in np.linspace(end_clear, length - end_clear, k):
            pts.append(a + t * s)
            nrm.append(normal)
    return np.array(pts), np.array(nrm)


COARSE_CONTACTS, COARSE_NORMALS = _contact_points_body(12.0)  # coarse search
FINE_CONTACTS, FINE_NORMALS = _contact_points_body(6.0)  # fine search


class PushLookahead:
    """Private pymunk scene mirroring gym-pusht's physics (walls, agent, T block)."""

    def __init__(self, env_u: PushTEnv):
        self.dt = env_u.dt
        self.k_p, self.k_v = env_u.k_p, env_u.k_v
        self.n_sub = int(1 / (env_u.dt * env_u.control_hz))
        self.damping = env_u.damping
        self.block_cog = env_u.block_cog
        self._build()

    def _build(self):
        space = pymunk.Space()
        space.gravity = 0, 0
        space.damping = self.damping if self.damping is not None else 0.0
        space.add(
            PushTEnv.add_segment(space, (5, 506), (5, 5), 2),
            PushTEnv.add_segment(space, (5, 5), (506, 5), 2),
            PushTEnv.add_segment(space, (506, 5), (506, 506), 2),
            PushTEnv.add_segment(space, (5, 506), (506, 506), 2),
        )
        self.agent = PushTEnv.add_circle(space, (256, 400), 15)
        self.block, _ = PushTEnv.add_tee(space, (256, 300), 0)
        if self.block_cog is not None:
            self.block.center_of_gravity = self.block_cog
        self.space = space
        self.n_runs = 0

    def run(self, agent_pos, agent_vel, block_pose, targets, hold: int) -> np.ndarray:
        """Apply the target sequence (then hold the last one) and return the block pose."""
        self.n_runs += 1
        if self.n_runs > 2000:  # keep the arbiter cache etc. from growing stale
            self._build()
            self.n_runs = 1
        blk, ag = self.block, self.agent
        blk.angle = float(block_pose[2])  # angle first: setting it rotates about the CoG
        blk.position = (float(block_pose[0]), float(block_pose[1]))
        blk.velocity = (0.0, 0.0)
        blk.angular_velocity = 0.0
        ag.position = (float(agent_pos[0]), float(agent_pos[1]))
        ag.velocity = (float(agent_vel[0]), float(agent_vel[1]))
        kp, kv, dt, step = self.k_p, self.k_v, self.dt, self.space.step
        seq = list(targets) + [targets[-1]] * hold
        for tx, ty in seq:
            for _ in range(self.n_sub):
                px, py = ag.position
                vx, vy = ag.velocity
                ag.velocity = (vx + (kp * (tx - px) - kv * vx) * dt, vy + (kp * (ty - py) - kv * vy) * dt)
                step(dt)
        px, py = blk.position
        return np.array([px, py, blk.angle])


def _seg_blocked(p, q, obstacle) -> bool:
    return sg.LineString([tuple(p), tuple(q)]).intersects(obstacle)


class RouteGraph:
    """Visibility graph around the block for collision-free approach paths."""

    def __init__(self, pose, start_target, agent, margin):
        self.tee = sg.Polygon(_to_world(pose, _T_OUTLINE))
        self.r_go = AGENT_RADIUS + margin
        self.obstacle = self.tee.buffer(self.r_go - 1.0, join_style=2)
        node_poly = self.tee.buffer(self.r_go + 0.5, join_style=2)
        nodes = [np.array(c) for c in list(node_poly.exterior.coords)[:-1]]
        nodes = [p for p in nodes if 1.0 <= p[0] <= 511.0 and 1.0 <= p[1] <= 511.0]
        self.head = [start_target.copy()]  # waypoints before the graph's start node
        if (self.obstacle.contains(sg.Point(*agent))
                or self.obstacle.contains(sg.Point(*start_target))):
            b = node_poly.exterior
            q = b.interpolate(b.project(sg.Point(*agent)))
            start = np.array([q.x, q.y])
            self.head.append(start)
        else:
            start = start_target.copy()
        self.base_len = float(np.linalg.norm(start - start_target))
        allv = [start] + nodes
        nv = len(allv)
        adj = [[] for _ in range(nv)]
        for i in range(nv):
            for j in range(i + 1, nv):
                if not _seg_blocked(allv[i], allv[j], self.obstacle):
                    w = float(np.linalg.norm(allv[i] - allv[j]))
                    adj[i].append((j, w))
                    adj[j].append((i, w))
        dist = [math.inf] * nv
        prev = [-1] * nv
        dist[0] = 0.0
        pq = [(0.0, 0)]
        while pq:
            dcur, i = heapq.heappop(pq)
            if dcur > dist[i]:
                continue
            for j, w in adj[i]:
                if dcur + w < dist[j]:
                    dist[j] = dcur + w
                    prev[j] = i
                    heapq.heappush(pq, (dist[j], j))
        self.allv, self.dist, self.prev = allv, dist, prev
        self._cache = {}

    def route(self, entry):
        """(length, node index) of the shortest path start -> entry, or (inf, -1)."""
        key = (round(entry[0], 3), round(entry[1], 3))
        if key in self._cache:
            return self._cache[key]
        best, best_k = math.inf, -1
        for k, v in enumerate(self.allv):
            if self.dist[k] < best and not _seg_blocked(v, entry, self.obstacle):
                d_k = self.dist[k] + float(np.linalg.norm(v - entry))
                if d_k < best:
                    best, best_k = d_k, k
        self._cache[key] = (best, best_k)
        return best, best_k

    def waypoints(self, k, entry, p0):
        chain = []
        while k >= 0:
            chain.append(self.allv[k])
            k = self.prev[k]
        return self.head + chain[::-1][1:] + [entry, p0]
