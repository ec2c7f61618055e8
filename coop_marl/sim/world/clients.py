"""The PyBullet clients that step a world's arms (dynamic mode).

Bullet's multibody island callback scans the sorted constraint list once per island, so its step
grows as islands × constraints (``scripts/physics_worlds.py`` measures the step per arm against
the arms per client; ``docs/performance.md`` has the figures). A dynamic world of many arms spread
out is therefore stepped in several headless clients ("physics worlds", ``arms_per_world`` arms at
most), each holding groups of arms that cannot touch an arm of another client
(:func:`physics_groups`), with the ground plane and every obstacle. :class:`PhysicsClients` is
that set: the world's own client alone, or the separate ones; the world asks it to place, drive,
step, read, save and query the arms wherever they are stepped.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from ...errors import WorldError
from ..robots import RobotSpec
from .bullet import BulletClient, load_arm, new_client, obstacle_body

__all__ = ["DEFAULT_ARMS_PER_WORLD", "PhysicsClients", "interaction_radius", "physics_groups"]

#: Dynamic mode: the most arms one PyBullet client steps when the arms fall into groups that
#: cannot touch each other (a larger group keeps a client of its own); 0 steps every arm in one
#: client. The default of ``World(arms_per_world=)`` and of the scenario key ``arms_per_world``.
#: Separate clients change the order in which Bullet's solver visits constraints, not the model.
DEFAULT_ARMS_PER_WORLD = 16
#: Extra distance [m] two arms' reach spheres must keep apart to go into different physics
#: worlds (Bullet makes contacts within its 0.02 m breaking threshold; AABBs add margins).
_CONTACT_MARGIN = 0.1


@dataclass(slots=True, eq=False)
class _Physics:
    """One PyBullet client stepping the arms ``arms`` (indices into the world's arms)."""

    client: BulletClient
    arms: list[int]
    arm_ids: list[int]  # their body ids in ``client``
    obstacle_ids: list[int]
    motors: object = None
    step: object = None
    get_joints: object = None
    reset_joints: object = None
    closest: object = None

    def __post_init__(self):
        # Bound calls for the hot path (BulletClient builds a partial on every access).
        c = self.client
        self.motors, self.step = c.setJointMotorControlArray, c.stepSimulation
        self.get_joints, self.reset_joints, self.closest = c.getJointStates, c.resetJointStatesMultiDof, c.getClosestPoints


def interaction_radius(robot: RobotSpec) -> float:
    """An upper bound [m] of the distance from an arm's root link origin to any point of its
    collision geometry, over every joint configuration.

    Each link's frame is at most the summed lengths of the URDF joint origins (and prismatic
    travel) on its path from the root away from the root origin; its geometry lies within the
    farthest corner of its PyBullet AABB from its frame (measured once, at the home pose).
    """
    root = ET.parse(robot.urdf_path).getroot()
    path_length = {}
    parent_of = {}
    for joint in root.iter("joint"):
        origin = joint.find("origin")
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()]) if origin is not None else np.zeros(3)
        travel = 0.0
        if joint.get("type") == "prismatic":
            limit = joint.find("limit")
            travel = max(abs(float(limit.get("lower", 0.0))), abs(float(limit.get("upper", 0.0)))) if limit is not None else np.inf
        parent_of[joint.find("child").get("link")] = (joint.find("parent").get("link"), float(np.linalg.norm(xyz)) + travel)

    def length(link: str) -> float:
        if link not in path_length:
            parent, step = parent_of.get(link, (None, 0.0))
            path_length[link] = step + (length(parent) if parent is not None else 0.0)
        return path_length[link]

    c = new_client()
    try:
        body = c.loadURDF(str(robot.urdf_path), useFixedBase=True, flags=c.URDF_USE_INERTIA_FROM_FILE)
        names = [c.getJointInfo(body, j)[1].decode() for j in range(c.getNumJoints(body))]
        for name, v in zip(robot.joint_names, robot.home):
            c.resetJointState(body, names.index(name), v)
        radius = 0.0
        for link in range(-1, c.getNumJoints(body)):
            if link < 0:
                frame, name = np.zeros(3), c.getBodyInfo(body)[0].decode()
            else:
                frame, name = np.array(c.getLinkState(body, link, computeForwardKinematics=1)[4]), c.getJointInfo(body, link)[12].decode()
            lo, hi = (np.array(v) for v in c.getAABB(body, link))
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            radius = max(radius, length(name) + float(np.linalg.norm(corners - frame, axis=1).max()))
    finally:
        c.disconnect()
    return radius


