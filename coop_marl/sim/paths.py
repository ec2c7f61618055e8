"""Motion along a path: obstacle trajectories (the world moves obstacles with them) and the
piecewise-linear walk that waypoint references share. World frame, [m], [s]."""

from __future__ import annotations

import functools
import math

import numpy as np

from ..specs import ObstacleSpec

__all__ = ["along_path", "obstacle_motion"]


def along_path(points, cum, distance, speed, loop) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and velocity [m/s] ``distance`` [m] along a polyline (``cum``: cumulative
    lengths), at ``speed`` [m/s]; wrapped when ``loop``, else parked at the last point."""
    total = cum[-1]
    if total <= 0:
        return points[0].copy(), np.zeros(3)
    if loop:
        distance = distance % total
    elif distance >= total:
        return points[-1].copy(), np.zeros(3)
    k = int(np.searchsorted(cum, distance, side="right") - 1)
    k = min(k, len(points) - 2)
    direction = (points[k + 1] - points[k]) / (cum[k + 1] - cum[k])
    return points[k] + direction * (distance - cum[k]), direction * speed


def obstacle_motion(spec: ObstacleSpec, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre position [m] and velocity [m/s] of an obstacle at time ``t`` [s]."""
    if spec.motion == "static":
        return np.asarray(spec.position, dtype=float), np.zeros(3)
    if spec.motion == "circle":  # scalar maths: numpy calls on 3-vectors cost more
        (cx, cy, cz), r, w = spec.position, spec.radius, 2 * np.pi / spec.period
        c, s = math.cos(w * t), math.sin(w * t)
        return np.array([cx + r * c, cy + r * s, cz + r * 0.0]), np.array([r * w * -s, r * w * c, 0.0])
    pts, cum = _closed_polyline(tuple(map(tuple, spec.points)))
    return along_path(pts, cum, spec.speed * t, spec.speed, True)


@functools.lru_cache(maxsize=256)
def _closed_polyline(points: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The waypoints closed into a loop and their cumulative lengths (read-only, shared)."""
    pts = np.asarray(points, dtype=float)
    pts = np.vstack([pts, pts[:1]])
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    pts.flags.writeable = cum.flags.writeable = False
    return pts, cum
