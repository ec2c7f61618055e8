"""Closest points between a world's arm links, obstacles and other arms within the influence
distance: a broad phase on padded boxes (compiled), then PyBullet's ``getClosestPoints`` asked of
the client that steps each arm (:class:`~coop_marl.sim.world.clients.PhysicsClients`)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .. import kernels

__all__ = ["EMPTY", "SWEEP_FROM", "BroadPhase", "Proximity", "closest_points", "far", "near_pairs", "polyline_gap", "segment_gaps"]

#: from this many arms on, the broad phase sweeps along x instead of testing every pair (no N² loop or buffer)
SWEEP_FROM = 64


@dataclass(slots=True, eq=False)
class Proximity:
    """Closest-point pairs within the influence distance: one row per (arm link, other body).

    ``K`` rows; world frame [m]. ``normal`` points from the other body to the arm point, so
    the distance grows when the arm point moves along it. ``joints`` is how many controlled
    joints (from the base) move that link; ``other_velocity`` [m/s] is the obstacle's
    velocity (zero for another arm, which is treated as momentarily still).
    """

    arm: np.ndarray  # (K,) int
    link: np.ndarray  # (K,) int, PyBullet link index on the arm (-1: base)
    joints: np.ndarray  # (K,) int
    other: tuple[str, ...]  # (K,) body names
    distance: np.ndarray  # (K,)
    normal: np.ndarray  # (K, 3)
    point: np.ndarray  # (K, 3)
    other_velocity: np.ndarray  # (K, 3)

    def __len__(self) -> int:
        return len(self.arm)

    def min_distance(self, num_arms: int) -> np.ndarray:
        """(N,) smallest distance [m] per arm; inf when nothing is within the influence distance
        (then a shared read-only array)."""
        if not len(self.arm):
            return far(num_arms)
        out = np.full(num_arms, np.inf)
        kernels.min_at(out, self.arm, self.distance)
        return out


def closest_points(world, origins: np.ndarray, tools: np.ndarray, influence: float, pairs: tuple | None = None) -> Proximity:
    """Closest points between arm links and obstacles, and between arms, within ``influence`` [m].

    ``origins`` (N, m, 3) and ``tools`` (N, 3) are the current joint origins and tool points
    (from :func:`coop_marl.sim.kinematics.forward`); they bound each arm by a padded box so that
    PyBullet is only asked about pairs that can be within ``influence`` (``pairs``: those pairs,
    :func:`near_pairs`' answer, when the caller's broad phase found them already).
    """
    arm_pairs, obstacle_pairs = pairs if pairs is not None else near_pairs(world, origins, tools, influence)
    if not arm_pairs and not obstacle_pairs:
        return EMPTY
    world.pose_for_query(sorted({i for i, _ in obstacle_pairs} | {a for pair in arm_pairs for a in pair}))
    rows: dict[tuple[int, int, str], tuple] = {}

    def keep(arm, link, other, dist, normal, point, vel):
        key = (arm, link, other)
        if key not in rows or dist < rows[key][0]:
            rows[key] = (dist, normal, point, vel)

    for i, k in obstacle_pairs:
        name, vel = f"obstacle_{k}", world.obstacle_velocity[k]
        for p in world.closest_to_obstacle(i, k, influence):
            keep(i, p[3], name, p[8], p[7], p[5], vel)
    zero = np.zeros(3)
    for i, j in arm_pairs:
        for p in world.closest_between(i, j, influence):
            n = np.asarray(p[7])
            keep(i, p[3], f"arm_{j}", p[8], n, p[5], zero)
            keep(j, p[4], f"arm_{i}", p[8], -n, p[6], zero)
    if not rows:
        return EMPTY
    keys = list(rows)
    vals = list(rows.values())
    arm = np.array([k[0] for k in keys])
    link = np.array([k[1] for k in keys])
    return Proximity(
        arm=arm,
        link=link,
        joints=world.link_joint_counts[link + 1],
        other=tuple(k[2] for k in keys),
        distance=np.array([v[0] for v in vals], dtype=float),
        normal=np.array([v[1] for v in vals], dtype=float).reshape(-1, 3),
        point=np.array([v[2] for v in vals], dtype=float).reshape(-1, 3),
        other_velocity=np.array([v[3] for v in vals], dtype=float).reshape(-1, 3),
    )

def near_pairs(world, origins: np.ndarray, tools: np.ndarray, influence: float) -> tuple[list, list]:
    """(arm i, arm j) and (arm i, obstacle k) pairs whose padded boxes are within ``influence``;
    two arms also need their polylines (base, joint origins, tool) within ``influence`` plus twice
    the robot's ``link_radius``, the radius around its polyline that holds all of an arm's geometry.
    PyBullet is asked about these pairs only: of any other, it could return nothing."""
    return world.broad_phase.near_pairs(origins, tools, world.obstacle_position, influence)


class BroadPhase:
    """The broad phase of one world's closest points: its arms' base positions (N, 3) [m], its
    obstacles' half extents (K, 3) [m] and the compiled passes' output buffers, rebuilt when the
    arms move to other bases (:meth:`relayout`) or the obstacles are made anew (:meth:`obstacles`)."""

    def __init__(self, bases: np.ndarray, link_radius: float):
        self.pad = float(link_radius)
        self.num_arms = n = len(bases)
        self.relayout(bases)
        self.all_pairs = np.argwhere(np.triu(np.ones((n, n), dtype=bool), 1)) if n <= 16 else None
        # every pair for a few arms; for many (the sweep), room for some per arm, grown when a step needs more
        self.arm_pair_buf = np.empty((n * (n - 1) // 2 if n <= SWEEP_FROM else 4 * n, 2), dtype=np.int64)
        self.obstacles(())

    def relayout(self, bases: np.ndarray) -> None:
        """The arms' root links now at ``bases`` (N, 4, 4)."""
        self.bases = bases
        self.base_pos = np.ascontiguousarray(bases[:, :3, 3])

    def obstacles(self, specs) -> None:
        """The obstacles now ``specs`` (their half extents [m] and room for their pairs)."""
        self.obstacle_extent = np.array([[ob.size[0]] * 3 if ob.shape == "sphere" else list(ob.size) for ob in specs]).reshape(-1, 3)
        self.obstacle_pair_buf = np.empty((self.num_arms * len(specs), 2), dtype=np.int64)

    def near_pairs(self, origins: np.ndarray, tools: np.ndarray, obstacle_position: np.ndarray,
                   influence: float) -> tuple[list, list]:
        """:func:`near_pairs` with the obstacles at ``obstacle_position`` (K, 3) [m]."""
        pad = self.pad
        if kernels.AVAILABLE and self.num_arms > SWEEP_FROM:
            args = (self.base_pos, np.ascontiguousarray(origins), np.ascontiguousarray(tools), pad, obstacle_position,
                    self.obstacle_extent, influence)
            na, no = kernels.sweep_kernel(*args, self.arm_pair_buf, self.obstacle_pair_buf)
            if na > len(self.arm_pair_buf):  # more near pairs than room: grow and sweep again
                self.arm_pair_buf = np.empty((2 * na, 2), dtype=np.int64)
                na, no = kernels.sweep_kernel(*args, self.arm_pair_buf, self.obstacle_pair_buf)
            found = self.arm_pair_buf[:na]
            found = found[np.lexsort((found[:, 1], found[:, 0]))]  # the order of the all-pairs loop: by i, then j
            obs_pairs = self.obstacle_pair_buf
            return (found.tolist() if na else []), (obs_pairs[:no].tolist() if no else [])
        if kernels.AVAILABLE:
            arm_pairs, obs_pairs = self.arm_pair_buf, self.obstacle_pair_buf
            na, no = kernels.prune_kernel(self.base_pos, np.ascontiguousarray(origins), np.ascontiguousarray(tools),
                                          pad, obstacle_position, self.obstacle_extent, influence, arm_pairs, obs_pairs)
            return (arm_pairs[:na].tolist() if na else []), (obs_pairs[:no].tolist() if no else [])
        olo = obstacle_position - self.obstacle_extent
        ohi = obstacle_position + self.obstacle_extent
        pts = np.concatenate([self.bases[:, None, :3, 3], origins, tools[:, None]], axis=1)
        lo, hi = pts.min(axis=1) - pad, pts.max(axis=1) + pad
        obstacle_pairs = []
        if len(obstacle_position):
            gap = np.maximum(0.0, np.maximum(olo[None] - hi[:, None], lo[:, None] - ohi[None]))
            obstacle_pairs = np.argwhere(np.linalg.norm(gap, axis=2) < influence).tolist()
        arm_pairs = _overlapping_pairs(lo, hi, influence, self.all_pairs) if self.num_arms > 1 else []
        reach = influence + 2 * pad + 1e-9  # each arm's geometry lies within pad of its polyline (the kernel's test)
        arm_pairs = [(i, j) for i, j in arm_pairs if polyline_gap(pts[i], pts[j]) < reach]
        return arm_pairs, obstacle_pairs


