"""The closest points of K copies' worlds for one vector system: the broad phase of every copy in
one compiled call, then PyBullet asked, of each copy's own world, about that copy's pairs only."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..sim import kernels
from ..sim.kinematics import KinematicState
from ..sim.world.distances import EMPTY, SWEEP_FROM, Proximity, closest_points, far

__all__ = ["CopyDistances"]


class CopyDistances:
    """The broad phase's tables of the copies whose worlds are ``worlds`` (arms ``offsets[c]`` to
    ``offsets[c + 1]`` being copy c's): base positions, obstacle extents and the pair buffers,
    each copy's block in its own room."""

    def __init__(self, worlds: list, sizes: list[int], offsets: np.ndarray, link_radius: float):
        self.worlds, self.sizes, self.offsets, self.pad = worlds, sizes, offsets, link_radius
        self.base_pos = np.ascontiguousarray(np.concatenate([w.broad_phase.base_pos for w in worlds]))
        counts = [len(w.obstacle_specs) for w in worlds]
        self.obs_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.obs_extent = np.concatenate([w.broad_phase.obstacle_extent for w in worlds]).reshape(-1, 3)
        self.obs_pos = np.concatenate([w.obstacle_position for w in worlds]).reshape(-1, 3)
        self.moving = [k for k, w in enumerate(worlds) if w.moving]
        self.arm_room = np.concatenate([[0], np.cumsum([n * (n - 1) // 2 if n <= SWEEP_FROM else 0 for n in sizes])]).astype(np.int64)
        self.obs_room = np.concatenate([[0], np.cumsum([n * k for n, k in zip(sizes, counts)])]).astype(np.int64)
        self.arm_pairs = np.empty((max(int(self.arm_room[-1]), 1), 2), dtype=np.int64)
        self.obs_pairs = np.empty((max(int(self.obs_room[-1]), 1), 2), dtype=np.int64)
        self.pair_counts = np.zeros((len(sizes), 2), dtype=np.int64)

    def closest(self, true: KinematicState, influence: float, pose: Callable[[int], None]) -> tuple[list[Proximity], bool]:
        """Every copy's closest points within ``influence`` [m] of the system's state ``true``, and
        whether any is near (``pose(c)``: copy c's world takes this step's joint state)."""
        worlds, off = self.worlds, self.offsets
        if not kernels.AVAILABLE or max(self.sizes) > SWEEP_FROM:  # (a big copy sweeps in its own world: no N² buffer)
            for c in range(len(worlds)):
                pose(c)
            out = [w.proximity(true.origins[off[k]:off[k + 1]], true.ee[off[k]:off[k + 1]], influence) for k, w in enumerate(worlds)]
            return out, any(len(p) for p in out)
        for k in self.moving:
            self.obs_pos[self.obs_start[k] : self.obs_start[k + 1]] = worlds[k].obstacle_position
        counts = self.pair_counts
        origins, tools = np.ascontiguousarray(true.origins), np.ascontiguousarray(true.ee)
        kernels.prune_blocks_kernel(off, self.obs_start, self.base_pos, origins, tools, self.pad, self.obs_pos, self.obs_extent,
                                    influence, self.arm_pairs, self.arm_room, self.obs_pairs, self.obs_room, counts)
        out = [EMPTY] * len(worlds)
        near = False
        for k in np.flatnonzero(counts.any(axis=1)).tolist():
            na, no = int(counts[k, 0]), int(counts[k, 1])
            a0, o0 = self.arm_room[k], self.obs_room[k]
            pairs = (self.arm_pairs[a0 : a0 + na].tolist(), self.obs_pairs[o0 : o0 + no].tolist())
            pose(k)
            lo, hi = off[k], off[k + 1]
            worlds[k].check_open()
            out[k] = closest_points(worlds[k], origins[lo:hi], tools[lo:hi], influence, pairs)
            near = near or len(out[k]) > 0
        return out, near

    def min_distance(self, prox: list[Proximity], near: bool) -> np.ndarray:
        """(N,) every arm's smallest distance [m] of the copies' closest points ``prox``."""
        if not near:
            return far(int(self.offsets[-1]))
        return np.concatenate([p.min_distance(size) for p, size in zip(prox, self.sizes)])

    def joined(self, parts: list[Proximity]) -> Proximity:
        """The copies' closest points as one system's (arm indices of the system)."""
        if not any(len(p) for p in parts):
            return parts[0] if parts else Proximity(*(np.zeros(0),) * 8)
        found = [(p, self.offsets[c]) for c, p in enumerate(parts) if len(p)]
        cat = np.concatenate
        return Proximity(
            arm=cat([p.arm + lo for p, lo in found]), link=cat([p.link for p, _ in found]), joints=cat([p.joints for p, _ in found]),
            other=tuple(x for p, _ in found for x in p.other), distance=cat([p.distance for p, _ in found]),
            normal=cat([p.normal for p, _ in found]), point=cat([p.point for p, _ in found]),
            other_velocity=cat([p.other_velocity for p, _ in found]),
        )
