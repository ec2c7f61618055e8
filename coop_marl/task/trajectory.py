"""The cooperative task: base layout, formation offsets, reference trajectory r_d(t), obstacle paths.

Pure functions of a scenario's specs (a :class:`~coop_marl.task.scenario.Scenario`); world frame, [m], [s].
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.kinematics import pose_matrix
from ..sim.paths import along_path
from ..sim.robots import RobotSpec
from ..specs import ReferenceSpec

__all__ = ["Reference", "base_transforms", "formation_offsets"]


def _grid_rows(n: int, rows: int | None) -> int:
    if rows is not None:
        return rows
    return max(r for r in range(1, math.isqrt(n) + 1) if n % r == 0)


def base_transforms(scenario, robot: RobotSpec) -> np.ndarray:
    """(N, 4, 4) root-link poses of the arms, layout centred on the origin.

    Each arm is yawed so that its tool at ``home`` points along the layout's forward
    direction (towards the centre for a circle, +y for a line or grid).
    """
    lay, n = scenario.layout, scenario.num_arms
    if lay.kind == "circle":
        angles = 2 * np.pi * np.arange(n) / n
        xy = lay.radius * np.stack([np.cos(angles), np.sin(angles)], axis=1) if n > 1 else np.zeros((1, 2))
        heading = angles + np.pi
        z = np.zeros(n)
    elif lay.kind == "line":
        xy = np.stack([(np.arange(n) - (n - 1) / 2) * lay.spacing, np.zeros(n)], axis=1)
        heading, z = np.full(n, np.pi / 2), np.zeros(n)
    elif lay.kind == "grid":
        rows = _grid_rows(n, lay.rows)
        cols = n // rows
        r, c = np.divmod(np.arange(n), cols)
        xy = np.stack([(c - (cols - 1) / 2) * lay.spacing, (r - (rows - 1) / 2) * lay.spacing], axis=1)
        heading, z = np.full(n, np.pi / 2), np.zeros(n)
    else:
        poses = np.asarray(lay.poses, dtype=float)
        xy, z, heading = poses[:, :2], poses[:, 2], poses[:, 3] + 0.0
    home = robot.home_tool_position
    yaw = heading - math.atan2(home[1], home[0])
    return np.stack([pose_matrix((x, y, zz), (0.0, 0.0, w)) for (x, y), zz, w in zip(xy, z, yaw)])


def formation_offsets(scenario, robot: RobotSpec, bases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Formation offsets r_i^rp (N, 3) and the formation centroid (3,) [m].

    For ``facing``, arm i's target is ``reach`` in front of its base; offsets are the targets
    minus their centroid, so Σ offsets = 0 and the reference point is the formation centre.
    """
    f = scenario.formation
    if f.kind == "explicit":
        offsets = np.asarray(f.offsets, dtype=float)
        return offsets, np.zeros(3)
    home = robot.home_tool_position
    reach = f.reach if f.reach is not None else float(np.hypot(home[0], home[1]))
    forward = bases[:, :3, :3] @ np.array([home[0], home[1], 0.0])
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    targets = bases[:, :3, 3] + reach * forward
    targets[:, 2] = 0.0
    centroid = targets.mean(axis=0)
    return targets - centroid, centroid


class Reference:
    """r_d(t) and ṙ_d(t) of a :class:`ReferenceSpec`, with ``center`` resolved."""

    def __init__(self, spec: ReferenceSpec, default_center: np.ndarray):
        self.spec = spec
        c = np.asarray(spec.center, dtype=float) if spec.center is not None else np.array(
            [default_center[0], default_center[1], spec.height]
        )
        self.center = c
        self._center = tuple(c.tolist())  # for the scalar maths of __call__
        if spec.kind == "waypoints":
            pts = np.asarray(spec.points, dtype=float)
            if spec.loop and len(pts) > 1:
                pts = np.vstack([pts, pts[:1]])
            seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            self._points, self._cum = pts, np.concatenate([[0.0], np.cumsum(seg)])

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and velocity [m/s] of the reference point at time ``t`` [s]."""
        s = self.spec
        if s.kind == "static":
            return self.center.copy(), np.zeros(3)
        w = 2 * np.pi / s.period
        (cx, cy, cz), r = self._center, s.radius
        if s.kind == "circle":  # scalar maths: a handful of numpy calls on 3-vectors cost more
            c, sn = math.cos(w * t), math.sin(w * t)
            return np.array([cx + r * c, cy + r * sn, cz + r * 0.0]), np.array([r * w * -sn, r * w * c, 0.0])
        if s.kind == "figure8":
            s1, s2 = math.sin(w * t), 0.5 * math.sin(2 * w * t)
            return (np.array([cx + r * s1, cy + r * s2, cz + r * 0.0]),
                    np.array([r * w * math.cos(w * t), r * w * math.cos(2 * w * t), 0.0]))
        return along_path(self._points, self._cum, s.speed * t, s.speed, s.loop)

    def acceleration(self, t: float) -> np.ndarray:
        """Acceleration [m/s²] of the reference point at time ``t`` [s]: exact for the circle and
        the figure-eight; zero for a static point and along a polyline's segments (its corners
        turn the velocity in one instant)."""
        s = self.spec
        if s.kind in ("static", "waypoints"):
            return np.zeros(3)
        w = 2 * np.pi / s.period
        r = s.radius
        if s.kind == "circle":
            return np.array([-r * w * w * math.cos(w * t), -r * w * w * math.sin(w * t), 0.0])
        return np.array([-r * w * w * math.sin(w * t), -2.0 * r * w * w * math.sin(2 * w * t), 0.0])