def physics_groups(bases: np.ndarray, radius: float, max_arms: int) -> list[list[int]]:
    """Arms (by index) split into groups that cannot touch each other: arms whose root origins
    are within 2·``radius`` + a contact margin share a group (transitively); whole groups are
    then packed in index order into lists of at most ``max_arms`` arms (one list when 0)."""
    n = len(bases)
    if max_arms <= 0 or n <= max_arms:
        return [list(range(n))]
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from(cKDTree(bases[:, :3, 3]).query_pairs(2 * radius + _CONTACT_MARGIN))
    out: list[list[int]] = []
    for group in sorted((sorted(c) for c in nx.connected_components(graph)), key=lambda g: g[0]):
        if out and len(out[-1]) + len(group) <= max_arms:
            out[-1].extend(group)
        else:
            out.append(group)
    return [sorted(g) for g in out]




class PhysicsClients:
    """The clients that step the arms of one world.

    ``split`` is False when the world's own client ``main`` steps every arm (kinematic mode, the
    GUI, one group, or at most ``arms_per_world`` arms): :meth:`adopt` then hands it the bodies
    the world loaded. Else every group of :func:`physics_groups` gets a headless client of its
    own with the plane, its arms and every obstacle.
    """

    def __init__(self, robot: RobotSpec, bases: np.ndarray, obstacle_specs, physics: str, gui: bool, arms_per_world: int):
        most = arms_per_world
        if isinstance(most, bool) or not isinstance(most, (int, np.integer)) or most < 0:
            raise WorldError(f"arms_per_world = {most!r} must be a whole number >= 0 (0: every arm in one PyBullet client)")
        self.robot, self.bases, self.obstacle_specs = robot, bases, tuple(obstacle_specs)
        n = len(bases)
        groups = [list(range(n))]
        if physics == "dynamic" and not gui and 0 < most < n:
            groups = physics_groups(bases, interaction_radius(robot), most)
        self.split = len(groups) > 1
        self.worlds: list[_Physics] = [self._client_for(g) for g in groups] if self.split else []
        self._groups = groups

    def _client_for(self, arms: list[int]) -> _Physics:
        """A headless client with the plane, every obstacle and the arms ``arms``, for stepping."""
        c = new_client()
        c.loadURDF("plane.urdf")
        ids = [load_arm(c, self.robot, self.bases[i], visual=False) for i in arms]
        obstacles = [obstacle_body(c, ob, visual=False) for ob in self.obstacle_specs]
        return _Physics(c, list(arms), ids, obstacles)

    def adopt(self, main: BulletClient, arm_ids: list[int], obstacle_ids: list[int]) -> None:
        """Without a split: the world's own client steps its arms ``arm_ids`` (the lists are
        shared, so obstacles the world adds later are seen)."""
        self.worlds = [_Physics(main, self._groups[0], arm_ids, obstacle_ids)]

    def finish(self, num_arms: int) -> None:
        """The tables of where each arm is stepped, once the clients hold every arm."""
        order = [i for p in self.worlds for i in p.arms]
        #: the arms in the order the clients read them (None: 0..N-1)
        self.read_order = None if order == list(range(num_arms)) else np.array(order)
        #: arm i's client (an index into :attr:`worlds`) and its body there
        home = {i: (k, body) for k, p in enumerate(self.worlds) for i, body in zip(p.arms, p.arm_ids)}
        self.home = [home[i] for i in range(num_arms)]

    @property
    def first_arm(self) -> tuple[BulletClient, int]:
        """A client and an arm body in it (to read the robot's joint tables from)."""
        return self.worlds[0].client, self.worlds[0].arm_ids[0]

    def hold_fixed_joints(self, fixed: dict[int, float]) -> None:
        """Put the uncontrolled joints (grippers) of every arm where the robot holds them."""
        for p in self.worlds:
            for body in p.arm_ids:
                for j, v in fixed.items():
                    p.client.resetJointState(body, j, v)

    def configure_dynamics(self, dynamics, dt: float, joints: list[int], fixed: dict[int, float], tool_link: int) -> None:
        """Gravity, the physics time step, joint damping, payload and held fingers in every client."""
        for p in self.worlds:
            c = p.client
            c.setGravity(0, 0, dynamics.gravity)
            c.setTimeStep(dt / dynamics.substeps)
            for arm in p.arm_ids:
                for j in joints:
                    c.changeDynamics(arm, j, linearDamping=0.0, angularDamping=0.0, jointDamping=dynamics.joint_friction)
                if dynamics.payload > 0:
                    mass = c.getDynamicsInfo(arm, tool_link)[0]
                    c.changeDynamics(arm, tool_link, mass=mass + dynamics.payload)
                for j, v in fixed.items():
                    c.setJointMotorControl2(arm, j, c.POSITION_CONTROL, targetPosition=v, force=100.0)

    def set_joint_state(self, qs: list, dqs: list, joints: list[int]) -> None:
        """Every arm at angles ``qs[i]`` [rad] and velocities ``dqs[i]`` [rad/s] (lists)."""
        for p in self.worlds:
            for i, arm in zip(p.arms, p.arm_ids):
                p.reset_joints(arm, joints, [[v] for v in qs[i]], [[v] for v in dqs[i]])

    def drive(self, rows: list, joints: list[int], mode: int, forces: list[float]) -> None:
        """Velocity-motor targets ``rows[i]`` [rad/s] for every arm."""
        for p in self.worlds:
            motors = p.motors
            for i, arm in zip(p.arms, p.arm_ids):
                motors(arm, joints, mode, targetVelocities=rows[i], forces=forces)

    def step(self) -> None:
        """One physics step in every client."""
        for p in self.worlds:
            p.step()

    def read(self, joints: list[int], shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and velocities ``shape`` = (N, m) of every arm, in one pass."""
        states = [s for p in self.worlds for arm in p.arm_ids for s in p.get_joints(arm, joints)]
        q = np.array([s[0] for s in states]).reshape(shape)
        dq = np.array([s[1] for s in states]).reshape(shape)
        if self.read_order is not None:  # rows are in the clients' order
            q[self.read_order], dq[self.read_order] = q.copy(), dq.copy()
        return q, dq

    def move_obstacle(self, k: int, position: list[float]) -> None:
        """Obstacle k at ``position`` [m] in the separate clients (the world moves its own)."""
        if self.split:
            for p in self.worlds:
                p.client.resetBasePositionAndOrientation(p.obstacle_ids[k], position, (0, 0, 0, 1))

    def save(self) -> list[int]:
        """Every client's state saved in memory; their state ids."""
        return [p.client.saveState() for p in self.worlds]

    def restore(self, ids: list[int]) -> None:
        for p, sid in zip(self.worlds, ids):
            p.client.restoreState(stateId=sid)

    def closest_to_obstacle(self, i: int, k: int, influence: float):
        """PyBullet's closest points between arm i and obstacle k, from the client that steps arm i."""
        w, body = self.home[i]  # every client has every obstacle
        return self.worlds[w].closest(body, self.worlds[w].obstacle_ids[k], influence)

    def closest_between(self, i: int, j: int, influence: float):
        """Closest points between arms i and j if one client steps both; else None."""
        (wi, bi), (wj, bj) = self.home[i], self.home[j]
        return self.worlds[wi].closest(bi, bj, influence) if wi == wj else None

    def close(self, main: BulletClient) -> None:
        """Disconnect every client but ``main`` (the world's own)."""
        for p in self.worlds:
            if p.client is not main:
                try:
                    p.client.disconnect()
                except Exception:  # pragma: no cover - already gone
                    pass