def segment_gaps(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distances [m] between segments p1–q1 and p2–q2 (arrays (..., 3) that broadcast): the
    closest points' parameters clamped to [0, 1] (Ericson, *Real-Time Collision Detection*,
    5.1.9); the numpy form of the compiled pruning's test."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.einsum("...k,...k->...", d1, d1), np.einsum("...k,...k->...", d2, d2)
    b, c, f = np.einsum("...k,...k->...", d1, d2), np.einsum("...k,...k->...", d1, r), np.einsum("...k,...k->...", d2, r)
    a, e, b, c, f = np.broadcast_arrays(a, e, b, c, f)
    tiny = 1e-18
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = a * e - b * b
        s = np.where(denom > 0, np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = (b * s + f) / e
        s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
        t = np.clip(t, 0, 1)
        # a segment that is a point: its parameter 0, the other's from the point
        s = np.where(a <= tiny, 0.0, np.where(e <= tiny, np.clip(-c / a, 0, 1), s))
        t = np.where(e <= tiny, 0.0, np.where(a <= tiny, np.clip(f / e, 0, 1), t))
    g = r + d1 * s[..., None] - d2 * t[..., None]
    return np.sqrt(np.einsum("...k,...k->...", g, g))


def polyline_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Distance [m] between two polylines given by their points (k, 3) and (l, 3)."""
    return float(segment_gaps(a[:-1, None], a[1:, None], b[None, :-1], b[None, 1:]).min())


def _overlapping_pairs(lo: np.ndarray, hi: np.ndarray, margin: float, all_pairs: np.ndarray | None) -> list[tuple[int, int]]:
    """Pairs i < j of boxes [lo, hi] (N, 3) closer than ``margin`` [m].

    Every pair (``all_pairs``) for a few boxes; for many, a k-d tree on the box centres
    first (O(N log N)).
    """
    if all_pairs is not None:
        cand = all_pairs
    else:
        centre, half = (lo + hi) / 2, np.linalg.norm(hi - lo, axis=1) / 2
        cand = cKDTree(centre).query_pairs(2 * half.max() + margin, output_type="ndarray")
        if not len(cand):
            return []
    i, j = cand[:, 0], cand[:, 1]
    gap = np.maximum(0.0, np.maximum(lo[j] - hi[i], lo[i] - hi[j]))
    keep = np.einsum("ij,ij->i", gap, gap) < margin * margin
    return cand[keep].tolist()


@functools.lru_cache(maxsize=64)
def far(num_arms: int) -> np.ndarray:
    """(num_arms,) inf, shared and read-only: every arm's distance when nothing is near."""
    out = np.full(num_arms, np.inf)
    out.flags.writeable = False
    return out


#: no closest-point pair
EMPTY = Proximity(
    arm=np.zeros(0, dtype=int),
    link=np.zeros(0, dtype=int),
    joints=np.zeros(0, dtype=int),
    other=(),
    distance=np.zeros(0),
    normal=np.zeros((0, 3)),
    point=np.zeros((0, 3)),
    other_velocity=np.zeros((0, 3)),
)
