"""Motion along a path: obstacle trajectories (the world moves obstacles with them) and the
piecewise-linear walk that waypoint references share. World frame, [m], [s]."""

from __future__ import annotations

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
    c = np.asarray(spec.position, dtype=float)
    if spec.motion == "static":
        return c, np.zeros(3)
    if spec.motion == "circle":
        w = 2 * np.pi / spec.period
        return (
            c + spec.radius * np.array([np.cos(w * t), np.sin(w * t), 0.0]),
            spec.radius * w * np.array([-np.sin(w * t), np.cos(w * t), 0.0]),
        )
    pts = np.asarray(spec.points, dtype=float)
    pts = np.vstack([pts, pts[:1]])
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return along_path(pts, cum, spec.speed * t, spec.speed, True)
